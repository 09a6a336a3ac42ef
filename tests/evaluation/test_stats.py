"""The evaluation's like-for-like parts: grid metrics, the goal-circle detour, exact tests, failures, ablation."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from controller.policies import Policy, PolicyInput
from evaluation.report import stats as evaluation_stats
from evaluation.report import tables
from evaluation.trials import TrialResult, run_controller
from hil.trial import detour_pct, grid_steps
from sim_stub import Scenario
from sim_stub.geometry import Boxes
from sim_stub.grid import path_steps, steps_4connected

RANGES = {"development": 10_000, "evaluation": 0, "confirmation": 20_000}


def result(method: str, seed: int, success: bool, static: bool = False, dynamic: bool = False) -> TrialResult:
    return TrialResult(method, "free50", seed, success, success, static, dynamic, 100, 5.0, 6.0, 5.0, 5.0, 0.001)


def test_4connected_steps_go_around_a_wall_and_count_diagonals_twice():
    free = np.ones((5, 5), dtype=bool)
    free[1:5, 2] = False  # a wall with a gap at the top row
    dist = steps_4connected(free, (4, 0))
    assert dist[4, 4] == 4 + 4 + 4 and dist[2, 2] == -1
    assert path_steps(np.array([[0, 0], [1, 1], [1, 2]])) == 3


def test_a_straight_run_has_no_grid_detour_and_no_negative_continuous_one():
    scenario = Scenario.from_layout((4.0, 4.0), Boxes(np.zeros((0, 2)), np.zeros((0, 2))), (2.1, 0.5), (2.1, 3.5))
    line = np.stack([np.full(200, 2.1), np.linspace(0.5, 3.5 - 0.29, 200)], axis=1)  # stops inside the goal circle
    grid = grid_steps(scenario, line)
    assert grid.detour_pct == 0.0 and grid.moving_cost == pytest.approx(14 / 15)
    travelled = float(np.hypot(*np.diff(line, axis=0).T).sum())
    assert detour_pct(travelled, scenario.shortest_m) == pytest.approx(0.0, abs=0.5)  # the old formula: −9.7 %


def test_proportion_intervals_and_exact_tests_are_scipys():
    p = tables.proportion(27, 30)
    assert p["wilson"][0] < 0.9 < p["wilson"][1] and p["clopper_pearson"][0] < p["wilson"][0]
    c = tables.compare_proportions(27, 30, 18, 30)
    assert c["fisher_p"] == pytest.approx(stats.fisher_exact([[27, 3], [18, 12]]).pvalue)
    assert 0 < c["barnard_p"] < 0.05 and tables.compare_proportions(30, 30, 30, 30)["barnard_p"] == 1.0
    m = evaluation_stats.compare_means([1.0, 1.1, 1.2, 1.05], [1.3, 1.4, 1.35, 1.5])
    assert m["ci_low"] < m["diff"] < m["ci_high"] < 0 and m["welch_p"] < 0.05


def test_failures_know_their_cause_and_who_solved_the_scenario():
    results = [result("pqlf", 0, True), result("table", 0, False, static=True), result("pqlf", 1, False),
               result("table", 1, False, dynamic=True)]  # fmt: skip
    rows = evaluation_stats.failures(results, ["pqlf", "table"])
    assert [(r["method"], r["seed"], r["cause"], r["solved_by"]) for r in rows] == [
        ("table", 0, "static collision", "pqlf"),
        ("pqlf", 1, "timeout", ""),
        ("table", 1, "moving collision", ""),
    ]
    assert evaluation_stats.upper_bound(results, ["pqlf", "table"])["free50"] == 50.0
    checks = evaluation_stats.done_when([*(result("pqlf", k, k < 29) for k in range(30)),
                           *(result("ql-ablated", k, k < 18) for k in range(30))])  # fmt: skip
    assert checks["pqlf_beats_ablations_significantly"] and checks["claims"][0]["fisher_p"] < 0.01
    assert not checks["pqlf_paper_beats_ablations"]  # not run: no claim


def test_the_shipped_pqlf_claim_is_not_the_paper_recipes():
    """Table 11's claim is judged per method: the paper's recipe losing to an ablation leaves PQLF's win standing."""
    checks = evaluation_stats.done_when([*(result("pqlf", k, True) for k in range(30)),
                           *(result("pqlf-paper", k, k < 10) for k in range(30)),
                           *(result("mlp-ablated", k, k < 20) for k in range(30))])  # fmt: skip
    assert checks["pqlf_beats_ablations_significantly"]
    assert not checks["pqlf_paper_beats_ablations"] and not checks["pqlf_paper_beats_ablations_significantly"]


class AlwaysClear(Policy):
    """Answers "clear" on every tick: only arbitration keeps it off the obstacles."""

    def decide(self, obs: PolicyInput) -> int:
        return 0


def test_an_ablated_policy_executes_its_own_class_and_is_never_overridden():
    scenario = Scenario.generate("regular", 100, 10_001)
    deployed = run_controller(scenario, AlwaysClear(), 600)
    ablated = run_controller(scenario, AlwaysClear(), 600, arbitrate=False)
    assert sum(deployed.controller.overrides.values()) > 0 and not ablated.controller.overrides
    assert ablated.class_pairs[1:, 1:].sum() == 0  # never a manoeuvre: it drives on while blocked
    assert not math.isnan(ablated.plant.distance_m)


def test_confirmation_reports_overlap_and_the_strict_reading():
    """270/270 against 269/270 of a confirmation: no difference (Fisher p = 1), intervals that overlap, and the
    strict reading says no — a rate of 1 lies outside the interval of any confirmation short of n/n."""
    evaluation = [result("pqlf", k, True) for k in range(270)]
    confirmation = [replace(result("pqlf", k, k > 0), variant="confirm") for k in range(270)]
    section = evaluation_stats.confirmation_section([*evaluation, *confirmation], ["pqlf"], RANGES, 30)
    row = next(line for line in section.splitlines() if line.startswith("| pqlf |"))
    assert row.endswith("| 1 | yes | no |"), row
    far = [replace(result("pqlf", k, k >= 60), variant="confirm") for k in range(270)]
    section = evaluation_stats.confirmation_section([*evaluation, *far], ["pqlf"], RANGES, 30)
    row = next(line for line in section.splitlines() if line.startswith("| pqlf |"))
    assert row.endswith("| no | no |"), row
