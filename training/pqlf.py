"""PQLF: an MLP Q-function fused with the perceptron, trained by Q-learning (Eq. 5), read top to bottom.

The Q-network is a :class:`controller.mlp.DenseReluNetwork` (5 inputs: left,
front, right cm, goal bearing rad, goal distance m; one hidden ReLU layer;
8 linear outputs = Q-values of the table classes), so the export path takes it
to ONNX and C like the perceptron.

Fusion with the perceptron (our choice; the paper does not say how):

1. **Initialisation** — before any interaction the network is regressed onto
   the prior ``Q₀(s, a) = prior_q · [a = perceptron(s)]`` on states drawn
   uniformly from the input box, so its greedy policy starts as the
   perceptron's (obstacle avoidance by the table) with goal seeking when clear.
2. **Regularisation** — during Q-learning, on every sampled state where a
   sonar is blocked (< 20 cm), a large-margin term (as in DQfD)
   ``λ · (max_a [Q(s,a) + m·(a ≠ a_p)] − Q(s, a_p))`` keeps the perceptron's
   manoeuvre ``a_p`` ahead by ``m``: the agent never has to rediscover obstacle
   avoidance; what it learns is everything else (when to start a manoeuvre
   before a sonar is blocked, when to keep turning, when to head for the goal).
3. **Safety at run time** (:func:`decide`): a "steer to goal" answer while a
   sonar is blocked is replaced by the perceptron's class — the controller's
   own arbitration rule (``controller.goal.arbitrate``).

Q-learning: replay buffer, minibatch 64, targets ``r + γ·max_a′ Q_target(s′, a′)``
(0 after a terminal step) from a target network synchronised every
``target_sync`` updates, mean-squared error (Eq. 5), Adam at lr 0.01, γ 0.9,
ε-greedy with ε 0.01 (the paper's values). All randomness comes from
``(seed, episode)``; a checkpoint holds the parameters, optimiser moments,
target network, replay buffer and history, so a resumed run continues exactly.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from controller.files import write_bytes_atomic
from controller.mlp import DenseLayer, DenseReluNetwork
from controller.policies import PQLF_INPUTS
from controller.steering import DEFAULT_THRESHOLD_CM, STEERING_TABLE, classify_many
from sim_stub import NUM_ACTIONS
from training.perceptron import Optimizer, init_params
from training.qlearning import episode_seed
from training.rl_common import EpisodeRecord, episode_options, history_csv, make_env, read_history_csv

FloatArray = NDArray[np.float64]
INPUT_LOW: Final = (0.0, 0.0, 0.0, -math.pi, 0.0)
INPUT_HIGH: Final = (200.0, 200.0, 200.0, math.pi, 30.0)
"""The Q-network's input box: ranges beyond 2 m all look alike (clamped), distance up to the Free room's diagonal."""


@dataclass(frozen=True)
class PqlfConfig:
    """Hyperparameters. Paper: γ 0.9, ε 0.01, lr 0.01, batch 64, MSE loss (Eq. 5)."""

    episodes: int = 300
    """Training episodes (cycling through the nine configurations)."""
    max_steps: int = 1000
    """Decisions (100 ms ticks) per episode before truncation."""
    hidden: int = 32
    """Units in the single hidden layer."""
    learning_rate: float = 0.01
    """Adam step size (paper: 0.01)."""
    gamma: float = 0.9
    """Discount factor (paper: 0.9)."""
    epsilon: float = 0.01
    """Exploration rate (paper: 0.01)."""
    batch_size: int = 64
    """Minibatch size (paper: 64)."""
    buffer_size: int = 50_000
    warmup_steps: int = 1_000
    """Transitions collected before the first update."""
    train_every: int = 1
    target_sync: int = 500
    """Updates between target-network synchronisations."""
    grad_clip: float = 10.0
    """Largest gradient norm per update."""
    prior_q: float = 0.5
    """Q₀ of the perceptron's class in the initialisation (others 0)."""
    prior_samples: int = 20_000
    prior_epochs: int = 30
    margin: float = 0.2
    """m: how far the perceptron's manoeuvre is kept ahead on blocked states."""
    margin_weight: float = 1.0
    """λ of the large-margin term (0 switches the regularisation off)."""
    threshold_cm: float = DEFAULT_THRESHOLD_CM


# --- the network as plain arrays during training ------------------------------------------------


def condition(x: FloatArray) -> FloatArray:
    low, high = np.asarray(INPUT_LOW), np.asarray(INPUT_HIGH)
    result: FloatArray = (np.clip(x, low, high) - (high + low) / 2) / ((high - low) / 2)
    return result


def q_values(params: list[FloatArray], u: FloatArray) -> FloatArray:
    w1, b1, w2, b2 = params
    result: FloatArray = np.maximum(u @ w1.T + b1, 0.0) @ w2.T + b2
    return result


def loss_and_grads(
    params: list[FloatArray],
    u: FloatArray,
    actions: NDArray[np.int64],
    targets: FloatArray,
    prior_actions: NDArray[np.int64],
    blocked: NDArray[np.bool_],
    config: PqlfConfig,
) -> tuple[float, list[FloatArray]]:
    """MSE on the taken actions' Q-values plus the large-margin term on blocked states."""
    w1, b1, w2, b2 = params
    n = len(actions)
    z = u @ w1.T + b1
    h = np.maximum(z, 0.0)
    q = h @ w2.T + b2
    rows = np.arange(n)
    err = q[rows, actions] - targets
    loss = float(np.mean(err**2))
    grad_q = np.zeros_like(q)
    grad_q[rows, actions] = 2.0 * err / n
    if config.margin_weight and blocked.any():
        lifted = q + config.margin * (np.arange(q.shape[1])[None, :] != prior_actions[:, None])
        best = lifted.argmax(axis=1)
        active = blocked & (lifted[rows, best] > q[rows, prior_actions])
        k = config.margin_weight / n
        loss += float(k * n * np.mean(np.where(active, lifted[rows, best] - q[rows, prior_actions], 0.0)))
        np.add.at(grad_q, (rows[active], best[active]), k)
        np.add.at(grad_q, (rows[active], prior_actions[active]), -k)
    grad_h = grad_q @ w2
    grad_z = grad_h * (z > 0)
    return loss, [grad_z.T @ u, grad_z.sum(0), grad_q.T @ h, grad_q.sum(0)]


def clip_grads(grads: list[FloatArray], limit: float) -> None:
    norm = math.sqrt(sum(float(np.sum(g * g)) for g in grads))
    if norm > limit:
        for g in grads:
            g *= limit / norm


def to_network(params: list[FloatArray], config: PqlfConfig, seed: int, episodes: int) -> DenseReluNetwork:
    w1, b1, w2, b2 = (p.copy() for p in params)
    return DenseReluNetwork(
        input_low=np.asarray(INPUT_LOW),
        input_high=np.asarray(INPUT_HIGH),
        layers=[DenseLayer(w1, b1), DenseLayer(w2, b2)],
        input_names=list(PQLF_INPUTS),
        output_names=[row.name for row in STEERING_TABLE],
        metadata={
            "kind": "pqlf",
            "outputs": "q_values",
            "seed": seed,
            "episodes": episodes,
            "config": asdict(config),
        },
    )


# --- the perceptron prior -------------------------------------------------------------------------


def prior_actions(perceptron: DenseReluNetwork | None, x: FloatArray, threshold_cm: float) -> NDArray[np.int64]:
    """The perceptron's class for raw observations (n, 5); the table's when no perceptron is given."""
    if perceptron is None:
        return classify_many(x[:, :3], threshold_cm)
    result: NDArray[np.int64] = perceptron.predict(x[:, :3])
    return result


def fit_prior(params: list[FloatArray], perceptron: DenseReluNetwork | None, config: PqlfConfig,
              rng: np.random.Generator) -> None:  # fmt: skip
    """Regress the network onto Q₀ (see the module docstring), in place."""
    low, high = np.asarray(INPUT_LOW), np.asarray(INPUT_HIGH)
    x = rng.uniform(low, high, size=(config.prior_samples, 5))
    x[: config.prior_samples // 2, :3] = rng.uniform(0.0, 60.0, size=(config.prior_samples // 2, 3))
    a_p = prior_actions(perceptron, x, config.threshold_cm)
    target = np.zeros((len(x), NUM_ACTIONS))
    target[np.arange(len(x)), a_p] = config.prior_q
    u = condition(x)
    opt = Optimizer("adam", config.learning_rate, params)
    for _ in range(config.prior_epochs):
        order = rng.permutation(len(x))
        for start in range(0, len(x), config.batch_size):
            b = order[start : start + config.batch_size]
            w1, b1, w2, b2 = params
            z = u[b] @ w1.T + b1
            h = np.maximum(z, 0.0)
            grad_q = 2.0 * (h @ w2.T + b2 - target[b]) / (len(b) * NUM_ACTIONS)
            grad_z = (grad_q @ w2) * (z > 0)
            opt.step(params, [grad_z.T @ u[b], grad_z.sum(0), grad_q.T @ h, grad_q.sum(0)])


# --- training state -------------------------------------------------------------------------------


@dataclass
class PqlfState:
    """Everything a checkpoint holds."""

    params: list[FloatArray]
    target: list[FloatArray]
    optimizer: Optimizer
    buffer: dict[str, FloatArray]
    """Replay buffer arrays: obs (N, 5), action, reward, next_obs (N, 5), done."""
    size: int
    cursor: int
    updates: int
    history: list[EpisodeRecord]

    @property
    def episodes_done(self) -> int:
        return len(self.history)


def new_state(config: PqlfConfig, seed: int, perceptron: DenseReluNetwork | None) -> PqlfState:
    rng = np.random.default_rng([seed, 0xF05E])
    params = init_params(5, config.hidden, NUM_ACTIONS, rng)
    fit_prior(params, perceptron, config, rng)
    n = config.buffer_size
    buffer = {"obs": np.zeros((n, 5)), "action": np.zeros(n), "reward": np.zeros(n),
              "next_obs": np.zeros((n, 5)), "done": np.zeros(n)}  # fmt: skip
    return PqlfState(params, [p.copy() for p in params], Optimizer("adam", config.learning_rate, params),
                     buffer, 0, 0, 0, [])  # fmt: skip


def _store(state: PqlfState, obs: FloatArray, a: int, r: float, obs2: FloatArray, done: bool) -> None:
    i = state.cursor
    buf = state.buffer
    buf["obs"][i], buf["action"][i], buf["reward"][i], buf["next_obs"][i], buf["done"][i] = (
        obs,
        a,
        r,
        obs2,
        done,
    )
    state.cursor = (i + 1) % len(buf["action"])
    state.size = min(state.size + 1, len(buf["action"]))


def _update(
    state: PqlfState, config: PqlfConfig, perceptron: DenseReluNetwork | None, rng: np.random.Generator
) -> None:
    idx = rng.integers(state.size, size=config.batch_size)
    buf = state.buffer
    x, x2 = buf["obs"][idx], buf["next_obs"][idx]
    actions = buf["action"][idx].astype(np.int64)
    next_q = q_values(state.target, condition(x2)).max(axis=1)
    targets = buf["reward"][idx] + config.gamma * (1.0 - buf["done"][idx]) * next_q
    blocked = np.any(x[:, :3] < config.threshold_cm, axis=1)
    a_p = prior_actions(perceptron, x, config.threshold_cm)
    _, grads = loss_and_grads(state.params, condition(x), actions, targets, a_p, blocked, config)
    clip_grads(grads, config.grad_clip)
    state.optimizer.step(state.params, grads)
    state.updates += 1
    if state.updates % config.target_sync == 0:
        state.target = [p.copy() for p in state.params]


def greedy(params: list[FloatArray], obs: FloatArray, perceptron: DenseReluNetwork | None, config: PqlfConfig) -> int:
    """The greedy class with the run-time safety rule (module docstring, point 3)."""
    a = int(np.argmax(q_values(params, condition(obs[None, :]))[0]))
    if a == 0 and np.any(obs[:3] < config.threshold_cm):
        a = int(prior_actions(perceptron, obs[None, :], config.threshold_cm)[0])
    return a


def run_episode(state: PqlfState, config: PqlfConfig, perceptron: DenseReluNetwork | None, seed: int,
                episode: int, env: Any) -> EpisodeRecord:  # fmt: skip
    rng = np.random.default_rng([seed, episode, 2])
    obs32, info = env.reset(seed=episode_seed(seed, episode), options=episode_options(episode))
    obs = obs32.astype(np.float64)
    total, max_q_sum, steps = 0.0, 0.0, 0
    while True:
        max_q_sum += float(q_values(state.params, condition(obs[None, :])).max())
        if rng.random() < config.epsilon:
            a = int(rng.integers(NUM_ACTIONS))
        else:
            a = greedy(state.params, obs, perceptron, config)
        obs2_32, reward, terminated, truncated, info = env.step(a)
        obs2 = obs2_32.astype(np.float64)
        _store(state, obs, a, float(reward), obs2, bool(terminated))
        if state.size >= config.warmup_steps and steps % config.train_every == 0:
            _update(state, config, perceptron, rng)
        total += float(reward)
        steps += 1
        obs = obs2
        if terminated or truncated:
            break
    return EpisodeRecord(episode, info["scenario"], steps, total, max_q_sum / steps,
                         bool(info["is_success"]), bool(info["collision"]))  # fmt: skip


def train(
    config: PqlfConfig,
    seed: int,
    perceptron: DenseReluNetwork | None = None,
    state: PqlfState | None = None,
    on_episode: Callable[[PqlfState], None] | None = None,
    until: int | None = None,
) -> PqlfState:
    """Initialise from the perceptron (or continue ``state``) and train up to ``config.episodes``.

    ``perceptron`` is the supervised model (3 range inputs); ``None`` uses the
    seven-case table itself as the prior.
    """
    state = state or new_state(config, seed, perceptron)
    env = make_env(config.max_steps)
    for episode in range(state.episodes_done, config.episodes if until is None else min(until, config.episodes)):
        state.history.append(run_episode(state, config, perceptron, seed, episode, env))
        if on_episode is not None:
            on_episode(state)
    return state


# --- checkpoints ----------------------------------------------------------------------------------


def save_checkpoint(state: PqlfState, config: PqlfConfig, seed: int, path: Path) -> None:
    """Everything to resume, as one ``.npz`` (written atomically)."""
    header = {"algo": "pqlf", "seed": seed, "config": asdict(config), "size": state.size, "cursor": state.cursor,
              "updates": state.updates, "adam_steps": state.optimizer.step_count,
              "history_csv": history_csv(state.history)}  # fmt: skip
    arrays: dict[str, Any] = {"header": np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)}
    for k in range(4):
        arrays[f"p{k}"], arrays[f"t{k}"] = state.params[k], state.target[k]
        arrays[f"m{k}"], arrays[f"v{k}"] = state.optimizer.m[k], state.optimizer.v[k]
    for name, values in state.buffer.items():
        arrays[f"buf_{name}"] = values
    out = io.BytesIO()
    np.savez_compressed(out, **arrays)
    write_bytes_atomic(path, out.getvalue())


def load_checkpoint(path: Path) -> tuple[PqlfState, dict[str, Any]]:
    """The state and the header (seed, config); raises ``ValueError`` for another algorithm's file."""
    with np.load(path) as data:
        header = json.loads(bytes(data["header"]).decode())
        if header.get("algo") != "pqlf":
            raise ValueError(f"{path} is not a PQLF checkpoint")
        params = [data[f"p{k}"].copy() for k in range(4)]
        optimizer = Optimizer("adam", float(header["config"]["learning_rate"]), params)
        optimizer.m = [data[f"m{k}"].copy() for k in range(4)]
        optimizer.v = [data[f"v{k}"].copy() for k in range(4)]
        optimizer.step_count = int(header["adam_steps"])
        buffer = {name: data[f"buf_{name}"].copy() for name in ("obs", "action", "reward", "next_obs", "done")}
        state = PqlfState(
            params,
            [data[f"t{k}"].copy() for k in range(4)],
            optimizer,
            buffer,
            int(header["size"]),
            int(header["cursor"]),
            int(header["updates"]),
            read_history_csv(header["history_csv"]),
        )
    return state, header
