"""``python -m controller`` on bad input: one error line naming the bad thing, a non-zero exit,
no traceback; outputs refused before the first tick; a trace lost mid-run is reported and the
final STOP still goes out. Also the shared argument types of ``controller.cli_args``."""

from __future__ import annotations

import argparse
import math
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from controller import cli_args
from controller.cli import main, status_line
from controller.loop import Controller, ControllerConfig
from controller.messages import HeadingReading, PositionFix, Sonar, SonarReading
from controller.policies import TablePolicy
from controller.replay import MemoryLink, ReplayTick, write_recording

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    entries = [
        ReplayTick(
            tick,
            (
                SonarReading(Sonar.LEFT, 80),
                SonarReading(Sonar.FRONT, 90),
                SonarReading(Sonar.RIGHT, 80),
                PositionFix(0.01 * tick, 0.0),
                HeadingReading(math.radians(10.0)),
            ),
        )
        for tick in range(400)
    ]
    return write_recording(tmp_path / "input.jsonl", entries)


def run_main(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exit_:  # argparse
        return int(exit_.code or 0)


def the_error_line(err: str) -> str:
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if "error" in line]
    assert len(lines) == 1, err
    return lines[0]


def base(recording: Path, *extra: object) -> list[str]:
    args = ["--link", f"replay:{recording}", "--goal", "5,0", "--policy", "table", "--ticks", "3"]
    return [*args, "--period-ms", "1", "--status-s", "0", *map(str, extra)]


@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--status-s", "inf"),
        ("--status-s", "nan"),
        ("--status-s", "-1"),
        ("--status-s", "1e300"),
        ("--period-ms", "1e300"),
        ("--period-ms", "0"),
        ("--period-ms", "nan"),
        ("--threshold-cm", "inf"),
        ("--arrival-radius-m", "inf"),
        ("--speed-mps", "nan"),
        ("--max-steer-step-deg", "inf"),
        ("--max-speed-mps", "1e308"),
        ("--ticks", "-1"),
        ("--stale-ticks", "0"),
        ("--max-range-cm", "70000"),
    ],
)
def test_non_finite_and_absurd_numbers_are_refused_naming_the_flag(recording, capsys, flag, value):
    assert run_main([*base(recording), flag, value]) == 2
    line = the_error_line(capsys.readouterr().err)
    assert flag in line and value in line


@pytest.mark.parametrize("flag", ["--stats-json", "--trace"])
@pytest.mark.parametrize("where", ["a directory", "under a file"])
def test_an_unwritable_output_is_refused_before_the_first_tick(recording, tmp_path, capsys, flag, where):
    (tmp_path / "file").write_text("x")
    path = tmp_path if where == "a directory" else tmp_path / "file" / "out.json"
    assert run_main(base(recording, flag, path)) == 2
    out, err = capsys.readouterr()
    line = the_error_line(err)
    assert flag in line and str(path) in line
    assert "stopped by" not in out  # no tick ran


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_trace_on_a_full_device_is_refused_before_the_first_tick(recording, capsys):
    assert run_main(base(recording, "--trace", "/dev/full")) == 1
    out, err = capsys.readouterr()
    assert "/dev/full" in the_error_line(err) and "stopped by" not in out


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_stats_that_cannot_be_written_at_the_end_give_exit_1_after_the_final_stop(recording, capsys):
    assert run_main(base(recording, "--stats-json", "/dev/full")) == 1
    out, err = capsys.readouterr()
    line = the_error_line(err)
    assert "--stats-json /dev/full" in line
    assert "final STOP sent: yes" in out


def _limit_file_size() -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))  # Python ignores SIGXFSZ: writes fail with EFBIG


def test_a_trace_lost_mid_run_is_reported_with_exit_1_and_the_final_stop_still_sent(recording, tmp_path):
    trace = tmp_path / "trace.jsonl"
    result = subprocess.run(
        [sys.executable, "-m", "controller", *base(recording, "--trace", trace), "--ticks", "200"],
        capture_output=True, text=True, timeout=60, cwd=ROOT, preexec_fn=_limit_file_size,
        env={**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONDONTWRITEBYTECODE": "1"},
    )  # fmt: skip
    assert result.returncode == 1, result.stderr
    line = the_error_line(result.stderr)
    assert str(trace) in line and "records lost" in line
    assert "final STOP sent: yes" in result.stdout
    assert 0 < trace.stat().st_size <= 4096


@pytest.mark.parametrize(
    ("policy", "name", "content"),
    [
        ("fixed", "fixed_point.json", b"\x89PNG\r\n\x1a\n\x00\xff"),
        ("mlp", "model.json", b"\x00\xff\xfe binary"),
        ("fixed", "fixed_point.json", b'{"format": "something else"}'),
        ("mlp", "model.json", b'{"format": "pqlf-mlp/1"}'),
    ],
)
def test_a_bad_model_file_is_named(recording, tmp_path, capsys, policy, name, content):
    folder = tmp_path / "artifacts"
    folder.mkdir()
    (folder / name).write_bytes(content)
    argv = base(recording, "--model", folder)
    argv[argv.index("table")] = policy
    assert run_main(argv) == 1
    assert str(folder / name) in the_error_line(capsys.readouterr().err)


def test_the_status_line_counts_stopped_ticks_not_reasons():
    controller = Controller(MemoryLink(), TablePolicy(), ControllerConfig(goal_ne=(5.0, 0.0)))
    for k in range(2):  # nothing heard: several reasons on each tick
        command = controller.tick(k * 100_000_000)
    line = status_line(controller, command)
    assert "stopped 2 ticks" in line
    assert "position_missing=2" in line  # the reasons, per tick each, beside it


# --- the shared argument types -------------------------------------------------------------


def test_finite_float_and_bounded_int():
    period = cli_args.finite_float(0.0, 10.0, low_open=True)
    assert period("2.5") == 2.5 and period("10") == 10.0
    for bad in ("0", "10.5", "inf", "-inf", "nan", "x", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            period(bad)
    count = cli_args.bounded_int(1, 5)
    assert count("1") == 1
    for bad in ("0", "6", "1.5", "x"):
        with pytest.raises(argparse.ArgumentTypeError):
            count(bad)


def test_output_checks_have_no_side_effect(tmp_path):
    target = tmp_path / "new" / "deeper" / "out.json"
    assert cli_args.output_file(str(target)) == target
    assert cli_args.output_dir(str(tmp_path / "newdir")) == tmp_path / "newdir"
    assert not (tmp_path / "new").exists() and not (tmp_path / "newdir").exists()
    (tmp_path / "f").write_text("")
    cases = [(cli_args.output_file, str(tmp_path)), (cli_args.output_dir, str(tmp_path / "f"))]
    for check, bad in [*cases, (cli_args.output_file, ""), (cli_args.output_file, str(tmp_path / "f" / "x"))]:
        with pytest.raises(argparse.ArgumentTypeError):
            check(bad)
