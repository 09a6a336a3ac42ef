"""``python -m evaluation.floors``: the main trials once per sonar, the ideal ones the evaluation's own; a smoke run
with a tiny budget writes the table and the JSON."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from evaluation.floors import ALL, FLOOR_SONARS, floor_trials, main
from evaluation.report.tables import CONFIG_NAMES
from evaluation.training_jobs import FULL
from evaluation.trials import Trial, build_trials, run_trial


def test_the_ideal_trials_are_the_evaluations_main_trials_and_each_floor_repeats_them(tmp_path: Path) -> None:
    budget = replace(FULL, trials=2)
    trials = floor_trials(tmp_path, budget)
    main_trials = [t for t in build_trials(["pqlf", "table"], tmp_path, budget, ()) if t.map_type != "random"
                   or t.n_obstacles != 125]  # fmt: skip
    assert FLOOR_SONARS == ("ideal", "xl", "hrlv")
    assert trials[: len(main_trials)] == main_trials, "the ideal sensor's trials are the evaluation's, unchanged"
    assert [replace(t, sonar="ideal") for t in trials] == main_trials * 3
    assert [t.sonar for t in trials] == [s for s in FLOOR_SONARS for _ in main_trials]
    assert {f"{t.map_type}{t.n_obstacles}" for t in trials} == set(CONFIG_NAMES)
    assert {t.seed for t in trials} == {0, 1}


def test_a_floor_changes_what_the_robot_reads_and_the_ideal_changes_nothing(tmp_path: Path) -> None:
    """Development seeds: the HRLV's 30 cm floor makes the table avoid earlier, so some trial runs otherwise."""
    base = [Trial("table", "regular", 150, seed, str(tmp_path), max_ticks=800) for seed in range(10_000, 10_004)]
    ideal = [run_trial(t) for t in base]
    assert [replace(r, mean_decide_s=0.0) for r in ideal] == [
        replace(run_trial(replace(t, sonar="ideal")), mean_decide_s=0.0) for t in base
    ]
    floored = [run_trial(replace(t, sonar="hrlv")) for t in base]
    assert any((a.ticks, a.travelled_m) != (b.ticks, b.travelled_m) for a, b in zip(ideal, floored, strict=True))


def test_a_tiny_run_writes_the_table_and_the_json(pqlf_kernel_export: Path, tmp_path: Path, capsys) -> None:
    """``pqlf_kernel_export`` holds ``pqlf/model.json`` as ``python -m evaluation`` writes its models folder."""
    out = tmp_path / "out"
    argv = [
        "--models",
        str(pqlf_kernel_export),
        "--out",
        str(out),
        "--trials",
        "1",
        "--max-ticks",
        "400",
        "--workers",
        "1",
    ]
    assert main(argv) == 0
    text = (out / "floors.md").read_text()
    assert "## pqlf" in text and "## table" in text and "hrlv (30 cm) success" in text and "xl (20 cm)" in text
    assert "floors.md" in capsys.readouterr().out
    report = json.loads((out / "floors.json").read_text())
    assert report["trials"] == 1 and report["sonars"] == list(FLOOR_SONARS)
    assert len(report["trials_run"]) == 2 * 3 * len(CONFIG_NAMES)
    for method in ("pqlf", "table"):
        for sonar, floor in zip(FLOOR_SONARS, (0, 20, 30), strict=True):
            cells = report["summary"][method][sonar]
            assert cells["floor_cm"] == floor
            assert cells["configs"][ALL]["n"] == len(CONFIG_NAMES)
            assert all(cells["configs"][c]["n"] == 1 for c in CONFIG_NAMES)
            wins = sum(row[4] for row in report["trials_run"] if row[:2] == [method, sonar])
            assert cells["configs"][ALL]["successes"] == wins


def test_a_missing_model_is_named(tmp_path: Path, capsys) -> None:
    assert main(["--models", str(tmp_path), "--out", str(tmp_path / "out"), "--trials", "1"]) == 2
    assert "pqlf" in capsys.readouterr().err
