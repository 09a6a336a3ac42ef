"""``python -m hil.firmware.check``: the shipped network in the C step and on the Cortex-M4, trial for trial."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest

from hil.firmware.check import main

pytestmark = pytest.mark.skipif(
    shutil.which("qemu-system-arm") is None or shutil.which("arm-none-eabi-gcc") is None,
    reason="qemu-system-arm or arm-none-eabi-gcc missing (Debian qemu-system-arm, gcc-arm-none-eabi; make setup)",
)


def _evaluation(path: Path, successes: list[bool]) -> Path:
    """A trials.csv with the columns the check reads (the evaluation writes many more)."""
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, ["method", "config", "seed", "success", "variant"])
        writer.writeheader()
        for seed, success in enumerate(successes):
            for method, value in (("pqlf", success), ("table", not success)):  # another method's rows are ignored
                writer.writerow(
                    {"method": method, "config": "random100", "seed": seed, "success": value, "variant": ""}
                )
    return path


def test_the_c_step_and_the_m4_image_command_what_the_model_commands(pqlf_kernel_export: Path, tmp_path: Path) -> None:
    out = tmp_path / "check.json"
    base = ["--model", str(pqlf_kernel_export), "--trials", "2", "--pil-trials", "1", "--steps", "150"]
    assert main([*base, "--json", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["ok"] and summary["sil_disagreeing"] == [] and summary["pil_disagreeing"] == []
    assert [r["sil_identical"] for r in summary["trials"]] == [True, True]
    assert [("pil_identical" in r) for r in summary["trials"]] == [True, False]
    # Against an evaluation: the bench's successes must agree with its within the tolerance.
    bench = [r["success"] for r in summary["trials"]]
    same = _evaluation(tmp_path / "same.csv", bench)
    assert main([*base, "--pil-trials", "0", "--evaluation", str(same), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["evaluation"]["differing_seeds"] == []
    assert bench == [False, False]  # 150 ticks are too few to arrive
    better = _evaluation(tmp_path / "better.csv", [True, True])
    assert main([*base, "--pil-trials", "0", "--evaluation", str(better), "--tolerance", "1", "--json", str(out)]) == 1
    assert json.loads(out.read_text())["evaluation"]["differing_seeds"] == [0, 1]
    assert main([*base, "--pil-trials", "0", "--evaluation", str(better), "--tolerance", "2", "--json", str(out)]) == 0


def test_an_evaluation_without_the_trials_is_a_clear_error(
    pqlf_kernel_export: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    short = _evaluation(tmp_path / "short.csv", [True])
    args = ["--model", str(pqlf_kernel_export), "--trials", "2", "--pil-trials", "0", "--steps", "20"]
    assert main([*args, "--evaluation", str(short), "--json", str(tmp_path / "c.json")]) == 2
    assert "no pqlf trial on random100 for seeds [1]" in capsys.readouterr().err
