"""Diagnostics through ``logging`` on stderr (``-q`` silences them), results on stdout, for ``python -m
controller``, ``export`` and ``sim_stub``; the shared help formatter for the bench and fuzz tools."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

import controller.cli as controller_cli
import export.cli as export_cli
import hil.fault_matrix
import hil.fuzz
import hil.speed
import hil.timing
import sim_stub.cli as sim_stub_cli
from controller.cli_args import HelpFormatter
from controller.messages import HeadingReading, PositionFix, Sonar, SonarReading
from controller.replay import ReplayTick, write_recording
from pqlf.cli import main as pqlf_main


def recording(folder: Path) -> Path:
    readings = (SonarReading(Sonar.LEFT, 80), SonarReading(Sonar.FRONT, 90), SonarReading(Sonar.RIGHT, 80),
                PositionFix(0.0, 0.0), HeadingReading(math.radians(10.0)))  # fmt: skip
    return write_recording(folder / "input.jsonl", [ReplayTick(t, readings) for t in range(10)])


@pytest.mark.parametrize("quiet", [False, True])
def test_controller_results_on_stdout_diagnostics_logged(tmp_path, capsys, quiet):
    argv = ["--link", f"replay:{recording(tmp_path)}", "--goal", "5,0", "--policy", "table", "--ticks", "3",
            "--period-ms", "5", *(["-q"] if quiet else [])]  # fmt: skip
    assert controller_cli.main(argv) == 0
    out, err = capsys.readouterr()
    assert "stopped by ticks; final STOP sent: yes" in out and "ran " not in out
    assert ("ran " in err) != quiet


def test_pqlf_forwards_quiet_to_the_controller(tmp_path, capsys):
    argv = ["-q", "controller", "--link", f"replay:{recording(tmp_path)}", "--goal", "5,0", "--policy", "table",
            "--ticks", "2", "--period-ms", "5"]  # fmt: skip
    assert pqlf_main(argv) == 0
    out, err = capsys.readouterr()
    assert "stopped by ticks" in out and "ran " not in err


def test_controller_errors_are_logged(capsys):
    assert controller_cli.main(["-q", "--link", "nosuch:x", "--goal", "5,0", "--policy", "table"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("error: ") and len(err.splitlines()) == 1


def test_export_errors_are_logged_and_results_stay_on_stdout(tmp_path, capsys):
    argv = ["-q", "--model", str(tmp_path / "absent"), "--out", str(tmp_path / "out"), "--no-firmware"]
    assert export_cli.main(argv) == 1
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("error: ") and str(tmp_path / "absent") in err


@pytest.mark.parametrize("quiet", [False, True])
def test_sim_stub_plot_logs_the_written_file(tmp_path, capsys, quiet):
    png = tmp_path / "p.png"
    assert sim_stub_cli.main(["plot", *(["-q"] if quiet else []), "--seed", "1", "--out", str(png)]) == 0
    out, err = capsys.readouterr()
    assert "free50-s1: straight" in out and "wrote" not in out
    assert (f"wrote {png}" in err) != quiet


@pytest.mark.parametrize("module", [hil.speed, hil.timing, hil.fault_matrix, hil.fuzz])
def test_bench_and_fuzz_tools_share_the_help_formatter(module, capsys):
    assert module.build_parser().formatter_class is HelpFormatter
    main: Callable[[Sequence[str]], int] = module.main
    with pytest.raises(SystemExit):
        main(["--help"])
    help_text = capsys.readouterr().out
    assert "``" not in help_text and ":func:" not in help_text and "(default" in help_text
