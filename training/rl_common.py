"""What tabular Q-learning and PQLF share: the training environments, episode records, curves, checkpoints.

The environment is :class:`sim_stub.NavEnv` (plant commands in) wrapped in
:class:`ClassActions`, which takes the steering table's eight classes and turns
each into a command with the controller's own executor
(``controller.execute.execute_class``), so training, the controller and the
evaluation execute a class one way.

Training episodes cycle through the nine configurations (Regular / Random /
Free × 50 / 100 / 150) on the ``sim_stub`` Gymnasium environment with the
paper's reward (:class:`sim_stub.RewardConfig` defaults). Scenario seeds of
training episodes start at :data:`TRAIN_SCENARIO_SEED0`, far from the
evaluation's seeds (0, 1, 2, …), so no evaluated scenario is ever trained on.
"""

from __future__ import annotations

import csv
import io
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from controller.execute import Execution, execute_class
from controller.files import write_bytes_atomic, write_text_atomic
from controller.goal import MM_PER_M, goal_geometry, heading_units, position_mm
from controller.steering import NUM_CLASSES
from sim_stub import OBSTACLE_COUNTS, MapType, NavEnv
from sim_stub.env import Action, Observation

TRAIN_SCENARIO_SEED0: Final = 1_000_000
"""Scenario seed of training episode 0; episode k uses ``TRAIN_SCENARIO_SEED0 + k``."""

CONFIGURATIONS: Final[tuple[tuple[str, int], ...]] = tuple(
    (m.value, n) for m in (MapType.REGULAR, MapType.RANDOM, MapType.FREE) for n in OBSTACLE_COUNTS
)
"""The paper's nine configurations, in table order."""

FloatArray = NDArray[np.float64]


@dataclass
class EpisodeRecord:
    """One training episode, one row of the reward (Fig. 5) and max-Q (Fig. 8) curves."""

    episode: int
    scenario: str
    steps: int
    reward: float
    mean_max_q: float
    success: bool
    collision: bool


def episode_options(episode: int, configuration: str = "") -> dict[str, Any]:
    """Map type, obstacle count and scenario seed of training episode ``episode``.

    ``configuration`` "" cycles the nine configurations; one name (e.g. "regular100", the paper's Fig. 5)
    trains on that one alone. Raises ``ValueError`` for an unknown name.
    """
    map_type, n = CONFIGURATIONS[episode % len(CONFIGURATIONS)]
    if configuration:
        named = {f"{m}{k}": (m, k) for m, k in CONFIGURATIONS}
        if configuration not in named:
            raise ValueError(f"unknown configuration {configuration!r} (e.g. regular100, free50)")
        map_type, n = named[configuration]
    return {"map_type": map_type, "n_obstacles": n, "scenario_seed": TRAIN_SCENARIO_SEED0 + episode}


def _whole_cm(obs: Observation) -> tuple[int, int, int]:
    """The observation's sonar ranges as the controller has them: whole cm (the sensor model rounds)."""
    return (int(obs[0]), int(obs[1]), int(obs[2]))


class ClassActions(gym.Wrapper[Observation, int, Observation, Action]):
    """``Discrete(8)`` actions on a :class:`NavEnv`: each class executed as the controller executes it.

    The goal step starts from the previous command (0 at reset), as the controller's does, and uses the
    bearing the controller's integer geometry (``controller.goal.goal_geometry``) gives for the pose the
    environment sensed (``info["pose_neh"]``), so both command the same centidegrees. On a tick whose
    observation had a sonar dropout (``info["sonar_dropout"]``) the robot stops, whatever the class: the
    controller gets "no measurement" for that sonar and commands STOP (steering 0, speed 0) for the tick.
    """

    def __init__(self, env: NavEnv, execution: Execution | None = None) -> None:
        # gymnasium 1.x types Wrapper.env with the wrapper's own (obs, action) types, not the wrapped env's
        super().__init__(env)  # type: ignore[arg-type]
        self.execution = execution or Execution()
        self.action_space = spaces.Discrete(NUM_CLASSES)  # type: ignore[assignment]
        self._previous_cdeg = 0
        self._bearing = 0
        self._ranges = (0, 0, 0)
        self._stop = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._ranges = _whole_cm(obs)
        self._previous_cdeg, self._bearing, self._stop = 0, self._integer_bearing(info), info["sonar_dropout"]
        return obs, info

    def _integer_bearing(self, info: dict[str, Any]) -> int:
        north, east, heading = info["pose_neh"]
        plant = self.nav.plant
        assert plant is not None, "info comes from a reset or a step: the plant exists"
        goal = plant.scenario.goal
        goal_mm = position_mm(float(goal[0]), float(goal[1]))
        return goal_geometry(*position_mm(north, east), heading_units(heading), goal_mm)[1]

    def command(self, action: int) -> tuple[float, float]:
        """(steering deg, speed m/s) of ``action`` now; raises ``ValueError`` for an action outside 0..7."""
        steering, speed = self._execute(action)
        return steering / 100, speed / MM_PER_M

    def _execute(self, action: int) -> tuple[int, int]:
        """Centidegrees and mm/s: the class executed, or STOP on a dropout tick (the class still checked)."""
        steering, speed = execute_class(int(action), self._bearing, self._previous_cdeg, self._ranges, self.execution)
        return (0, 0) if self._stop else (steering, speed)

    def step(self, action: int) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        steering, speed = self._execute(action)
        self._previous_cdeg = steering
        command = np.array([steering / 100, speed / MM_PER_M])
        obs, reward, terminated, truncated, info = self.env.step(command)  # type: ignore[arg-type]
        self._ranges = _whole_cm(obs)
        self._bearing, self._stop = self._integer_bearing(info), info["sonar_dropout"]
        return obs, float(reward), terminated, truncated, info

    @property
    def stopping(self) -> bool:
        """Whether the next step stops for a sonar dropout (the controller does not ask its policy then)."""
        return self._stop

    @property
    def nav(self) -> NavEnv:
        """The wrapped environment (its plant, scenario)."""
        env = self.env
        assert isinstance(env, NavEnv)
        return env


def make_env(max_steps: int) -> ClassActions:
    """The training environment; the map is chosen per episode by :func:`episode_options`."""
    return ClassActions(NavEnv(max_steps=max_steps))


def history_csv(history: Sequence[EpisodeRecord]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["episode", "scenario", "steps", "reward", "mean_max_q", "success", "collision"])
    for r in history:
        writer.writerow(
            [
                r.episode,
                r.scenario,
                r.steps,
                f"{r.reward:.6f}",
                f"{r.mean_max_q:.6f}",
                int(r.success),
                int(r.collision),
            ]
        )
    return out.getvalue()


def read_history_csv(text: str) -> list[EpisodeRecord]:
    rows = csv.DictReader(io.StringIO(text))
    return [
        EpisodeRecord(
            int(r["episode"]),
            r["scenario"],
            int(r["steps"]),
            float(r["reward"]),
            float(r["mean_max_q"]),
            r["success"] == "1",
            r["collision"] == "1",
        )
        for r in rows
    ]


def smoothed(values: Sequence[float], window: int = 20) -> FloatArray:
    """Trailing moving average (the paper's red curve)."""
    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        return x
    c = np.cumsum(np.insert(x, 0, 0.0))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - window, 0)
    result: FloatArray = (c[idx] - c[lo]) / (idx - lo)
    return result


def plot_curve(history: Sequence[EpisodeRecord], field: str, path: Path, title: str, ylabel: str) -> None:
    """Raw and smoothed per-episode ``field`` against episodes as a PNG (no timestamp in it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    episodes = [r.episode for r in history]
    values = [float(getattr(r, field)) for r in history]
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    ax.plot(episodes, values, color="tab:blue", alpha=0.5, label="per episode")
    ax.plot(episodes, smoothed(values), color="tab:red", label="moving average (20)")
    ax.set_xlabel("training episode")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # episodes are whole: no 0.2 ticks on a short run
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata={"Software": None})
    plt.close(fig)
    write_bytes_atomic(path, buffer.getvalue())


def write_curves(history: Sequence[EpisodeRecord], out: Path, algo: str, plots: bool = True) -> None:
    """``history.csv`` plus ``reward.png`` (Fig. 5) and ``max_q.png`` (Fig. 8) in ``out``."""
    write_text_atomic(out / "history.csv", history_csv(history))
    if plots and history:
        plot_curve(history, "reward", out / "reward.png", f"{algo}: reward per training episode", "episode reward")
        plot_curve(history, "mean_max_q", out / "max_q.png", f"{algo}: mean max Q per episode", "mean max_a Q(s, a)")


def progress_bar(total: int, initial: int, desc: str, mode: str = "auto") -> Any:
    """A tqdm bar on stderr when it is a terminal (``mode`` "auto"), always ("on") or never ("off")."""
    if mode == "off" or (mode == "auto" and not sys.stderr.isatty()):
        return None
    from tqdm import tqdm  # type: ignore[import-untyped]

    return tqdm(total=total, initial=initial, unit="ep", desc=desc, file=sys.stderr)
