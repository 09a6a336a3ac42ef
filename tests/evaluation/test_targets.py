"""PQLF's targets: met or missed, short by how many trials, and the failures behind it."""

from __future__ import annotations

import pytest

from evaluation.report import targets
from evaluation.trials import TrialResult, read_results_csv, results_csv

CLASS = ("table", "pqlf")


def trial(method: str, config: str, seed: int, success: bool, static: bool = False) -> TrialResult:
    return TrialResult(method, config, seed, success, success, static, False, 100, 5.0, 6.0, 5.0, 5.0, 0.001,
                       grid_steps=10 + seed % 3, grid_manhattan=10, grid_astar=10)  # fmt: skip


def runs(method: str, failed: set[tuple[str, int]], configs=("free50", "random50"), n: int = 30):
    return [trial(method, c, k, (c, k) not in failed) for c in configs for k in range(n)]


def test_a_rate_target_needs_the_ceiling_and_97_percent_of_30_is_all_30():
    assert targets.successes_needed(0.99, 270) == 268 and targets.successes_needed(0.97, 30) == 30
    assert targets.successes_needed(0.5, 30) == 15
    # Fisher's exact test: 252/270 for the rival needs 263 to be beaten at p < 0.05, and 270/270 cannot be
    assert (
        targets.successes_to_beat(252, 270, 270, 0.05) == 263 and targets.successes_to_beat(270, 270, 270, 0.05) is None
    )


def test_targets_met_when_the_method_is_perfect_and_its_rivals_are_not():
    results = runs("pqlf", set()) + runs("table", {("free50", k) for k in range(8)})
    a = targets.assess(results, CLASS, targets.TargetSpec(rivals=("table",)))
    assert a["overall"]["met"] and all(c["met"] for c in a["configurations"]) and a["rivals"][0]["met"]
    assert a["all_met"] and a["overall"]["short"] == 0


def test_missed_targets_say_by_how_much_and_which_failures_no_method_solved():
    mine = {("free50", 3), ("random50", 4), ("random50", 5)}
    results = runs("pqlf", mine) + runs("table", {("random50", 5), ("free50", 9)})
    a = targets.assess(results, CLASS, targets.TargetSpec(rivals=("table",)))
    o = a["overall"]
    assert (o["k"], o["needed"], o["short"], o["met"]) == (57, 60, 3, False)
    assert o["solved_by_a_class_method"] == 2 and o["solved_by_none"] == ["random50 seed 5"]
    assert o["reachable_by_class_methods"] == 59 and o["by_cause"]["timeout"] == 3
    per = {c["config"]: c for c in a["configurations"]}
    assert per["free50"]["short"] == 1 and per["random50"]["short"] == 2
    assert per["random50"]["reachable_by_any_method"] == 29 < per["random50"]["needed"]
    rival = a["rivals"][0]
    assert not rival["met"] and rival["needed"] is None  # 58 of 60: even 60 of 60 is not significantly more
    text = targets.target_section(a)
    assert "| no | 3 trials |" in text and "| no | not reachable in these trials |" in text
    assert "random50 seed 5" in text and "In random50 fewer scenarios" in text
    assert not a["all_met"]


def test_the_targets_read_back_from_trials_csv_as_from_the_run(tmp_path):
    results = runs("pqlf", {("free50", 1)}) + runs("table", {("free50", 2), ("random50", 0)})
    path = tmp_path / "trials.csv"
    path.write_text(results_csv(results))
    from_csv = targets.assess(read_results_csv(path), CLASS)
    assert from_csv == targets.assess(results, CLASS)
    assert targets.main([str(path)]) == 1  # a missed target is a failing exit
    (tmp_path / "bad.csv").write_text("method,config\npqlf,free50\n")
    with pytest.raises(SystemExit, match="no column"):
        targets.main([str(tmp_path / "bad.csv")])
    with pytest.raises(ValueError, match="no main trials"):
        targets.assess(results, CLASS, targets.TargetSpec(method="ql"))
