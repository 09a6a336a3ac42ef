"""The evaluation: seeded trials are reproducible, any Executor works, tables and checks have their shape."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

from hil.evaluate import CONFIGS, Trial, done_when, metric_table, run_trial, run_trials


def untimed(results):
    """Results without the per-step decision time (the one measured, not simulated, figure)."""
    return [replace(r, mean_decide_s=0.0) for r in results]


def test_trial_is_reproducible(tmp_path):
    t = Trial("table", "random", 50, 2, str(tmp_path), max_ticks=400)
    assert untimed([run_trial(t)]) == untimed([run_trial(t)])


def test_any_executor_and_tables(tmp_path):
    trials = [Trial(m, "free", 50, s, str(tmp_path), max_ticks=300) for m in ("table", "bug2") for s in (0, 1)]
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = run_trials(trials, executor=pool)
    assert untimed(results) == untimed(run_trials(trials, workers=1))
    table = metric_table(results, "success")
    assert set(table) == {f"{m}{n}" for m, n in CONFIGS}
    checks = done_when(results)
    assert "free_static_collisions_within_5pct" in checks
