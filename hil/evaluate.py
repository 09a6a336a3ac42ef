"""``python -m hil.evaluate --trials 30 --out DIR``: every method on the nine configurations, beside the paper.

For speed each method drives the ``sim_stub`` plant in-process (the bus is
the HIL bench's business, ``hil/bench.py``): per tick the plant's sensors are
read, the navigator decides (timed with ``perf_counter_ns``), and the command
is applied for one 100 ms tick. A trial ends at the goal (success), at the
first collision (failure) or after ``max_ticks``. Trial ``k`` of a
configuration uses scenario seed ``k`` (training never sees seeds below
1 000 000). Trials run through ``concurrent.futures`` (a process pool by
default; any ``Executor`` can be passed to :func:`run_trials`).
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import subprocess
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Final

import numpy as np
from scipy import stats

from controller.files import write_json_atomic, write_text_atomic
from hil import baselines as bl
from hil.paper_values import TABLE2_MOVING_COST, TABLE3_DETOUR_PCT, TABLE4_TIME_S, TABLE5_SUCCESS_PCT
from sim_stub import Plant, Scenario

CONFIGS: Final = tuple((m, n) for m in ("regular", "random", "free") for n in (50, 100, 150))
METHODS: Final = ("local", "global", "naive", "bug2", "table", "mlp", "ql", "pqlf")
BASELINES: Final = ("local", "global", "naive", "bug2", "table", "mlp", "ql")


@dataclass(frozen=True)
class Trial:
    method: str
    map_type: str
    n_obstacles: int
    seed: int
    models: str
    """Folder with perceptron/model.json, ql/qtable.json, pqlf/model.json."""
    max_ticks: int = 3000


@dataclass
class TrialResult:
    method: str
    config: str
    seed: int
    success: bool
    at_goal: bool
    collision_static: bool
    collision_dynamic: bool
    ticks: int
    travelled_m: float
    manhattan_m: float
    straight_m: float
    shortest_m: float
    mean_decide_s: float

    @property
    def moving_cost(self) -> float:
        return self.travelled_m / self.manhattan_m

    @property
    def detour_pct(self) -> float:
        return 100.0 * (self.travelled_m - self.shortest_m) / self.shortest_m


def make_navigator(method: str, models: Path) -> bl.Navigator:
    """The navigator of ``method``; learned ones load their model from ``models``."""
    from controller.mlp import DenseReluNetwork

    if method in ("global", "local", "naive"):
        return bl.ReplanningNavigator(method)
    if method == "bug2":
        return bl.Bug2Navigator()
    if method == "table":
        return bl.table_navigator()
    if method == "mlp":
        return bl.network_navigator("mlp", DenseReluNetwork.load(models / "perceptron"))
    if method == "pqlf":
        return bl.network_navigator("pqlf", DenseReluNetwork.load(models / "pqlf"))
    if method == "ql":
        from training.qlearning import QTable

        return bl.qtable_navigator(QTable.load(models / "ql" / "qtable.json"))
    raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")


def run_trial(trial: Trial) -> TrialResult:
    """One seeded trial (see the module docstring)."""
    scenario = Scenario.generate(trial.map_type, trial.n_obstacles, trial.seed)
    plant = Plant(scenario)
    nav = make_navigator(trial.method, Path(trial.models))
    nav.reset(scenario)
    goal = (float(scenario.goal[0]), float(scenario.goal[1]))
    held = [float(plant.config.sonar.max_range_cm)] * 3
    spent_ns = 0
    while plant.ticks < trial.max_ticks and not plant.at_goal() and not plant.collided:
        for k, value in enumerate(plant.read_sonars()):
            if value is not None:
                held[k] = float(value)
        obs = bl.Observation((held[0], held[1], held[2]), plant.read_position(), plant.read_heading(), goal)
        t0 = time.perf_counter_ns()
        command = nav.decide(obs)
        spent_ns += time.perf_counter_ns() - t0
        plant.step(0.1, command.steering_deg, command.speed_mps)
    at_goal = plant.at_goal()
    return TrialResult(trial.method, f"{trial.map_type}{trial.n_obstacles}", trial.seed, at_goal and not plant.collided,
                       at_goal, plant.collisions_static > 0, plant.collisions_dynamic > 0, plant.ticks,
                       plant.distance_m, scenario.manhattan_m, scenario.straight_m, scenario.shortest_m,
                       spent_ns / 1e9 / max(plant.ticks, 1))  # fmt: skip


def run_trials(trials: Sequence[Trial], executor: Executor | None = None, workers: int = 2) -> list[TrialResult]:
    """All trials, in order, through ``executor`` (a process pool of ``workers`` by default)."""
    if executor is not None:
        return list(executor.map(run_trial, trials, chunksize=4))
    if workers <= 1:
        return [run_trial(t) for t in trials]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(run_trial, trials, chunksize=4))


# --- tables ------------------------------------------------------------------------------------


def _mean(values: Iterable[float]) -> float:
    v = list(values)
    return float(np.mean(v)) if v else math.nan


def metric_table(results: Sequence[TrialResult], metric: str) -> dict[str, dict[str, float]]:
    """config → method → mean of ``metric`` (path metrics over successful trials only)."""
    out: dict[str, dict[str, float]] = {}
    for m, n in CONFIGS:
        cfg = f"{m}{n}"
        out[cfg] = {}
        for method in METHODS:
            rows = [r for r in results if r.config == cfg and r.method == method]
            if metric in ("moving_cost", "detour_pct"):
                rows = [r for r in rows if r.success]
            out[cfg][method] = _mean(100.0 * r.success if metric == "success" else getattr(r, metric) for r in rows)
    return out


def markdown_table(title: str, ours: dict[str, dict[str, float]], paper: dict[str, dict[str, float | None]] | None,
                   fmt: str, note: str = "") -> str:  # fmt: skip
    methods = [m for m in METHODS if any(not math.isnan(ours[c].get(m, math.nan)) for c in ours)]
    paper_cols = list(next(iter(paper.values())).keys()) if paper else []
    head = ["config", *methods, *(f"paper {p}" for p in paper_cols)]
    lines = [f"### {title}", "", note, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for cfg, row in ours.items():
        cells = [cfg, *(format(row[m], fmt) for m in methods)]
        if paper:
            cells += ["—" if paper[cfg][p] is None else f"{paper[cfg][p]}" for p in paper_cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table_csv(ours: dict[str, dict[str, float]]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["config", *METHODS])
    for cfg, row in ours.items():
        w.writerow([cfg, *(f"{row.get(m, math.nan):.6g}" for m in METHODS)])
    return out.getvalue()


def results_csv(results: Sequence[TrialResult]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    names = list(asdict(results[0]).keys()) if results else []
    w.writerow([*names, "moving_cost", "detour_pct"])
    for r in results:
        w.writerow([*asdict(r).values(), f"{r.moving_cost:.6f}", f"{r.detour_pct:.6f}"])
    return out.getvalue()


def success_test(results: Sequence[TrialResult], a: str, b: str) -> dict[str, float]:
    """Success rate of ``a`` and ``b`` over all trials and Welch's two-sample t-test on the 0/1 outcomes."""
    xa = np.array([r.success for r in results if r.method == a], dtype=float)
    xb = np.array([r.success for r in results if r.method == b], dtype=float)
    t, p = stats.ttest_ind(xa, xb, equal_var=False)
    return {"a": a, "b": b, "rate_a": float(xa.mean()), "rate_b": float(xb.mean()), "n_a": len(xa),
            "n_b": len(xb), "t": float(t), "p": float(p)}  # fmt: skip


def done_when(results: Sequence[TrialResult]) -> dict[str, Any]:
    tests = [success_test(results, "pqlf", other) for other in ("table", "ql")]
    free_static = {
        f"{method}@{cfg}": _mean(r.collision_static for r in results if r.method == method and r.config == cfg)
        for method in METHODS for cfg in ("free50", "free100", "free150")
    }  # fmt: skip
    return {
        "pqlf_beats_table_and_ql": all(t["rate_a"] > t["rate_b"] for t in tests),
        "success_tests": tests,
        "free_static_collision_rate": free_static,
        "free_static_collisions_within_5pct": all(v <= 0.05 for v in free_static.values() if not math.isnan(v)),
    }


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True, check=True)
        return out.stdout.strip() + (" (working tree has uncommitted changes)" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


# --- training the learned methods ----------------------------------------------------------------


def train_models(models: Path, quick: bool, seed: int) -> None:
    """Perceptron (if missing), Q-learning and PQLF into ``models``; small budgets with ``quick``."""
    from controller.mlp import DenseReluNetwork
    from training import pqlf, qlearning
    from training.perceptron import PerceptronConfig
    from training.perceptron import train as train_perceptron

    perceptron_dir = models / "perceptron"
    if not (perceptron_dir / "model.json").is_file():
        config = replace(PerceptronConfig(), max_epochs=30 if quick else 1000)
        train_perceptron(config, seed).network.save(perceptron_dir / "model.json")
    perceptron = DenseReluNetwork.load(perceptron_dir)
    ql_cfg = replace(qlearning.QLearningConfig(), episodes=9 if quick else 600, max_steps=300 if quick else 1000)
    qlearning.train(ql_cfg, seed).table.save(models / "ql" / "qtable.json")
    pq_cfg = replace(pqlf.PqlfConfig(), episodes=3 if quick else 300, max_steps=300 if quick else 1000,
                     prior_samples=2000 if quick else 20_000)  # fmt: skip
    state = pqlf.train(pq_cfg, seed, perceptron)
    pqlf.to_network(state.params, pq_cfg, seed, state.episodes_done).save(models / "pqlf" / "model.json")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m hil.evaluate", description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=30, help="seeded trials per configuration and method")
    p.add_argument("--out", type=Path, required=True, help="folder for the tables, CSVs and report")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes")
    p.add_argument("--quick", action="store_true", help="few trials, small budgets (a smoke run, < 2 min)")
    p.add_argument("--models", type=Path, help="use trained models from here instead of training them")
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset of methods")
    p.add_argument("--seed", type=int, default=0, help="training seed of the learned methods")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    started = time.perf_counter()
    out: Path = args.out
    models = args.models or out / "models"
    if args.models is None:
        train_models(models, args.quick, args.seed)
    trials_per = 2 if args.quick else args.trials
    max_ticks = 1500 if args.quick else 3000
    methods = [m for m in args.methods.split(",") if m]
    trials = [Trial(meth, m, n, s, str(models), max_ticks) for meth in methods for m, n in CONFIGS
              for s in range(trials_per)]  # fmt: skip
    results = run_trials(trials, workers=args.workers)
    write_text_atomic(out / "trials.csv", results_csv(results))
    sections = []
    for name, metric, paper, fmt in (
        ("Table 2 — moving cost (travelled / Manhattan, successful trials)", "moving_cost", TABLE2_MOVING_COST, ".2f"),
        ("Table 3 — detour % (successful trials)", "detour_pct", TABLE3_DETOUR_PCT, ".1f"),
        ("Table 4 — computation time per step (s)", "mean_decide_s", TABLE4_TIME_S, ".2e"),
        ("Table 5 — success rate (%)", "success", None, ".1f"),
    ):
        table = metric_table(results, metric)
        write_text_atomic(out / f"{metric}.csv", table_csv(table))
        sections.append(markdown_table(name, table, paper, fmt))
    sections.append(f"Paper Table 5 (per map type): {TABLE5_SUCCESS_PCT}\n")
    checks = done_when(results) if {"pqlf", "table", "ql"} <= set(methods) else {}
    seconds = time.perf_counter() - started
    header = (f"# Evaluation\n\ncommit: {git_commit()}\n\ntrials per configuration: {trials_per}; "
              f"wall time {seconds:.0f} s on {args.workers} worker(s)\n\n"
              "Methods run in-process on the sim_stub plant (not over the bus). Tables 9–10 (energy in kWh) "
              "are not reproduced: they do not belong to a robot-navigation task.\n\n")  # fmt: skip
    write_text_atomic(out / "report.md", header + "\n".join(sections))
    write_json_atomic(out / "done_when.json", checks)
    for t in checks.get("success_tests", []):
        print(f"success {t['a']} {100 * t['rate_a']:.1f} % vs {t['b']} {100 * t['rate_b']:.1f} % "
              f"(n {t['n_a']}/{t['n_b']}): Welch t = {t['t']:.3f}, p = {t['p']:.3g}")  # fmt: skip
    print(f"evaluation: {len(results)} trials in {seconds:.0f} s; report in {out}/report.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
