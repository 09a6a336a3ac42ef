"""sim_stub is the world: it imports nothing from the project (it knows plant commands, not the table's classes)."""

from __future__ import annotations

import subprocess
import sys


def test_sim_stub_imports_nothing_else_from_the_project():
    code = (
        "import sys, sim_stub, sim_stub.env, sim_stub.plot, sim_stub.cli\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in {'controller', 'training', 'export', 'hil'})\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_cli_plot_and_bench(tmp_path):
    from sim_stub.cli import main

    out = tmp_path / "map.png"
    assert main(["plot", "--map", "regular", "--obstacles", "50", "--seed", "1", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
