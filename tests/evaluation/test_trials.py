"""The evaluation: seeded trials are reproducible, any Executor works, the statistics, the --quick run's files."""

from __future__ import annotations

import json
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import pytest

from evaluation.cli import main
from evaluation.report import tables
from evaluation.report.stats import done_when
from evaluation.report.tables import CONFIGS, metric_table
from evaluation.trials import Trial, TrialResult, run_trial, run_trials


def untimed(results):
    """Results without the per-step decision time (the one measured, not simulated, figure)."""
    return [replace(r, mean_decide_s=0.0) for r in results]


def outcome(method: str, config: str, success: bool, static: bool = False) -> TrialResult:
    return TrialResult(method, config, 0, success, success, static, False, 100, 5.0, 6.0, 5.0, 5.0, 0.001)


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
    assert "free_static_collisions_within_5pct" in done_when(results)


def test_success_statistics_fisher_and_the_claim():
    ours = [outcome("pqlf", "free50", k < 27) for k in range(30)]
    theirs = [outcome("table", "free50", k < 18) for k in range(30)]
    s = tables.success_stats(ours)
    assert s["n"] == 30 and math.isclose(s["mean"], 90.0) and s["ci_low"] < 90.0 < s["ci_high"] <= 100.0
    assert 0 < tables.fisher(ours, theirs) < 0.05 and tables.fisher(ours[:27], theirs[:18]) == 1.0
    ablated = [outcome("ql-ablated", "free50", False, static=k < 3) for k in range(30)]
    checks = done_when([*ours, *theirs, *ablated])
    assert checks["pqlf_beats_ablations"] and not checks["free_static_collisions_within_5pct"]
    assert [(c["a"], c["b"]) for c in checks["claims"]] == [("pqlf", "ql-ablated"), ("pqlf", "table")]
    assert tables.strongest_baseline([*ours, *theirs]) == "table"


@pytest.mark.slow
def test_quick_run_writes_every_table_figure_and_check(tmp_path):
    assert main(["--quick", "--out", str(tmp_path), "--workers", "1"]) == 0
    for name in ("report.md", "trials.csv", "moving_cost.csv", "detour_pct.csv", "moving_cost_grid.csv",
                 "detour_grid_pct.csv", "mean_decide_s.csv", "success.csv", "failures.csv", "table6.json",
                 "table11.csv", "table12.json", "done_when.json", "summary.json"):  # fmt: skip
        assert (tmp_path / name).stat().st_size > 0, name
    figures = {p.name for p in (tmp_path / "figures").glob("*.png")}
    assert {f"fig{k}" for k in (5, 7, 8, 9, 10, 11, 12, 13)} == {name.split("_")[0] for name in figures}
    for algo in ("ql", "pqlf", "pqlf-paper"):  # Fig. 5's second seed, on Regular100 alone
        assert (tmp_path / "models" / "regular100" / "s1" / algo / "history.csv").is_file(), algo
    assert json.loads((tmp_path / "models" / "pqlf" / "model.json").read_text())["metadata"]["learner"] == "evidence"
    checks = json.loads((tmp_path / "done_when.json").read_text())
    assert {"pqlf_beats_ablations", "claims", "free_static_collisions_within_5pct", "targets"} <= set(checks)
    rivals = {r["rival"] for r in checks["targets"]["rivals"]}
    assert checks["targets"]["overall"]["n"] == 9 and rivals == {"table", "ql-ablated", "mlp-ablated"}
    recorded = checks["fixed_float_recorded_agreement"]  # the float network beside every shipped decision
    assert set(recorded) == {"mlp", "pqlf", "pqlf-paper"} and all(r["decisions"] > 0 for r in recorded.values())
    assert {c["b"] for c in checks["claims"]} == {"ql-ablated", "mlp-ablated", "table"}
    report = (tmp_path / "report.md").read_text()
    for heading in ("Table 2 —", "Table 2b", "Table 3 —", "Table 3b", "Table 4", "Table 5", "Table 6", "Table 11",
                    "Table 12", "Tables 9–10", "Does PQLF beat the ablations", "Failures by cause",
                    "Per-scenario upper bound", "Arbitration overrides", "Confirmation run", "Barnard", "Wilson",
                    "not reproduced", "pqlf-ablated", "20000–20000", "Float ↔ fixed point agreement",
                    "sensitivity of pqlf-paper", "Targets for pqlf as deployed", "What PQLF learned"):  # fmt: skip
        assert heading in report, heading
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["seconds"] > 0 and summary["commit"]
    trials = (tmp_path / "trials.csv").read_text().splitlines()
    assert ",confirm," in "\n".join(trials) and "cause" in trials[0]
