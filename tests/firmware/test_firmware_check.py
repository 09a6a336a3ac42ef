"""``python -m hil.firmware.check``: the shipped network in the C step and on the Cortex-M4 and M0, trial for trial."""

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


def _evaluation(path: Path, successes: list[bool], config: str = "random100") -> Path:
    """A trials.csv with the columns the check reads (the evaluation writes many more)."""
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, ["method", "config", "seed", "success", "variant"])
        writer.writeheader()
        for seed, success in enumerate(successes):
            for method, value in (("pqlf", success), ("table", not success)):  # another method's rows are ignored
                writer.writerow({"method": method, "config": config, "seed": seed, "success": value, "variant": ""})
    return path


def test_every_trial_in_sil_and_on_both_mcus_agrees_tick_for_tick(pqlf_kernel_export: Path, tmp_path: Path) -> None:
    """The full check, on two configurations: per configuration the successes and 0 differing ticks in SIL,
    on the M4 and on the M0; the successes beside the evaluation's; a Markdown table beside the JSON."""
    out = tmp_path / "check.json"
    base = ["--model", str(pqlf_kernel_export), "--configs", "free50,regular100", "--trials", "2", "--steps", "120"]
    assert main([*base, "--json", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert list(summary["configurations"]) == ["regular100", "free50"]  # the evaluation's order
    for row in summary["configurations"].values():
        assert row["trials"] == 2 and row["ticks"] == 240
        assert row["sil_differing_ticks"] == row["qemu-m4_differing_ticks"] == row["qemu-m0_differing_ticks"] == 0
    assert "| free50 | 2 | 240 | 0 | – | 0 | 0 | 0 |" in out.with_suffix(".md").read_text()
    evaluation = _evaluation(tmp_path / "e.csv", [False, False], "free50")
    with evaluation.open("a", newline="") as f:
        f.writelines(f"pqlf,regular100,{seed},True,\n" for seed in range(2))  # the evaluation arrived: 2 ≠ 0
    assert main([*base, "--evaluation", str(evaluation), "--tolerance", "1", "--json", str(out)]) == 1
    rows = json.loads(out.read_text())["configurations"]
    assert rows["free50"]["evaluation_successes"] == 0 and rows["regular100"]["evaluation_differing_seeds"] == [0, 1]
    assert main([*base, "--evaluation", str(evaluation), "--tolerance", "2", "--json", str(out)]) == 0


def test_the_c_step_and_the_m4_image_command_what_the_model_commands(pqlf_kernel_export: Path, tmp_path: Path) -> None:
    out = tmp_path / "check.json"
    base = ["--model", str(pqlf_kernel_export), "--quick", "--trials", "2", "--pil-trials", "1", "--steps", "150"]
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
    args = ["--model", str(pqlf_kernel_export), "--quick", "--trials", "2", "--pil-trials", "0", "--steps", "20"]
    assert main([*args, "--evaluation", str(short), "--json", str(tmp_path / "c.json")]) == 2
    assert "no pqlf trial on random100 for seeds [1]" in capsys.readouterr().err
