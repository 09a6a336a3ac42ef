"""The evaluation's trials: one method on one scenario, run and recorded, and the results as CSV.

A trial drives the ``sim_stub`` plant in-process (the bus is the bench's business, :mod:`hil.bench`), one
100 ms tick at a time: the plant's sensors are read, the method decides, its command drives the plant.

- The class methods (table, MLP, Q-learning, PQLF) are the firmware model: ``controller.loop.Controller``
  with the policy backend that ships (``fixed``, the fixed-point integer network, for MLP and PQLF; the
  seven-case table; the Q-table as a policy backend), ticked in lockstep over an in-memory link
  (:func:`hil.lockstep.drive_controller`). Its per-step time is the controller's own tick compute time.
- The planners (Local / Global / Naïve re-planning, Bug2) are navigators (:mod:`evaluation.baselines`),
  their ``decide`` timed with ``perf_counter_ns``.

A trial ends at the goal (success), at the first collision (failure) or after ``max_ticks`` (a timeout,
failure). Trial ``k`` of a configuration uses scenario seed ``k`` (training never sees seeds below 1 000 000).
"""

from __future__ import annotations

import csv
import functools
import io
import math
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Final

import numpy as np

from controller.fixed_point import FIXED_POINT_FILENAME, FixedPointModel
from controller.loop import ControllerConfig
from controller.policies import FixedPointPolicy, Policy, TablePolicy
from controller.steering import NUM_CLASSES
from evaluation import baselines
from evaluation.progress import Progress
from evaluation.report import stats, tables
from evaluation.report.tables import CONFIGS, METHODS
from evaluation.shadow import ShadowedPolicy
from evaluation.training_jobs import (
    Budget,
    r100_folder,
    sensitivity_variants,
    table12_defaults,
)
from hil.lockstep import ControllerRun, drive_controller
from hil.trial import IDEAL_SONAR, GridSteps, controller_config, detour_pct, grid_steps, plant_with_sonar
from sim_stub import TICK_S, Plant, Scenario
from sim_stub.plant import PlantConfig

ABLATED: Final = "-ablated"
"""Suffix of a learned method run without the table fallback (``ControllerConfig(arbitrate=False)``)."""
CLASS_METHODS: Final = ("table", *tables.LEARNED, *(f"{m}{ABLATED}" for m in tables.LEARNED))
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
    sonar: str = IDEAL_SONAR
    """The sonar simulated (``hil.trial.SONAR_MODELS``): the ideal sensor, or a MaxBotix model's floor in the
    plant and in the controller (``python -m evaluation.floors``)."""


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


def make_navigator(method: str) -> baselines.Navigator:
    """The navigator of a planner."""
    if method in ("global", "local", "naive"):
        return baselines.ReplanningNavigator(method)
    if method == "bug2":
        return baselines.Bug2Navigator()
    raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")


def drive(
    scenario: Scenario, nav: baselines.Navigator, max_ticks: int, plant: Plant | None = None
) -> tuple[Plant, int]:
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
        obs = baselines.Observation((held[0], held[1], held[2]), plant.read_position(), plant.read_heading(), goal)
        t0 = time.perf_counter_ns()
        command = nav.decide(obs)
        spent_ns += time.perf_counter_ns() - t0
        plant.step(TICK_S, command.steering_deg, command.speed_mps)
    return plant, spent_ns


def run_controller(scenario: Scenario, policy: Policy, max_ticks: int, arbitrate: bool = True,
                   keep_readings: bool = False, sonar: str = IDEAL_SONAR) -> ControllerRun:  # fmt: skip
    """A class method's trial: the controller commissioned for ``scenario`` (``hil.trial.controller_config``),
    the plant and the controller with ``sonar``'s floor (the ideal sensor: the plant's own, no floor)."""
    config: ControllerConfig = replace(controller_config(scenario, sonar), arbitrate=arbitrate)
    plant_config = None if sonar == IDEAL_SONAR else plant_with_sonar(PlantConfig(), sonar)
    return drive_controller(scenario, policy, config, max_ticks, keep_readings, plant_config)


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
        run = run_controller(scenario, policy, trial.max_ticks, not trial.method.endswith(ABLATED), sonar=trial.sonar)
        plant, spent_ns = run.plant, run.compute_ns
        pairs = tuple(int(v) for v in run.class_pairs.ravel())
        overrides = sum(run.controller.overrides.values())
    else:
        fresh = None if trial.sonar == IDEAL_SONAR else Plant(scenario, plant_with_sonar(PlantConfig(), trial.sonar))
        plant, spent_ns = drive(scenario, make_navigator(trial.method), trial.max_ticks, fresh)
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
        w.writerow([*(row[k] for k in names), stats.cause(r), *(f"{getattr(r, k):.6f}" for k in DERIVED)])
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
        raise ValueError(f"{path} has no column {error} (not a trials.csv of python -m evaluation?)") from error


# --- the run ---------------------------------------------------------------------------------------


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
