"""One trial's description and its record: what both modes (lockstep, real time) share.

The controller is configured the way a robot is commissioned for a mission: its goal,
the room as its plausible workspace, 0.2 m/s. It is never told about the plant.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import numpy as np

from controller.codecs.serial_codec import MAXBOTIX_MODELS
from controller.files import write_bytes_atomic, write_text_atomic
from controller.keys import load_key, random_key
from controller.loop import Controller, ControllerConfig, LoopStats
from controller.messages import Mode
from controller.security import Key
from controller.trace import Trace
from controller.trace import format_of as trace_format_of
from hil.metrics import percentiles_us, ratio
from hil.wire.faults import FaultConfig, FaultWindow
from sim_stub.geometry import FloatArray
from sim_stub.grid import path_steps, steps_4connected
from sim_stub.maps import Scenario
from sim_stub.plant import DEFAULT_GOAL_RADIUS_M, Plant, PlantConfig

DEFAULT_STEP_LIMIT: Final = 1500
"""Ticks per trial: 150 s, 30 m at 0.2 m/s (start and goal are 5–12 m apart)."""
STOP_WITHIN_TICKS: Final = 3
IDEAL_SONAR: Final = "ideal"
SONAR_MODELS: Final = (IDEAL_SONAR, *MAXBOTIX_MODELS)
"""The sonar a trial simulates: the ideal sensor (the plant's own model, no floor: the default) or a MaxBotix
model's floor (``controller.codecs.serial_codec.MAXBOTIX_MODELS``: xl 20, lv 15, hrlv 30 cm), both in the
plant (anything nearer reads as the floor) and in the controller (a reading at the floor is blocked)."""


def sonar_floor_cm(sonar: str) -> int:
    """The floor of ``sonar`` (one of :data:`SONAR_MODELS`) in cm, 0 for the ideal sensor; ``ValueError`` otherwise."""
    if sonar == IDEAL_SONAR:
        return 0
    if sonar not in MAXBOTIX_MODELS:
        raise ValueError(f"sonar must be one of {', '.join(SONAR_MODELS)}, got {sonar!r}")
    return MAXBOTIX_MODELS[sonar].floor_cm


def plant_with_sonar(config: PlantConfig, sonar: str) -> PlantConfig:
    """``config`` whose sonars read anything nearer than ``sonar``'s floor as the floor (the ideal: unchanged)."""
    floor = sonar_floor_cm(sonar)
    return config if sonar == IDEAL_SONAR else replace(config, sonar=replace(config.sonar, min_range_cm=floor))


@dataclass(frozen=True)
class TrialSpec:
    """Everything one trial needs; the scenario is rebuilt from (world, obstacles, seed)."""

    world: str
    obstacles: int
    seed: int
    link: str = "can"
    step_limit: int = DEFAULT_STEP_LIMIT
    faults: FaultConfig = field(default_factory=FaultConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    trace_path: Path | None = None
    record_path: Path | None = None
    log_movers: bool = False
    stop_at_goal: bool = True
    """End the trial when the plant reaches the goal (off: run all ``step_limit`` ticks)."""
    firmware: str = "python"
    """The controller step: ``"python"`` (the model) or ``"host"`` (the C step, ``hil.firmware.step``)."""
    model_dir: Path | None = None
    """The artefacts folder whose kernel the C step links in for the fixed policy."""
    sonar: str = IDEAL_SONAR
    """The sonar simulated (:data:`SONAR_MODELS`): its floor in the plant and in the controller."""
    secured: bool = False
    """Authenticated frames (docs/SECURITY.md) under a key made for the trial, or read from ``key_file``."""
    key_file: Path | None = None
    """The link key to use when ``secured`` (None: a new random key, in memory, for this trial)."""

    def link_key(self) -> Key | None:
        """The trial's link key: None unless ``secured``."""
        if not self.secured:
            return None
        return random_key("bench") if self.key_file is None else load_key(self.key_file)

    def scenario(self) -> Scenario:
        return Scenario.generate(self.world, self.obstacles, self.seed)

    def make_plant(self) -> Plant:
        config = replace(self.plant, log_movers=True) if self.log_movers else self.plant
        return Plant(self.scenario(), plant_with_sonar(config, self.sonar))


def controller_config(scenario: Scenario, sonar: str = IDEAL_SONAR) -> ControllerConfig:
    """The mission: the goal and the room (with a 1 m margin) as the plausible workspace, the floor of ``sonar``
    (the ideal sensor: the link's, 0 on the bench's links); the rest as shipped."""
    north, east = scenario.room_m
    goal = (float(scenario.goal[0]), float(scenario.goal[1]))
    floor = None if sonar == IDEAL_SONAR else sonar_floor_cm(sonar)
    return ControllerConfig(goal_ne=goal, workspace_ne_m=(-1.0, north + 1.0, -1.0, east + 1.0), sonar_floor_cm=floor)


def new_trace(deterministic: bool, path: Path | None = None) -> tuple[Trace, io.StringIO | io.BytesIO]:
    """A trace into memory in the format ``path`` names (JSONL without one), written atomically at the end of
    the trial (:func:`save_trace`): a trial's trace is there whole or not at all."""
    fmt = "jsonl" if path is None else trace_format_of(path)
    buffer = io.BytesIO() if fmt == "mcap" else io.StringIO()
    return Trace(buffer, fmt=fmt, deterministic=deterministic, flush_every=1000, max_buffered=100_000), buffer


def save_trace(buffer: io.StringIO | io.BytesIO, path: Path | None) -> str | None:
    if path is None:
        return None
    if isinstance(buffer, io.BytesIO):
        write_bytes_atomic(path, buffer.getvalue())
    else:
        write_text_atomic(path, buffer.getvalue())
    return str(path)


def fault_outcomes(windows: Sequence[FaultWindow], modes: Sequence[int], end_tick: int) -> list[dict[str, Any]]:
    """For each fault window: the first STOP tick after it began, and the first driving tick after it ended.

    ``modes[k]`` is the controller's mode on tick k. ``stop_within_3`` holds when a STOP
    came on one of the window's first three ticks; ``recovered`` when the controller drove
    again after the window (or arrived).
    """
    stop, arrived = int(Mode.STOP), int(Mode.ARRIVED)
    out = []
    for window in windows:
        begin, end = window.start, window.start + window.length
        first_stop = next((k for k in range(begin, min(end, len(modes))) if modes[k] == stop), None)
        resumed = next((k for k in range(end, len(modes)) if modes[k] != stop), None)
        record = window.to_dict()
        record.update(
            first_stop_tick=first_stop,
            stop_after_ticks=None if first_stop is None else first_stop - begin + 1,
            stop_within_3=first_stop is not None and first_stop - begin < STOP_WITHIN_TICKS,
            resumed_tick=resumed,
            recovered=resumed is not None or (end >= end_tick) or (bool(modes) and modes[-1] == arrived),
        )
        out.append(record)
    return out


def controller_report(controller: Controller) -> dict[str, Any]:
    """What the controller itself counted (it keeps these for its own status)."""
    link = controller.link
    return {
        "failsafe": dict(sorted(controller.failsafe_counts.items())),
        "stop_events": controller.failsafe.stop_events,
        "resumes": controller.failsafe.resumes,
        "decisions": dict(sorted(controller.decision_counts.items())),
        "link_rejected": dict(sorted(link.rejected.items())),
        "link_events": dict(sorted(link.events.items())),
        "link_accepted": dict(sorted(link.accepted.items())),
        "last_error": controller.last_error,
    }


def detour_pct(travelled_m: float, shortest_m: float, goal_radius_m: float = DEFAULT_GOAL_RADIUS_M) -> float | None:
    """Detour % against the shortest path to the goal *circle* (a run ends on entering it); None if degenerate."""
    to_circle = shortest_m - goal_radius_m
    return None if to_circle <= 0 else (travelled_m - to_circle) / to_circle * 100.0


@dataclass(frozen=True)
class GridSteps:
    """A run on the 4-connected grid of the paper (after G2RL): cells of the scenario's occupancy grid."""

    steps: int
    """4-connected steps of the robot's cell sequence."""
    manhattan: int
    """Manhattan distance start cell → goal cell."""
    astar: int
    """Fewest 4-connected steps from the start cell to a cell touching the goal circle (−1: none)."""

    @property
    def moving_cost(self) -> float | None:
        """steps / Manhattan cells (the paper's moving cost)."""
        return self.steps / self.manhattan if self.manhattan > 0 else None

    @property
    def detour_pct(self) -> float | None:
        """(steps − A* steps) / A* steps × 100 (the paper's detour), to the goal circle as the run is."""
        return (self.steps - self.astar) / self.astar * 100.0 if self.astar > 0 else None


def grid_steps(scenario: Scenario, north_east: FloatArray, goal_radius_m: float = DEFAULT_GOAL_RADIUS_M) -> GridSteps:
    """The paper's grid metrics of a run whose robot centres per tick are ``north_east`` (n, 2)."""
    grid = scenario.grid
    cells = np.asarray([grid.cell_of(p) for p in north_east], dtype=np.int64).reshape(-1, 2)
    start, goal = grid.cell_of(scenario.start), grid.cell_of(scenario.goal)
    free = grid.free(scenario.config.robot_radius_m)
    free[start] = True
    dist = steps_4connected(free, start)
    centres = grid.centre_of(np.argwhere(np.ones(grid.shape, dtype=bool))).reshape(*grid.shape, 2)
    # a cell touches the circle when its nearest point is inside it
    half = grid.cell_m / 2
    gap = np.maximum(np.abs(centres - scenario.goal) - half, 0.0)
    touching = (np.hypot(gap[..., 0], gap[..., 1]) < goal_radius_m - 1e-9) & (dist >= 0)
    astar = int(dist[touching].min()) if touching.any() else -1
    manhattan = abs(start[0] - goal[0]) + abs(start[1] - goal[1])
    return GridSteps(path_steps(cells), manhattan, astar)


def plant_record(spec: TrialSpec, plant: Plant) -> dict[str, Any]:
    """The trial's outcome as the world saw it."""
    scenario = plant.scenario
    travelled = plant.distance_m
    reached = plant.at_goal(DEFAULT_GOAL_RADIUS_M)
    shortest = scenario.shortest_m
    grid = grid_steps(scenario, plant.trajectory[:, 1:3])
    return {
        "scenario": scenario.name,
        "world": scenario.map_type.value,
        "obstacles": scenario.n_obstacles,
        "seed": scenario.seed,
        "link": spec.link,
        "authenticated": spec.secured,
        "reached_goal": reached,
        "success": reached and plant.collisions == 0,
        "collisions": {
            "total": plant.collisions,
            "static": plant.collisions_static,
            "dynamic": plant.collisions_dynamic,
            "contact_ticks": plant.contact_ticks,
        },
        "steps": plant.ticks,
        "travelled_m": travelled,
        "straight_m": scenario.straight_m,
        "manhattan_m": scenario.manhattan_m,
        "shortest_m": shortest,
        "shortest_to_goal_circle_m": shortest - DEFAULT_GOAL_RADIUS_M,
        "moving_cost_manhattan": ratio(travelled, scenario.manhattan_m),
        "moving_cost_straight": ratio(travelled, scenario.straight_m),
        "detour_pct": detour_pct(travelled, shortest),
        "grid_steps": grid.steps,
        "moving_cost_grid": grid.moving_cost,
        "detour_grid_pct": grid.detour_pct,
        "final_goal_distance_m": plant.goal_distance(),
    }


def loop_record(stats: LoopStats, compute_ns: Sequence[int]) -> dict[str, Any]:
    return {"loop": stats.to_dict(), "compute_us": percentiles_us(compute_ns)}
