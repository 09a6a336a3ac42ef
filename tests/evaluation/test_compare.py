"""Two evaluations compared trial for trial: timing is ignored, any outcome field or a missing trial is not."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from evaluation.compare import differences, main
from evaluation.trials import TrialResult, results_csv


def _result(seed: int, ticks: int = 100, decide_s: float = 1e-5) -> TrialResult:
    return TrialResult("pqlf", "free50", seed, True, True, False, False, ticks, 4.5, 5.0, 4.0, 4.2, decide_s)


def test_the_same_trials_with_other_timings_are_the_same() -> None:
    a = [_result(0), _result(1)]
    assert differences(a, [_result(1, decide_s=9e-3), _result(0, decide_s=2e-6)]) == []


def test_an_outcome_field_or_a_missing_trial_is_a_difference(tmp_path: Path) -> None:
    a = [_result(0), _result(1)]
    b = [_result(0, ticks=101), replace(_result(2), variant="confirm")]
    found = differences(a, b)
    assert found == [
        "('pqlf', 'free50', 1, ''): only in the first",
        "('pqlf', 'free50', 2, 'confirm'): only in the second",
        "('pqlf', 'free50', 0, ''): ticks 100 -> 101",
    ]
    (tmp_path / "a.csv").write_text(results_csv(a))
    (tmp_path / "b.csv").write_text(results_csv(b))
    assert main([str(tmp_path / "a.csv"), str(tmp_path / "a.csv")]) == 0
    assert main([str(tmp_path / "a.csv"), str(tmp_path / "b.csv")]) == 1
    assert main([str(tmp_path / "a.csv"), str(tmp_path / "missing.csv")]) == 2
