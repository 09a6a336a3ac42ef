"""``python -m export|hil|training|sim_stub`` on bad input: one error line naming the bad thing,
a non-zero exit, no traceback, and outputs refused before any work (no trial run, no epoch trained).
(``python -m controller``: tests/controller/test_cli_errors.py.)"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

import export.cli as export_cli
import hil.cli as hil_cli
import sim_stub.cli as sim_stub_cli
import training.cli as training_cli

Main = Callable[[Sequence[str]], int]


def run_main(main: Main, argv: Sequence[str]) -> int:
    try:
        return main(list(argv))
    except SystemExit as exit_:  # argparse
        return int(exit_.code or 0)


def the_error_line(err: str) -> str:
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if "error" in line or line.startswith("export:")]
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def a_file(tmp_path: Path) -> Path:
    path = tmp_path / "a_file"
    path.write_text("not a folder")
    return path


@pytest.mark.parametrize("content", [b"\x89PNG\r\n\x1a\n\x00\xff\xfe", b'{"format": "pqlf-mlp/1"}'])
def test_export_names_a_bad_model_file(tmp_path, capsys, content):
    model = tmp_path / "model.json"
    model.write_bytes(content)
    assert run_main(export_cli.main, ["--model", str(model), "--out", str(tmp_path / "out"), "--no-firmware"]) == 1
    assert str(model) in the_error_line(capsys.readouterr().err)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("out", ["the file", "under the file"])
def test_export_refuses_an_unwritable_out_before_reading_the_model(tmp_path, capsys, a_file, out):
    target = a_file if out == "the file" else a_file / "artifacts"
    argv = ["--model", str(tmp_path / "absent"), "--out", str(target), "--no-firmware"]
    assert run_main(export_cli.main, argv) == 2
    line = the_error_line(capsys.readouterr().err)
    assert "--out" in line and str(a_file) in line


@pytest.mark.parametrize("flag", ["--json", "--record", "--trace-dir", "--plot"])
def test_hil_refuses_an_unwritable_output_before_running_the_trials(tmp_path, capsys, a_file, flag):
    target = {"--json": tmp_path, "--record": a_file / "x.blf"}.get(flag, a_file / "x")  # a directory, under a file
    assert run_main(hil_cli.main, ["--trials", "1", "--steps", "5", "--no-progress", flag, str(target)]) == 2
    out, err = capsys.readouterr()
    line = the_error_line(err)
    assert flag in line and (str(a_file) in line or str(tmp_path) in line)
    assert out == ""  # no trial ran, no table printed


@pytest.mark.parametrize(("flag", "value"), [("--trials", "0"), ("--steps", "-3"), ("--seed", "-1")])
def test_hil_refuses_bad_counts_naming_the_flag(capsys, flag, value):
    assert run_main(hil_cli.main, [flag, value]) == 2
    assert flag in the_error_line(capsys.readouterr().err)


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--out", "{file}/model"], "--out"),
        (["--out", "{tmp}/m", "--json", "{tmp}"], "--json"),
        (["--out", "{tmp}/m", "--lr", "nan"], "--lr"),
        (["--out", "{tmp}/m", "--epochs", "0"], "--epochs"),
        (["--out", "{tmp}/m", "--batch", "-1"], "--batch"),
    ],
)
def test_training_refuses_bad_arguments_before_training(tmp_path, capsys, a_file, argv, named):
    args = [a.format(file=a_file, tmp=tmp_path) for a in argv]
    assert run_main(training_cli.main, ["--epochs", "1", "--no-plot", *args]) == 2  # the last value wins
    assert named in the_error_line(capsys.readouterr().err)
    assert not (tmp_path / "m").exists()


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["plot", "--obstacles", "-1", "--out", "{tmp}/a.png"], "--obstacles"),
        (["plot", "--seed", "-1", "--out", "{tmp}/a.png"], "--seed"),
        (["plot", "--out", "{tmp}"], "--out"),
        (["bench", "--ticks", "0"], "--ticks"),
    ],
)
def test_sim_stub_refuses_bad_arguments(tmp_path, capsys, argv, named):
    assert run_main(sim_stub_cli.main, [a.format(tmp=tmp_path) for a in argv]) == 2
    assert named in the_error_line(capsys.readouterr().err)


def test_sim_stub_names_an_unwritable_png(capsys, a_file):
    target = a_file / "plot.png"
    assert run_main(sim_stub_cli.main, ["plot", "--out", str(target)]) == 1
    assert str(target) in the_error_line(capsys.readouterr().err)
