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
import math
import os
import subprocess
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, fields, replace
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
from hil import paper_stats as ps
from hil import paper_tables as pt
from hil.executors import PROCESS, check_spec, open_executor
from hil.lockstep import ControllerRun, drive_controller
from hil.paper_figures import write_figures
from hil.paper_report import claim_lines, evidence_section, report
from hil.paper_stats import done_when
from hil.paper_tables import BASELINES, CONFIGS, METHODS, metric_table
from hil.paper_targets import TargetSpec, assess, target_section
from hil.paper_training import (
    CURVE_ALGOS,
    FULL,
    QUICK,
    REGULAR100,
    Budget,
    r100_folder,
    sensitivity_variants,
    table12_defaults,
    train_models,
    training_jobs,
)
from hil.paper_values import TABLE2_MOVING_COST, TABLE3_DETOUR_PCT, TABLE4_TIME_S, TABLE5_SUCCESS_PCT
from hil.progress import Progress
from hil.shadow import ShadowedPolicy
from hil.trial import GridSteps, controller_config, detour_pct, grid_steps
from sim_stub import TICK_S, Plant, Scenario

__all__ = ["BASELINES", "CONFIGS", "METHODS", "Trial", "TrialResult", "done_when", "drive", "metric_table",
           "run_trial", "run_trials"]  # fmt: skip

ABLATED: Final = "-ablated"
"""Suffix of a learned method run without the table fallback (``ControllerConfig(arbitrate=False)``)."""
CLASS_METHODS: Final = ("table", *pt.LEARNED, *(f"{m}{ABLATED}" for m in pt.LEARNED))
"""The methods that run through the controller; the others are navigators."""
NETWORK_FOLDERS: Final = {"mlp": "perceptron", "pqlf": "pqlf", "pqlf-paper": "pqlf-paper"}
"""Where each network method's model lives under the models folder."""
SEED_RANGES: Final = {"development": 10_000, "evaluation": 0, "confirmation": 20_000}
"""First scenario seed of each range; trial k of a configuration uses first + k. Development and tuning use
only the development range; nothing is chosen on the evaluation or confirmation seeds."""
CONFIRM_METHODS: Final = ("table", "pqlf", "ql-ablated")
"""The methods of the confirmation run: the tuned PQLF and the two it must beat, on the nine configurations,
confirmation seeds. MLP-only ablated is left out (it answers as the table on every input: ``python -m export``
refuses it otherwise), and so is pqlf-paper (to fit ``make paper`` in 30 minutes)."""

SENSITIVITY_PREFIX: Final = {"pqlf": "tuned:", "pqlf-paper": "paper:"}
"""Variant prefix of each algorithm's Table 12 rows (Regular100-only runs; the default's row is ``s0``)."""

UNSEEN: Final = ("random", 125)
"""Fig. 12's unseen environment: an obstacle count no method was trained on."""
SENSITIVITY_CONFIG: Final = ("regular", 100)
"""The paper's Table 12 environment."""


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
    """A sensitivity variant's name, "confirm" for the confirmation run ("" for the main runs)."""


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
    overrides: int = 0
    """Class methods: ticks on which the controller's arbitration overrode the policy's class."""
    grid_steps: int = 0
    """The run on the 4-connected grid (``hil.trial.grid_steps``): steps, Manhattan cells, A* steps."""
    grid_manhattan: int = 0
    grid_astar: int = 0
    decisions: int = 0
    """Network methods: the decisions the shipped (fixed-point) network took ..."""
    float_disagreements: int = 0
    """... and on how many of them its float network would have answered otherwise."""

    @property
    def moving_cost(self) -> float:
        return self.travelled_m / self.manhattan_m

    @property
    def detour_pct(self) -> float:
        """Against the shortest path to the goal circle (the bench's function)."""
        value = detour_pct(self.travelled_m, self.shortest_m)
        return math.nan if value is None else value

    @property
    def moving_cost_grid(self) -> float:
        return math.nan if self.grid_manhattan <= 0 else self.grid_steps / self.grid_manhattan

    @property
    def detour_grid_pct(self) -> float:
        value = GridSteps(self.grid_steps, self.grid_manhattan, self.grid_astar).detour_pct
        return math.nan if value is None else value


def fixed_point_model(folder: Path) -> FixedPointModel:
    """The shipped form of the network in ``folder``: its ``fixed_point.json``, else quantised from ``model.json``.

    Quantised as ``python -m export`` does without a dataset (calibrated on a seeded uniform sample).
    """
    path = folder / FIXED_POINT_FILENAME
    if path.is_file():
        return FixedPointModel.load(path)
    import hashlib

    from controller.mlp import MODEL_FILENAME, DenseReluNetwork
    from export.pipeline import quantize_for_export  # onnx and the C build: only when not prepared

    model_file = folder / MODEL_FILENAME
    sha = hashlib.sha256(model_file.read_bytes()).hexdigest()
    return quantize_for_export(DenseReluNetwork.load(model_file), None, sha)


def sensitivity_runs(algo: str) -> list[str]:
    """The Regular100 runs of ``algo``'s Table 12: ``s0`` (the defaults, Fig. 5's seed 0) and each variant."""
    return ["s0", *(name for name, _ in sensitivity_variants(table12_defaults(algo)))]


def prepare_fixed_point(models: Path, sensitivity: Sequence[str]) -> None:
    """Write ``fixed_point.json`` beside every evaluated network, once, before the trials load them."""
    folders = [models / name for name in NETWORK_FOLDERS.values()]
    folders += [r100_folder(models, run) / algo for algo in sensitivity for run in sensitivity_runs(algo)]
    for folder in folders:
        if (folder / "model.json").is_file() and not (folder / FIXED_POINT_FILENAME).is_file():
            fixed_point_model(folder).save(folder / FIXED_POINT_FILENAME)


@functools.lru_cache(maxsize=32)
def float_policy(method: str, models: Path) -> Policy | None:
    """The float network a network method's fixed-point one was quantised from (None for table and QL)."""
    from controller.mlp import DenseReluNetwork
    from controller.policies import FloatMlpPolicy

    folder = NETWORK_FOLDERS.get(method.removesuffix(ABLATED))
    return None if folder is None else FloatMlpPolicy(DenseReluNetwork.load(models / folder))


@functools.lru_cache(maxsize=32)
def shipped_policy(method: str, models: Path) -> Policy:
    """The shipped policy backend of a class method (stateless, so kept per worker process)."""
    method = method.removesuffix(ABLATED)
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
    overrides = 0
    shadow: ShadowedPolicy | None = None
    if trial.method in CLASS_METHODS:
        policy = shipped_policy(trial.method, Path(trial.models))
        if (reference := float_policy(trial.method, Path(trial.models))) is not None:
            policy = shadow = ShadowedPolicy(policy, reference)
        run = run_controller(scenario, policy, trial.max_ticks, arbitrate=not trial.method.endswith(ABLATED))
        plant, spent_ns = run.plant, run.compute_ns
        pairs = tuple(int(v) for v in run.class_pairs.ravel())
        overrides = sum(run.controller.overrides.values())
    else:
        plant, spent_ns = drive(scenario, make_navigator(trial.method), trial.max_ticks)
    counts = np.reshape(pairs, (NUM_CLASSES, NUM_CLASSES)) if pairs else np.zeros((NUM_CLASSES, NUM_CLASSES))
    blocked = int(counts[1:].sum())
    deviating = int(counts.sum() - np.trace(counts))
    at_goal = plant.at_goal()
    grid = grid_steps(scenario, plant.trajectory[:, 1:3])
    return TrialResult(trial.method, f"{trial.map_type}{trial.n_obstacles}", trial.seed, at_goal and not plant.collided,
                       at_goal, plant.collisions_static > 0, plant.collisions_dynamic > 0, plant.ticks,
                       plant.distance_m, scenario.manhattan_m, scenario.straight_m, scenario.shortest_m,
                       spent_ns / 1e9 / max(plant.ticks, 1), trial.variant, blocked, deviating, pairs, overrides,
                       grid.steps, grid.manhattan, grid.astar, shadow.decisions if shadow else 0,
                       shadow.disagreements if shadow else 0)  # fmt: skip


def run_trials(trials: Sequence[Trial], executor: Executor | None = None, workers: int = 2,
               progress: Progress | None = None) -> list[TrialResult]:  # fmt: skip
    """All trials, in order, through ``executor`` (a process pool of ``workers`` by default)."""
    if executor is not None:
        return _collect(executor.map(run_trial, trials, chunksize=4), progress)
    if workers <= 1:
        return _collect(map(run_trial, trials), progress)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return _collect(pool.map(run_trial, trials, chunksize=4), progress)


def _collect(results: Iterable[TrialResult], progress: Progress | None) -> list[TrialResult]:
    out = []
    for result in results:
        out.append(result)
        if progress is not None:
            progress.update()
    return out


DERIVED: Final = ("moving_cost", "detour_pct", "moving_cost_grid", "detour_grid_pct")


def results_csv(results: Sequence[TrialResult]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    names = [k for k in (asdict(results[0]) if results else {}) if k != "class_pairs"]
    w.writerow([*names, "cause", *DERIVED])
    for r in results:
        row = asdict(r)
        w.writerow([*(row[k] for k in names), ps.cause(r), *(f"{getattr(r, k):.6f}" for k in DERIVED)])
    return out.getvalue()


_CSV_PARSE: Final[dict[str, Callable[[str], Any]]] = {"str": str, "int": int, "float": float,
                                                         "bool": lambda v: v == "True"}  # fmt: skip


def read_results_csv(path: Path) -> list[TrialResult]:
    """The trials of a ``trials.csv`` written by :func:`results_csv` (``class_pairs`` is not in it: left empty);
    ``ValueError`` names a missing column."""
    columns = [(f.name, _CSV_PARSE[str(f.type)]) for f in fields(TrialResult) if f.name != "class_pairs"]
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    try:
        return [TrialResult(**{name: parse(row[name]) for name, parse in columns}) for row in rows]
    except KeyError as error:
        raise ValueError(f"{path} has no column {error} (not a trials.csv of python -m hil.evaluate?)") from error


# --- the run ---------------------------------------------------------------------------------------


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True, check=True)
        return out.stdout.strip() + (" (working tree has uncommitted changes)" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def build_trials(methods: Sequence[str], models: Path, budget: Budget, sensitivity: Sequence[str],
                 seed_range: str = "evaluation", confirm: bool = False) -> list[Trial]:  # fmt: skip
    """Main trials (methods × nine configurations), the unseen configuration, the sensitivity variants, and the
    confirmation run (variant "confirm") of :data:`CONFIRM_METHODS` on the confirmation seeds."""
    seeds = range(SEED_RANGES[seed_range], SEED_RANGES[seed_range] + budget.trials)
    trials = [Trial(meth, m, n, s, str(models), budget.max_ticks) for meth in methods for m, n in CONFIGS
              for s in seeds]  # fmt: skip
    trials += [Trial(meth, *UNSEEN, s, str(models), budget.max_ticks) for meth in methods for s in seeds
               if not meth.endswith(ABLATED)]  # fmt: skip
    trials += [Trial(algo, *SENSITIVITY_CONFIG, s, str(r100_folder(models, run)), budget.max_ticks,
                     SENSITIVITY_PREFIX[algo] + run)
               for algo in sensitivity if algo in methods for run in sensitivity_runs(algo) for s in seeds]  # fmt: skip
    if confirm:
        first = SEED_RANGES["confirmation"]
        trials += [Trial(meth, m, n, s, str(models), budget.max_ticks, "confirm")
                   for meth in CONFIRM_METHODS if meth in methods for m, n in CONFIGS
                   for s in range(first, first + budget.trials)]  # fmt: skip
    return trials


def paper_tables(results: Sequence[TrialResult], out: Path, sensitivity: Sequence[str]) -> list[str]:
    """Tables 2–6, 11, 12 and the outcome breakdown: Markdown sections, CSVs written into ``out``."""
    sections = [pt.failure_table(results)]
    present = [m for m in METHODS if pt.select(results, m, pt.CONFIG_NAMES)]
    failed = ps.failures(results, present)
    write_text_atomic(out / "failures.csv", pt.rows_csv(failed))
    sections.append(ps.failure_section(failed, present))
    for name, metric, paper, fmt, note in (
        ("Table 2 — moving cost, grid (4-connected steps / Manhattan cells; the paper's)", "moving_cost_grid",
         TABLE2_MOVING_COST, ".2f", "Mean over successful trials; the robot's cell sequence on the scenario's "
         "0.2 m grid, a diagonal cell change counting two steps."),
        ("Table 2b — moving cost, continuous (travelled m / Manhattan m)", "moving_cost", TABLE2_MOVING_COST, ".2f",
         "Mean over successful trials. In continuous space travelled / Manhattan can fall below 1."),
        ("Table 3 — detour %, grid ((steps − A* steps) / A* steps; the paper's)", "detour_grid_pct",
         TABLE3_DETOUR_PCT, ".1f", "Mean over successful trials; 4-connected A* on the grid inflated by the robot "
         "radius, to the nearest cell touching the goal circle (a run ends on entering it)."),
        ("Table 3b — detour %, continuous (vs the shortest path to the goal circle)", "detour_pct",
         TABLE3_DETOUR_PCT, ".1f", "Mean over successful trials; the bench's function (`hil.trial.detour_pct`)."),
        ("Table 4 — computation time per step (s)", "mean_decide_s", TABLE4_TIME_S, ".2e",
         "Mean decision time per 100 ms tick, Python on this machine (the paper: MATLAB); for the class methods "
         "the controller's whole tick (poll, decide, send)."),
        ("Table 5 — success rate (%) per configuration", "success", None, ".1f",
         f"The paper reports success per map type only: {TABLE5_SUCCESS_PCT}."),
    ):  # fmt: skip
        table = metric_table(results, metric)
        write_text_atomic(out / f"{metric}.csv", pt.table_csv(table))
        sections.append(pt.markdown_table(name, table, paper, fmt, note))
    same_observations = [m for m in present if m in CLASS_METHODS]
    sections.append(
        ps.upper_bound_section(ps.upper_bound(results, present), ps.upper_bound(results, same_observations))
    )
    sections.append(ps.override_section(results, present))
    text6, rows6 = pt.table6(results)
    write_text_atomic(out / "table6.json", json.dumps(rows6, indent=1, default=float) + "\n")
    text11, rows11 = pt.table11(results)
    write_text_atomic(out / "table11.csv", pt.table_csv(rows11))
    sections += [text6, text11]
    rows12 = {}
    for algo in sensitivity:
        text12, rows12[algo] = pt.table12(results, REGULAR100, table12_defaults(algo), algo, SENSITIVITY_PREFIX[algo],
                                          "s0")  # fmt: skip
        sections.append(text12)
    if rows12:
        write_text_atomic(out / "table12.json", json.dumps(rows12, indent=1, default=float) + "\n")
    return sections


def recorded_agreement(results: Sequence[TrialResult]) -> dict[str, dict[str, float]]:
    """Per network method (as deployed and ablated, main trials): decisions taken by the fixed-point network,
    those on which the float network would have answered otherwise, and the agreement %."""
    out = {}
    for method in NETWORK_FOLDERS:
        rows = [r for r in results if r.variant == "" and r.method in (method, method + ABLATED)]
        decisions, differ = sum(r.decisions for r in rows), sum(r.float_disagreements for r in rows)
        if decisions:
            share = 100 * (1 - differ / decisions)
            out[method] = {"decisions": decisions, "disagreements": differ, "agreement_pct": share}
    return out


def agreement_section(models: Path, results: Sequence[TrialResult]) -> str:
    """Float vs fixed point (what ships) of every evaluated network: on ``python -m export``'s uniform sample,
    and on the decisions the fixed-point network took in this evaluation's main trials (as deployed and
    ablated)."""
    from controller.mlp import DenseReluNetwork
    from export.pipeline import sample_agreement

    lines = ["### Float ↔ fixed point agreement of the evaluated networks", "",
             "The trials run the fixed-point network (`fixed` backend). Uniform: the share of uniformly drawn "
             "integer states on which its class equals the float network's (seeded sample of `python -m export`). "
             "Recorded: every decision the fixed-point network took in the main trials, the float network asked "
             "the same observation (`hil.shadow`).", "",
             "| network | uniform states | uniform agreement % | max output error | recorded decisions | "
             "recorded agreement % |", "|---|---|---|---|---|---|"]  # fmt: skip
    recorded = recorded_agreement(results)
    for method, folder in NETWORK_FOLDERS.items():
        if (models / folder / "model.json").is_file():
            a = sample_agreement(DenseReluNetwork.load(models / folder), fixed_point_model(models / folder))
            rec = recorded.get(method, {"decisions": 0, "agreement_pct": math.nan})
            lines.append(f"| {method} | {a['n']} | {100 * a['float_fixed_agreement']:.3f} | "
                         f"{a['max_abs_output_diff']:.3g} | {rec['decisions']:.0f} | "
                         f"{rec['agreement_pct']:.4f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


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
    p.add_argument("--no-sensitivity", action="store_true", help="skip Table 12 (its Regular100 trainings)")
    p.add_argument("--tuned-sensitivity", action="store_true",
                   help="Table 12 for the tuned PQLF too (six more Regular100 runs; not in make paper)")  # fmt: skip
    p.add_argument("--seed-range", choices=("evaluation", "development"), default="evaluation",
                   help="scenario seeds of the main trials: evaluation (0+, the report's) or development "
                        "(10000+, for tuning: make every choice there)")  # fmt: skip
    p.add_argument("--no-confirm", action="store_true", help="skip the confirmation run (seeds 20000+)")
    p.add_argument("--curve-seeds", type=int, help="training seeds of Fig. 5's mean ± SD (default 5; quick 2)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    started = time.perf_counter()
    out: Path = args.out
    budget = QUICK if args.quick else FULL
    budget = replace(budget, trials=args.trials or budget.trials, curve_seeds=args.curve_seeds or budget.curve_seeds)
    methods = [m for m in args.methods.split(",") if m]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise SystemExit(f"unknown methods {unknown}; choose from {', '.join(METHODS)}")
    models = args.models or out / "models"
    table12 = ("pqlf-paper", "pqlf") if args.tuned_sensitivity else ("pqlf-paper",)
    sensitivity = [] if args.no_sensitivity else [a for a in table12 if a in methods]
    if args.models is not None:  # Table 12 of the algorithms whose runs the folder holds
        sensitivity = [a for a in sensitivity if (r100_folder(models, "s0") / a / "model.json").is_file()]
    training = []
    if args.models is None:  # a --models folder is read, never written: its workers quantise in memory
        algos = [a for a in CURVE_ALGOS if a != "pqlf-paper" or any(m.startswith(a) for m in methods)]
        jobs = Progress(len(training_jobs(models, budget, args.seed, sensitivity, algos)), "training")
        training = train_models(models, budget, args.seed, args.workers, sensitivity, jobs.update, algos)
        jobs.close()
        prepare_fixed_point(models, sensitivity)
    trained = time.perf_counter()
    confirm = not args.no_confirm and args.seed_range == "evaluation"
    trials = build_trials(methods, models, budget, sensitivity, args.seed_range, confirm)
    progress = Progress(len(trials), "trials")
    with open_executor(args.executor, args.workers) as executor:
        results = run_trials(trials, executor, args.workers, progress=progress)
    progress.close()
    ran = time.perf_counter()
    write_text_atomic(out / "trials.csv", results_csv(results))
    sections = paper_tables(results, out, sensitivity)
    if confirm:
        sections.append(ps.confirmation_section(results, CONFIRM_METHODS, SEED_RANGES, budget.trials))
    checks = {**done_when(results), "fixed_float_recorded_agreement": recorded_agreement(results)}
    sections.insert(0, ps.claim_section(checks["claims"], "Does PQLF beat the ablations? (Table 11's claim)",
                                        "All main trials (nine configurations × evaluation seeds). Two-sided tests; "
                                        "path metrics over successful trials."))  # fmt: skip
    if pt.select(results, TargetSpec().method, pt.CONFIG_NAMES):
        checks["targets"] = assess(results, CLASS_METHODS)
        sections.insert(1, target_section(checks["targets"]))
    sections += [s for s in (evidence_section(models),) if s]
    sections.append(agreement_section(models, results))
    sections += [deviation_section(results, m) for m in ("pqlf", "pqlf-paper", "ql", "mlp") if m in methods]
    pngs = write_figures(results, models, out / "figures", UNSEEN)
    first = SEED_RANGES[args.seed_range]
    header = {"commit": git_commit(), "trials": budget.trials, "workers": args.workers,
              "seconds": time.perf_counter() - started, "train_seconds": trained - started,
              "trial_seconds": ran - trained,
              "seeds": f"{args.seed_range} {first}–{first + budget.trials - 1}"
                       + (f", confirmation {SEED_RANGES['confirmation']}+" if confirm else "")}  # fmt: skip
    write_text_atomic(out / "report.md", report(header, sections, checks))
    write_json_atomic(out / "done_when.json", ps.json_safe(checks))
    write_json_atomic(out / "summary.json", {**header, "budget": asdict(budget), "methods": methods,
                                             "training": training, "figures": pngs, "n_results": len(results),
                                             "time_note": "wall time; not part of any artefact hash"})  # fmt: skip
    for line in claim_lines(checks):
        print(line)
    print(f"evaluation: {len(results)} trials, {header['seconds']:.0f} s in all "
          f"(training {header['train_seconds']:.0f} s); report in {out}/report.md")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
