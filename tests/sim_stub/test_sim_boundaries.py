"""sim_stub is the world: it imports nothing from the project, and its table mirrors the controller's."""

from __future__ import annotations

import subprocess
import sys

from controller.steering import STEERING_TABLE
from sim_stub import NUM_ACTIONS, STEERING_ANGLES_DEG


def test_steering_angles_mirror_the_controller_table():
    expected = tuple(None if row.steering_deg is None else float(row.steering_deg) for row in STEERING_TABLE)
    assert expected == STEERING_ANGLES_DEG
    assert len(STEERING_TABLE) == NUM_ACTIONS


def test_sim_stub_imports_nothing_else_from_the_project():
    code = (
        "import sys, sim_stub, sim_stub.env, sim_stub.plot, sim_stub.__main__\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in {'controller', 'training', 'export', 'hil'})\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_cli_plot_and_bench(tmp_path):
    from sim_stub.__main__ import main

    out = tmp_path / "map.png"
    assert main(["plot", "--map", "regular", "--obstacles", "50", "--seed", "1", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
