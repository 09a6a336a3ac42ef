"""Tabular Q-learning (the paper's "Q-learning only" ablation), read top to bottom.

State: each sonar range bucketed near / mid / far (below 20 cm = the table's
"blocked", below 50 cm, beyond) and the goal bearing in eight 45° sectors
(sector 0 straight ahead): 3³ · 8 = 216 states. Actions: the eight table
classes of the environment, through the controller's arbitration
(``controller.goal.arbitrate``: it only picks the manoeuvre while a sonar is
blocked), as in the evaluation. One-step Q-learning on the class executed,
``Q(s,a) += α (r + γ max Q(s′,·) − Q(s,a))``, ε-greedy; no perceptron, no
table prior. Everything is seeded from ``(seed, episode)``, so a run resumed
from a checkpoint continues exactly as if it had never stopped.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controller.files import write_json_atomic
from controller.goal import arbitrate, table_class
from controller.policies import Policy, PolicyInput
from controller.steering import DEFAULT_THRESHOLD_CM, NUM_CLASSES
from training.rl_common import EpisodeRecord, episode_options, history_csv, make_env, read_history_csv

FORMAT: Final = "pqlf-qtable/1"
RANGE_EDGES_CM: Final = (DEFAULT_THRESHOLD_CM, 50.0)
"""near < 20 cm (the table's "blocked") ≤ mid < 50 cm ≤ far."""
N_SECTORS: Final = 8
N_STATES: Final = 3**3 * N_SECTORS


@dataclass(frozen=True)
class QLearningConfig:
    """Hyperparameters of tabular Q-learning."""

    episodes: int = 600
    """Training episodes (cycling through the nine configurations)."""
    max_steps: int = 1000
    """Decisions (100 ms ticks) per episode before truncation."""
    alpha: float = 0.1
    """Learning rate of the table update."""
    gamma: float = 0.99
    """Discount factor per 100 ms tick (paper: 0.9; the same as PQLF's, see ``training.pqlf``)."""
    epsilon_start: float = 0.2
    """Exploration rate at episode 0, decaying linearly ..."""
    epsilon_end: float = 0.01
    """... to this (the paper's ε) at ``epsilon_decay_fraction`` of the episodes."""
    epsilon_decay_fraction: float = 0.5
    configuration: str = ""
    """Train on one configuration only, e.g. "regular100" (the paper's Fig. 5); "" cycles the nine."""
    range_edges_cm: tuple[float, float] = field(default=RANGE_EDGES_CM)


def state_index(obs: ArrayLike, edges: tuple[float, float] = RANGE_EDGES_CM) -> int:
    """The table row of an observation (left, front, right cm, bearing rad, distance m)."""
    x = np.asarray(obs, dtype=np.float64)
    buckets = [0 if r < edges[0] else (1 if r < edges[1] else 2) for r in x[:3]]
    sector = math.floor((float(x[3]) + math.pi / N_SECTORS) / (2 * math.pi / N_SECTORS)) % N_SECTORS
    return ((buckets[0] * 3 + buckets[1]) * 3 + buckets[2]) * N_SECTORS + sector


def epsilon_at(config: QLearningConfig, episode: int) -> float:
    decay = max(1.0, config.epsilon_decay_fraction * config.episodes)
    frac = min(1.0, episode / decay)
    return config.epsilon_start + frac * (config.epsilon_end - config.epsilon_start)


def episode_seed(seed: int, episode: int) -> int:
    """The environment seed of one episode, from the run seed and the episode number."""
    return int(np.random.SeedSequence([seed, episode]).generate_state(1)[0])


@dataclass
class QTable:
    """The learnt table and how its states are bucketed; also the "Q-learning only" policy."""

    q: NDArray[np.float64]
    range_edges_cm: tuple[float, float] = RANGE_EDGES_CM

    def decide(self, obs: ArrayLike) -> int:
        """Greedy class for an observation (lowest index wins a tie)."""
        return int(np.argmax(self.q[state_index(obs, self.range_edges_cm)]))

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "range_edges_cm": list(self.range_edges_cm), "sectors": N_SECTORS,
                "q": self.q.tolist()}  # fmt: skip

    def save(self, path: Path) -> None:
        write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: Path) -> QTable:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        if data.get("format") != FORMAT:
            raise ValueError(f"{path} is not a {FORMAT} file")
        edges = data["range_edges_cm"]
        return cls(np.asarray(data["q"], dtype=np.float64), (float(edges[0]), float(edges[1])))


class QTablePolicy(Policy):
    """The table as a controller policy backend (``controller.policies.Policy``): what the evaluation runs."""

    name = "ql"

    def __init__(self, table: QTable) -> None:
        self.table = table

    def decide(self, obs: PolicyInput) -> int:
        left, front, right = obs.ranges_cm
        return self.table.decide((left, front, right, obs.goal_bearing_rad, obs.goal_distance_m))


@dataclass
class QLearningState:
    """Everything a checkpoint holds: the table, the episodes done and their records."""

    table: QTable
    history: list[EpisodeRecord]

    @property
    def episodes_done(self) -> int:
        return len(self.history)


def new_state(config: QLearningConfig) -> QLearningState:
    return QLearningState(QTable(np.zeros((N_STATES, NUM_CLASSES)), config.range_edges_cm), [])


def run_episode(config: QLearningConfig, table: QTable, seed: int, episode: int, env: Any) -> EpisodeRecord:
    """One ε-greedy episode with table updates after every step."""
    rng = np.random.default_rng([seed, episode, 1])
    eps = epsilon_at(config, episode)
    obs, info = env.reset(seed=episode_seed(seed, episode), options=episode_options(episode, config.configuration))
    s = state_index(obs, table.range_edges_cm)
    total, max_q_sum, steps = 0.0, 0.0, 0
    q = table.q
    while True:
        chosen = int(rng.integers(NUM_CLASSES)) if rng.random() < eps else int(np.argmax(q[s]))
        a = arbitrate(table_class(float(obs[0]), float(obs[1]), float(obs[2]), DEFAULT_THRESHOLD_CM), chosen)[0]
        obs, reward, terminated, truncated, info = env.step(a)
        s2 = state_index(obs, table.range_edges_cm)
        target = reward + (0.0 if terminated else config.gamma * float(q[s2].max()))
        q[s, a] += config.alpha * (target - q[s, a])
        max_q_sum += float(q[s].max())
        total += reward
        steps += 1
        s = s2
        if terminated or truncated:
            break
    return EpisodeRecord(episode, info["scenario"], steps, total, max_q_sum / steps,
                         bool(info["is_success"]), bool(info["collision"]))  # fmt: skip


def train(
    config: QLearningConfig,
    seed: int,
    state: QLearningState | None = None,
    on_episode: Callable[[QLearningState], None] | None = None,
    until: int | None = None,
) -> QLearningState:
    """Train (or continue ``state``) up to ``config.episodes`` (or stop after ``until``); ``on_episode`` sees each."""
    state = state or new_state(config)
    env = make_env(config.max_steps)
    for episode in range(state.episodes_done, config.episodes if until is None else min(until, config.episodes)):
        state.history.append(run_episode(config, state.table, seed, episode, env))
        if on_episode is not None:
            on_episode(state)
    return state


# --- checkpoints -------------------------------------------------------------------------------


def save_checkpoint(state: QLearningState, config: QLearningConfig, seed: int, path: Path) -> None:
    write_json_atomic(path, {"algo": "ql", "seed": seed, "config": asdict(config), "table": state.table.to_dict(),
                             "history_csv": history_csv(state.history)})  # fmt: skip


def load_checkpoint(path: Path) -> tuple[QLearningState, dict[str, Any]]:
    """The state and the checkpoint's header (seed, config); raises ``ValueError`` for another algorithm's."""
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    if data.get("algo") != "ql":
        raise ValueError(f"{path} is not a Q-learning checkpoint")
    t = data["table"]
    table = QTable(np.asarray(t["q"], dtype=np.float64), (float(t["range_edges_cm"][0]), float(t["range_edges_cm"][1])))
    return QLearningState(table, read_history_csv(data["history_csv"])), data


def summary(state: QLearningState, config: QLearningConfig, seed: int, seconds: float) -> dict[str, Any]:
    last = state.history[-50:]
    return {"algo": "ql", "seed": seed, "episodes": state.episodes_done, "seconds": round(seconds, 3),
            "last50_success": float(np.mean([r.success for r in last])) if last else None,
            "last50_reward": float(np.mean([r.reward for r in last])) if last else None,
            "config": asdict(config), "time_note": "wall time; not part of any artefact hash"}  # fmt: skip
