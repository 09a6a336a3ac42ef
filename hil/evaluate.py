"""``python -m hil.evaluate --trials 30 --out DIR``: every method on the nine configurations, beside the paper.

Steps: (1) train what is learned — the perceptron (if ``--models`` does not
hold one), tabular Q-learning, PQLF and the PQLF variants of the sensitivity
table — in parallel jobs; (2) run every trial through ``concurrent.futures``
(a process pool by default; any ``Executor`` can be passed to
:func:`run_trials`); (3) write the tables (Markdown in ``report.md``, CSV
beside it), the figures (``figures/``), ``trials.csv``, ``done_when.json``
and ``summary.json``.

A trial drives the ``sim_stub`` plant in-process (the bus is the HIL bench's
business, ``hil/bench.py``), one 100 ms tick at a time: the plant's sensors
are read, the method decides, and its command drives the plant for a tick.

- The class methods (table, MLP, Q-learning, PQLF) are the firmware model:
  ``controller.loop.Controller`` with the policy backend that ships, ``fixed``
  (the fixed-point integer network of ``export.quantize``) for MLP and PQLF,
  the seven-case table, and the Q-table as a policy backend
  (``training.qlearning.QTablePolicy``), ticked in lockstep over an in-memory
  link (``hil.lockstep.drive_controller``). Its per-step time is the
  controller's own tick compute time (poll, decide, send).
- The planners (Local / Global / Naïve re-planning, Bug2) are navigators
  (``hil.baselines``), their ``decide`` timed with ``perf_counter_ns``.

A trial ends at the goal (success), at the first collision (failure) or after
``max_ticks`` (a timeout, failure). Trial ``k`` of a configuration uses
scenario seed ``k`` (training never sees seeds below 1 000 000).
"""

from __future__ import annotations

import argparse
import csv
import functools
import io
import json
import os
import shutil
import subprocess
import time
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Final, cast

import numpy as np

from controller.cli_args import HelpFormatter
from controller.files import write_json_atomic, write_text_atomic
from controller.fixed_point import FIXED_POINT_FILENAME, FixedPointModel
from controller.loop import ControllerConfig
from controller.policies import FixedPointPolicy, Policy, TablePolicy
from controller.steering import NUM_CLASSES
from hil import baselines as bl
from hil import figures
from hil import paper_tables as pt
from hil.executors import PROCESS, check_spec, open_executor
from hil.lockstep import ControllerRun, drive_controller
from hil.paper_tables import BASELINES, CONFIGS, METHODS, done_when, metric_table
from hil.paper_values import TABLE2_MOVING_COST, TABLE3_DETOUR_PCT, TABLE4_TIME_S, TABLE5_SUCCESS_PCT
from hil.trial import controller_config
from sim_stub import TICK_S, Plant, Scenario

__all__ = ["BASELINES", "CONFIGS", "METHODS", "Trial", "TrialResult", "done_when", "drive", "metric_table",
           "run_trial", "run_trials"]  # fmt: skip

CLASS_METHODS: Final = ("table", "mlp", "ql", "pqlf")
"""The methods that run through the controller; the others are navigators."""
NETWORK_FOLDERS: Final = {"mlp": "perceptron", "pqlf": "pqlf"}
"""Where each network method's model lives under the models folder."""

UNSEEN: Final = ("random", 125)
"""Fig. 12's unseen environment: an obstacle count no method was trained on."""
SENSITIVITY_CONFIG: Final = ("regular", 100)
"""The paper's Table 12 environment."""


@dataclass(frozen=True)
class Budget:
    """How much is trained and run: the full evaluation or ``--quick``."""

    trials: int
    max_ticks: int
    perceptron_epochs: int
    ql_episodes: int
    pqlf_episodes: int
    train_max_steps: int


FULL: Final = Budget(trials=30, max_ticks=3000, perceptron_epochs=1000, ql_episodes=600, pqlf_episodes=400,
                     train_max_steps=1000)  # fmt: skip
QUICK: Final = Budget(trials=1, max_ticks=500, perceptron_epochs=20, ql_episodes=9, pqlf_episodes=2,
                      train_max_steps=150)  # fmt: skip


@dataclass(frozen=True)
class Trial:
    method: str
    map_type: str
    n_obstacles: int
    seed: int
    models: str
    """Folder with perceptron/model.json, ql/qtable.json, pqlf/model.json."""
    max_ticks: int = 3000
    variant: str = ""
    """A sensitivity variant's name ("" for the main models)."""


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
    variant: str = ""
    blocked_ticks: int = 0
    """Class methods: deciding ticks (not stopped) on which a sonar was blocked ..."""
    deviating_ticks: int = 0
    """... and on which the executed class differed from the table's."""
    class_pairs: tuple[int, ...] = field(default=(), repr=False)
    """Class methods: 8 × 8 counts (table class, executed class), row-major."""

    @property
    def moving_cost(self) -> float:
        return self.travelled_m / self.manhattan_m

    @property
    def detour_pct(self) -> float:
        return 100.0 * (self.travelled_m - self.shortest_m) / self.shortest_m


def fixed_point_model(folder: Path) -> FixedPointModel:
    """The shipped form of the network in ``folder``: its ``fixed_point.json``, else quantised from ``model.json``.

    Quantised as ``python -m export`` does without a dataset (calibrated on a seeded uniform sample).
    """
    path = folder / FIXED_POINT_FILENAME
    if path.is_file():
        return FixedPointModel.load(path)
    import hashlib

    from controller.mlp import MODEL_FILENAME, DenseReluNetwork
    from export.__main__ import quantize_for_export  # onnx and the C build: only when not prepared

    model_file = folder / MODEL_FILENAME
    sha = hashlib.sha256(model_file.read_bytes()).hexdigest()
    return quantize_for_export(DenseReluNetwork.load(model_file), None, sha)


def prepare_fixed_point(models: Path, sensitivity: bool) -> None:
    """Write ``fixed_point.json`` beside every trained network, once, before the trials load them."""
    folders = [models / name for name in NETWORK_FOLDERS.values()]
    if sensitivity:
        folders += sorted((models / "sensitivity").glob("*/pqlf"))
    for folder in folders:
        if (folder / "model.json").is_file() and not (folder / FIXED_POINT_FILENAME).is_file():
            fixed_point_model(folder).save(folder / FIXED_POINT_FILENAME)


@functools.lru_cache(maxsize=32)
def shipped_policy(method: str, models: Path) -> Policy:
    """The shipped policy backend of a class method (stateless, so kept per worker process)."""
    if method == "table":
        return TablePolicy()
    if method in NETWORK_FOLDERS:
        return FixedPointPolicy(fixed_point_model(models / NETWORK_FOLDERS[method]))
    if method == "ql":
        from training.qlearning import QTable, QTablePolicy

        return QTablePolicy(QTable.load(models / "ql" / "qtable.json"))
    raise ValueError(f"{method!r} is not a class method ({', '.join(CLASS_METHODS)})")


def make_navigator(method: str) -> bl.Navigator:
    """The navigator of a planner."""
    if method in ("global", "local", "naive"):
        return bl.ReplanningNavigator(method)
    if method == "bug2":
        return bl.Bug2Navigator()
    raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")


def drive(scenario: Scenario, nav: bl.Navigator, max_ticks: int, plant: Plant | None = None) -> tuple[Plant, int]:
    """Run ``nav`` on a fresh plant of ``scenario`` until goal, collision or ``max_ticks``; (plant, decide ns)."""
    plant = plant or Plant(scenario)
    nav.reset(scenario)
    goal = (float(scenario.goal[0]), float(scenario.goal[1]))
    held = [float(plant.config.sonar.max_range_cm)] * 3
    spent_ns = 0
    while plant.ticks < max_ticks and not plant.at_goal() and not plant.collided:
        for k, value in enumerate(plant.read_sonars()):
            if value is not None:
                held[k] = float(value)
        obs = bl.Observation((held[0], held[1], held[2]), plant.read_position(), plant.read_heading(), goal)
        t0 = time.perf_counter_ns()
        command = nav.decide(obs)
        spent_ns += time.perf_counter_ns() - t0
        plant.step(TICK_S, command.steering_deg, command.speed_mps)
    return plant, spent_ns


def run_controller(scenario: Scenario, policy: Policy, max_ticks: int, arbitrate: bool = True,
                   keep_readings: bool = False) -> ControllerRun:  # fmt: skip
    """A class method's trial: the controller commissioned for ``scenario`` (``hil.trial.controller_config``)."""
    config: ControllerConfig = replace(controller_config(scenario), arbitrate=arbitrate)
    return drive_controller(scenario, policy, config, max_ticks, keep_readings)


def run_trial(trial: Trial) -> TrialResult:
    """One seeded trial (see the module docstring)."""
    scenario = Scenario.generate(trial.map_type, trial.n_obstacles, trial.seed)
    pairs: tuple[int, ...] = ()
    if trial.method in CLASS_METHODS:
        run = run_controller(scenario, shipped_policy(trial.method, Path(trial.models)), trial.max_ticks)
        plant, spent_ns = run.plant, run.compute_ns
        pairs = tuple(int(v) for v in run.class_pairs.ravel())
    else:
        plant, spent_ns = drive(scenario, make_navigator(trial.method), trial.max_ticks)
    counts = np.reshape(pairs, (NUM_CLASSES, NUM_CLASSES)) if pairs else np.zeros((NUM_CLASSES, NUM_CLASSES))
    blocked = int(counts[1:].sum())
    deviating = int(counts.sum() - np.trace(counts))
    at_goal = plant.at_goal()
    return TrialResult(trial.method, f"{trial.map_type}{trial.n_obstacles}", trial.seed, at_goal and not plant.collided,
                       at_goal, plant.collisions_static > 0, plant.collisions_dynamic > 0, plant.ticks,
                       plant.distance_m, scenario.manhattan_m, scenario.straight_m, scenario.shortest_m,
                       spent_ns / 1e9 / max(plant.ticks, 1), trial.variant, blocked, deviating, pairs)  # fmt: skip


def run_trials(trials: Sequence[Trial], executor: Executor | None = None, workers: int = 2) -> list[TrialResult]:
    """All trials, in order, through ``executor`` (a process pool of ``workers`` by default)."""
    if executor is not None:
        return list(executor.map(run_trial, trials, chunksize=4))
    if workers <= 1:
        return [run_trial(t) for t in trials]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(run_trial, trials, chunksize=4))


def results_csv(results: Sequence[TrialResult]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    names = [k for k in (asdict(results[0]) if results else {}) if k != "class_pairs"]
    w.writerow([*names, "moving_cost", "detour_pct"])
    for r in results:
        row = asdict(r)
        w.writerow([*(row[k] for k in names), f"{r.moving_cost:.6f}", f"{r.detour_pct:.6f}"])
    return out.getvalue()


# --- training the learned methods ----------------------------------------------------------------


@dataclass(frozen=True)
class TrainJob:
    algo: str
    """"ql" or "pqlf"."""
    out: str
    """Folder the model (and its curves) go to."""
    seed: int
    episodes: int
    max_steps: int
    perceptron: str = ""
    overrides: tuple[tuple[str, float], ...] = ()
    """PQLF hyperparameters changed from the defaults (sensitivity variants)."""


def train_job(job: TrainJob) -> dict[str, Any]:
    """Train one model into ``job.out``; returns its summary (wall seconds included)."""
    from controller.mlp import DenseReluNetwork
    from training import pqlf, qlearning
    from training.rl_common import write_curves

    started = time.perf_counter()
    out = Path(job.out)
    if job.algo == "ql":
        ql_cfg = replace(qlearning.QLearningConfig(), episodes=job.episodes, max_steps=job.max_steps)
        ql_state = qlearning.train(ql_cfg, job.seed)
        ql_state.table.save(out / "qtable.json")
        write_curves(ql_state.history, out, "Q-learning")
        history = ql_state.history
    else:
        overrides: dict[str, Any] = dict(job.overrides)
        pq_cfg = replace(pqlf.PqlfConfig(), episodes=job.episodes, max_steps=job.max_steps, **overrides)
        pq_state = pqlf.train(pq_cfg, job.seed, DenseReluNetwork.load(Path(job.perceptron)))
        network = pqlf.to_network(pq_state.params, pq_state.prior, pq_cfg, job.seed, pq_state.episodes_done)
        network.save(out / "model.json")
        write_curves(pq_state.history, out, "PQLF")
        history = pq_state.history
    last = history[-50:]
    return {"algo": job.algo, "out": job.out, "overrides": dict(job.overrides), "episodes": len(history),
            "seconds": round(time.perf_counter() - started, 1),
            "last50_success": float(np.mean([r.success for r in last])) if last else None}  # fmt: skip


def sensitivity_variants() -> list[tuple[str, tuple[tuple[str, float], ...]]]:
    """(name, overrides) of every Table 12 value that is not already our default."""
    from hil.paper_values import TABLE12_SENSITIVITY

    defaults = sensitivity_defaults()
    field_of = {"alpha": "learning_rate", "gamma": "gamma", "epsilon": "epsilon"}
    assert set(field_of) == set(TABLE12_SENSITIVITY)
    return [(pt.variant_name(param, value), ((field_of[param], value),))
            for param, values in TABLE12_SENSITIVITY.items() for value in values
            if not np.isclose(value, defaults[param])]  # fmt: skip


def sensitivity_defaults() -> dict[str, float]:
    from training.pqlf import PqlfConfig

    c = PqlfConfig()
    return {"alpha": c.learning_rate, "gamma": c.gamma, "epsilon": c.epsilon}


def train_perceptron_into(folder: Path, epochs: int, seed: int) -> None:
    """The supervised perceptron with its accuracy history (Fig. 7's data) and plot."""
    from training.perceptron import PerceptronConfig
    from training.perceptron import train as train_perceptron
    from training.report import plot_accuracy, write_history

    result = train_perceptron(replace(PerceptronConfig(), max_epochs=epochs), seed)
    result.network.save(folder / "model.json")
    write_history(result.history, folder / "history.csv")
    plot_accuracy(result.history, folder / "accuracy.png")


def train_models(models: Path, budget: Budget, seed: int, workers: int, sensitivity: bool) -> list[dict[str, Any]]:
    """Perceptron (if missing), then Q-learning, PQLF and the sensitivity variants in parallel jobs."""
    started = time.perf_counter()
    perceptron_dir = models / "perceptron"
    if not (perceptron_dir / "model.json").is_file():
        train_perceptron_into(perceptron_dir, budget.perceptron_epochs, seed)
    summaries = [{"algo": "perceptron", "seconds": round(time.perf_counter() - started, 1)}]
    common = {"seed": seed, "max_steps": budget.train_max_steps, "perceptron": str(perceptron_dir)}
    jobs = [TrainJob("pqlf", str(models / "pqlf"), episodes=budget.pqlf_episodes, **common)]  # type: ignore[arg-type]
    if sensitivity:
        jobs += [TrainJob("pqlf", str(models / "sensitivity" / name / "pqlf"), episodes=budget.pqlf_episodes,
                          overrides=overrides, **common)  # type: ignore[arg-type]
                 for name, overrides in sensitivity_variants()]  # fmt: skip
    jobs.append(TrainJob("ql", str(models / "ql"), episodes=budget.ql_episodes, **common))  # type: ignore[arg-type]
    if workers <= 1:
        return summaries + [train_job(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return summaries + list(pool.map(train_job, jobs))


# --- the run ---------------------------------------------------------------------------------------


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True, check=True)
        return out.stdout.strip() + (" (working tree has uncommitted changes)" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def build_trials(methods: Sequence[str], models: Path, budget: Budget, sensitivity: bool) -> list[Trial]:
    """Main trials (methods × nine configurations), the unseen configuration, the sensitivity variants."""
    seeds = range(budget.trials)
    trials = [Trial(meth, m, n, s, str(models), budget.max_ticks) for meth in methods for m, n in CONFIGS
              for s in seeds]  # fmt: skip
    trials += [Trial(meth, *UNSEEN, s, str(models), budget.max_ticks) for meth in methods for s in seeds]
    if sensitivity:
        trials += [Trial("pqlf", *SENSITIVITY_CONFIG, s, str(models / "sensitivity" / name), budget.max_ticks, name)
                   for name, _ in sensitivity_variants() for s in seeds]  # fmt: skip
    return trials


def paper_tables(results: Sequence[TrialResult], out: Path, sensitivity: bool) -> list[str]:
    """Tables 2–6, 11, 12 and the outcome breakdown: Markdown sections, CSVs written into ``out``."""
    sections = [pt.failure_table(results)]
    for name, metric, paper, fmt, note in (
        ("Table 2 — moving cost (travelled / Manhattan)", "moving_cost", TABLE2_MOVING_COST, ".2f",
         "Mean over successful trials. In continuous space travelled / Manhattan can fall below 1."),
        ("Table 3 — detour % (vs the shortest collision-free path)", "detour_pct", TABLE3_DETOUR_PCT, ".1f",
         "Mean over successful trials."),
        ("Table 4 — computation time per step (s)", "mean_decide_s", TABLE4_TIME_S, ".2e",
         "Mean decision time per 100 ms tick, Python on this machine (the paper: MATLAB); for the class methods "
         "the controller's whole tick (poll, decide, send)."),
        ("Table 5 — success rate (%) per configuration", "success", None, ".1f",
         f"The paper reports success per map type only: {TABLE5_SUCCESS_PCT}."),
    ):  # fmt: skip
        table = metric_table(results, metric)
        write_text_atomic(out / f"{metric}.csv", pt.table_csv(table))
        sections.append(pt.markdown_table(name, table, paper, fmt, note))
    text6, rows6 = pt.table6(results)
    write_text_atomic(out / "table6.json", json.dumps(rows6, indent=1, default=float) + "\n")
    text11, rows11 = pt.table11(results)
    write_text_atomic(out / "table11.csv", pt.table_csv(rows11))
    sections += [text6, text11]
    if sensitivity:
        text12, rows12 = pt.table12(results, "".join(map(str, SENSITIVITY_CONFIG)), sensitivity_defaults())
        write_text_atomic(out / "table12.json", json.dumps(rows12, indent=1, default=float) + "\n")
        sections.append(text12)
    return sections


def write_figures(results: Sequence[TrialResult], models: Path, out: Path) -> list[str]:
    """Figs. 5, 7, 8 (copied from training) and 9–13 (from the trials) into ``out``; returns the file names."""
    out.mkdir(parents=True, exist_ok=True)
    for src, name in ((models / "pqlf" / "reward.png", "fig5_reward.png"),
                      (models / "perceptron" / "accuracy.png", "fig7_accuracy.png"),
                      (models / "pqlf" / "max_q.png", "fig8_max_q.png")):  # fmt: skip
        if src.is_file():
            shutil.copyfile(src, out / name)
    methods = [m for m in METHODS if pt.select(results, m)]
    figures.grouped_bars(metric_table(results, "moving_cost", methods=methods), methods, out / "fig9_moving_cost.png",
                         "Fig. 9 — moving cost (travelled / Manhattan)", "moving cost")  # fmt: skip
    figures.grouped_bars(metric_table(results, "detour_pct", methods=methods), methods, out / "fig10_detour.png",
                         "Fig. 10 — detour %", "detour %")  # fmt: skip
    figures.grouped_bars(metric_table(results, "mean_decide_s", methods=methods), methods, out / "fig11_time.png",
                         "Fig. 11 — computation time per step (s)", "seconds", log=True)  # fmt: skip
    unseen = f"{UNSEEN[0]}{UNSEEN[1]}"
    cost = {m: pt.metric_value(pt.select(results, m, [unseen]), "moving_cost") for m in methods}
    detour = {m: pt.metric_value(pt.select(results, m, [unseen]), "detour_pct") for m in methods}
    figures.unseen_bars(cost, detour, out / "fig12_unseen.png", f"Fig. 12 — unseen environment ({unseen})")
    by_map = {kind: {m: pt.metric_value(pt.select(results, m, [f"{kind}{n}" for n in (50, 100, 150)]), "success")
                     for m in methods} for kind in ("regular", "random", "free")}  # fmt: skip
    figures.success_by_map(by_map, TABLE5_SUCCESS_PCT, out / "fig13_success.png")
    return sorted(p.name for p in out.glob("*.png"))


def deviation_section(results: Sequence[TrialResult], method: str) -> str:
    """Where ``method`` acted otherwise than the table: executed class per table class, over the main trials."""
    rows = [r for r in cast(list[TrialResult], pt.select(results, method, pt.CONFIG_NAMES)) if r.class_pairs]
    if not rows:
        return ""
    counts = np.sum([np.reshape(r.class_pairs, (NUM_CLASSES, NUM_CLASSES)) for r in rows], axis=0)
    head = "| table class | ticks | " + " | ".join(f"→ {c}" for c in range(NUM_CLASSES)) + " |"
    lines = [f"### Where {method} departs from the table", "",
             "Share of ticks (%) on which each class was executed, per class the table would have taken "
             "(row 0: nothing blocked — the controller steers to the goal whatever the policy says).", "",
             head, "|" + "---|" * (NUM_CLASSES + 2)]  # fmt: skip
    for t in range(1, NUM_CLASSES):
        total = int(counts[t].sum())
        cells = [f"{100 * v / total:.0f}" if total else "—" for v in counts[t]]
        lines.append(f"| {t} | {total} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


SETTING_NOTES: Final = """## Where our setting differs from the paper's

- World: our own `sim_stub` plant (Regular / Random / Free rooms, 10 % moving obstacles, sonar noise and
  dropouts), not CoppeliaSim; the paper's baseline numbers come from G2RL's grid world [25]. The paper's
  columns are printed beside ours for orientation, not as a like-for-like comparison.
- Kinematics: 0.2 m/s, yaw rate limited to 90°/s. Manoeuvres that turn do so on the spot and the corridor
  class drives on; goal steering is rate-limited to 30° per tick (the controller's rule). At 0.2 m/s a
  manoeuvre turning at 90°/s sweeps a circle of 0.36 m radius around its centre and grazes what the sonars
  saw at 20 cm.
- Execution: the class-based methods (table, MLP, Q-learning, PQLF) are the firmware model itself: the
  controller (`controller.loop.Controller`, in lockstep over an in-memory link) with the policy backend that
  ships — the fixed-point integer network (`fixed`) for MLP and PQLF, the Q-table as a policy backend. The
  controller's arbitration lets them choose the manoeuvre while a sonar is blocked (< 20 cm); while nothing is
  blocked it steers to the goal. A sonar dropout is a reading not delivered: the controller keeps the last one
  (stopping if it grows stale). Training executes a class with the same executor (`controller.execute`; a test
  drives the controller and the training environment side by side).
- Reward (paper's G2RL form): k1 = −0.01 per step, +0.1 per guidance cell advanced, collision k1 + k2 with
  k2 = −1 (the paper's R_obs is "a large negative reward"; a collision ends the episode), goal +1.
- Tables 9–10 (energy in kWh and energy cost) are **not reproduced**: they do not belong to a
  robot-navigation task (the figures match an energy-management paper's), and nothing in this plant consumes
  or prices energy. Table 7 (vision comparison) and Table 8 / Fig. 14 (other DRL agents) are not reproduced
  either: they compare against agents we do not have.
"""


def report(header: dict[str, Any], sections: Sequence[str], checks: dict[str, Any]) -> str:
    lines = ["# Evaluation", "", f"commit: {header['commit']}", "",
             f"trials per configuration: {header['trials']}; wall time {header['seconds']:.0f} s "
             f"(training {header['train_seconds']:.0f} s, trials {header['trial_seconds']:.0f} s) on "
             f"{header['workers']} worker(s)", "",
             "Methods run in-process on the sim_stub plant (not over the bus); the class methods through the "
             "controller with the shipped (fixed-point) policy.", ""]  # fmt: skip
    for t in checks.get("success_tests", []):
        lines.append(f"- success {t['a']} {100 * t['rate_a']:.1f} % vs {t['b']} {100 * t['rate_b']:.1f} % "
                     f"(n {t['n_a']}/{t['n_b']}): Welch t = {t['t']:.3f}, p = {t['p']:.3g}")  # fmt: skip
    if checks:
        tests = checks.get("success_tests", [])
        significant = bool(tests) and all(t["p"] < 0.05 for t in tests)
        lines += [f"- PQLF's success rate higher than table's and Q-learning's: {checks['pqlf_beats_table_and_ql']}"
                  f" ({'significant' if significant else 'not significant'} at the 5 % level)",
                  f"- static collisions ≤ 5 % in every Free configuration: "
                  f"{checks['free_static_collisions_within_5pct']}", ""]  # fmt: skip
    return "\n".join(lines) + "\n" + SETTING_NOTES + "\n" + "\n".join(sections)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m hil.evaluate", description=__doc__.splitlines()[0], formatter_class=HelpFormatter
    )
    p.add_argument("--trials", type=int, help="seeded trials per configuration and method (default 30; quick 1)")
    p.add_argument("--out", type=Path, required=True, help="folder for the tables, CSVs, figures and report")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes")
    p.add_argument("--quick", action="store_true", help="few trials, small training budgets (a smoke run, < 2 min)")
    p.add_argument("--models", type=Path, help="use trained models from here instead of training them")
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset of methods")
    p.add_argument("--seed", type=int, default=0, help="training seed of the learned methods")
    p.add_argument(
        "--executor",
        type=check_spec,
        default=PROCESS,
        help="where trials run: 'process' (a pool of --workers), 'dask:local' (a LocalCluster on "
        "127.0.0.1 of --workers processes) or 'dask:tcp://HOST:PORT' (a running dask scheduler)",
    )
    p.add_argument("--no-sensitivity", action="store_true", help="skip Table 12 (its six PQLF trainings)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    started = time.perf_counter()
    out: Path = args.out
    budget = QUICK if args.quick else FULL
    budget = replace(budget, trials=args.trials or budget.trials)
    methods = [m for m in args.methods.split(",") if m]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise SystemExit(f"unknown methods {unknown}; choose from {', '.join(METHODS)}")
    models = args.models or out / "models"
    sensitivity = "pqlf" in methods and not args.no_sensitivity
    if args.models is not None and sensitivity and not (models / "sensitivity").is_dir():
        sensitivity = False
    training = []
    if args.models is None:  # a --models folder is read, never written: its workers quantise in memory
        training = train_models(models, budget, args.seed, args.workers, sensitivity)
        prepare_fixed_point(models, sensitivity)
    trained = time.perf_counter()
    with open_executor(args.executor, args.workers) as executor:
        results = run_trials(build_trials(methods, models, budget, sensitivity), executor, args.workers)
    ran = time.perf_counter()
    write_text_atomic(out / "trials.csv", results_csv(results))
    sections = paper_tables(results, out, sensitivity)
    sections += [deviation_section(results, m) for m in ("pqlf", "ql", "mlp") if m in methods]
    pngs = write_figures(results, models, out / "figures")
    checks = done_when(results)
    header = {"commit": git_commit(), "trials": budget.trials, "workers": args.workers,
              "seconds": time.perf_counter() - started, "train_seconds": trained - started,
              "trial_seconds": ran - trained}  # fmt: skip
    write_text_atomic(out / "report.md", report(header, sections, checks))
    write_json_atomic(out / "done_when.json", checks)
    write_json_atomic(out / "summary.json", {**header, "budget": asdict(budget), "methods": methods,
                                             "training": training, "figures": pngs, "n_results": len(results),
                                             "time_note": "wall time; not part of any artefact hash"})  # fmt: skip
    for t in checks.get("success_tests", []):
        print(f"success {t['a']} {100 * t['rate_a']:.1f} % vs {t['b']} {100 * t['rate_b']:.1f} % "
              f"(n {t['n_a']}/{t['n_b']}): Welch t = {t['t']:.3f}, p = {t['p']:.3g}")  # fmt: skip
    print(f"evaluation: {len(results)} trials, {header['seconds']:.0f} s in all "
          f"(training {header['train_seconds']:.0f} s); report in {out}/report.md")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
