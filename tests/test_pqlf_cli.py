"""The ``pqlf`` command, ``--version``/``__version__``, help texts and the -q/-v logging switch."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

import pqlf
from pqlf.cli import COMMANDS, entry, main

ROOT = Path(__file__).resolve().parents[1]
MODULES = ["controller", "hil", "training", "training.rl", "export", "export.build", "sim_stub", "hil.latency",
           "evaluation", "evaluation.compare", "evaluation.floors", "evaluation.report.targets", "hil.firmware.oracle",
           "hil.firmware.check", "hil.speed", "hil.timing", "hil.fault_matrix", "hil.fuzz", "hil.robot",
           "controller.keys", "pqlf"]  # fmt: skip


def test_version_comes_from_the_package_metadata(capsys: pytest.CaptureFixture[str]) -> None:
    assert pqlf.__version__ == version("pqlf")
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"pqlf {version('pqlf')}"


def test_the_console_script_is_declared_and_lists_every_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"pqlf": "pqlf.cli:main"}
    assert {"train", "export", "firmware", "run", "hil", "bench", "paper", "controller", "robot", "keygen"} <= set(
        COMMANDS
    )
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert f"  {name} " in out
        assert callable(entry(name))


def test_a_subcommand_runs_its_entry_point(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        main(["train", "--help"])
    assert done.value.code == 0
    assert "python -m training" in capsys.readouterr().out


def test_quiet_keeps_diagnostics_off_stderr_and_results_on_stdout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "hil",
        "--trials",
        "1",
        "--steps",
        "5",
        "--no-progress",
        "--json",
        str(tmp_path / "r.json"),
        "--policy",
        "table",
    ]
    assert main(argv) == 0
    normal = capsys.readouterr()
    assert "wrote" in normal.err and "HIL lockstep" in normal.out
    assert main(["-q", *argv]) == 0
    quiet = capsys.readouterr()
    assert "wrote" not in quiet.err and "HIL lockstep" in quiet.out


@pytest.mark.parametrize("module", MODULES)
def test_help_has_no_rst_markup(module: str) -> None:
    done = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    for markup in ("``", ":func:`", ":class:`", ":data:`", ":mod:`"):
        assert markup not in done.stdout, f"{module} --help shows {markup}"


def test_training_help_shows_its_defaults() -> None:
    done = subprocess.run([sys.executable, "-m", "training", "--help"], capture_output=True, text=True, timeout=60)
    text = " ".join(done.stdout.split())
    assert "(default: 1000)" in text and "(default: 0.01)" in text and "(default: adam)" in text


def test_pqlf_run_reuses_a_model_only_of_its_seed_and_config(tmp_path: Path) -> None:
    import json
    from dataclasses import replace

    from pqlf.pipelines import made_with, skipped_checks
    from training.perceptron import PerceptronConfig, config_dict

    def save(seed: int, config: PerceptronConfig) -> None:
        metadata = {"kind": "perceptron", "seed": seed, "config": config_dict(config)}
        (tmp_path / "model.json").write_text(json.dumps({"metadata": metadata}))

    assert not made_with(tmp_path, 0)
    save(0, PerceptronConfig())
    assert made_with(tmp_path, 0) and not made_with(tmp_path, 4)
    save(0, replace(PerceptronConfig(), max_epochs=3))
    assert not made_with(tmp_path, 0)
    assert "sudo apt-get install -y gcc-arm-none-eabi" in skipped_checks(have_arm=False)
    assert "apt-get" not in skipped_checks(have_arm=True) and "make firmware" in skipped_checks(have_arm=True)
