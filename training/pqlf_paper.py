"""The paper's PQLF recipe, as literally as the paper allows: DQN on an MLP that starts from the perceptron.

Read beside :mod:`training.pqlf` (the project's tuned PQLF, which this does not change). Literal
(Section 3, the hyperparameter list and Eq. 5): a single-hidden-layer MLP predicts Q(s, ·) for the eight
classes, fused with the perceptron: its hidden layer *is* the trained perceptron's, extended by zero
weights for the two goal inputs (bearing, distance); one-step TD targets ``r + γ · max_a′ Q_target(s′, a′)``
with a target network (Eq. 5's Q(E, C), "the Q-value from the previous iteration"); the mean squared error
over a minibatch of stored tuples ``A_j = [state, action, reward, new state]``, minimised by plain gradient
descent at α = 0.01; γ = 0.9; ε-greedy with ε = 0.01; batch 64; 1000 training episodes.

Left open by the paper (our choices, each a field of :class:`PaperPqlfConfig`): the output layer's start
(the perceptron's, scaled so the initial Q-values are of the reward's size: the greedy policy starts as the
perceptron's), how often the target network is synchronised, the replay buffer's size and warm-up, one
update per tick, no gradient clipping, ε constant (no schedule), no extra hidden units. :func:`run_episode`
says how an answer reaches the plant; the same seed gives a byte-identical network.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from controller.files import write_bytes_atomic
from controller.mlp import DenseLayer, DenseReluNetwork
from controller.steering import DEFAULT_THRESHOLD_CM, NUM_CLASSES
from training.perceptron import Optimizer
from training.pqlf import (
    INPUT_HIGH,
    INPUT_LOW,
    FloatArray,
    Params,
    condition,
    episode_record,
    executed,
    q_network,
    q_values,
    run_episodes,
    td_loss_and_grads,
)
from training.qlearning import episode_seed
from training.rl_common import (
    EpisodeRecord,
    episode_options,
    history_csv,
    read_history_csv,
)

ALGO: Final = "pqlf-paper"
BUFFER_FIELDS: Final = ("obs", "action", "reward", "next_obs", "done")


@dataclass(frozen=True)
class PaperPqlfConfig:
    """The paper's PQLF hyperparameters (each field says whether the value is the paper's or ours)."""

    episodes: int = 1000
    """Training episodes (paper: 1000; Fig. 5, Fig. 14 and Table 8 run 0 … 1000)."""
    max_steps: int = 1000
    """Ticks (100 ms decisions) per episode before truncation (paper: not given; the tuned PQLF's)."""
    learning_rate: float = 0.01
    """α, the gradient-descent step (paper: 0.01)."""
    gamma: float = 0.9
    """γ, the discount factor per tick (paper: 0.9)."""
    epsilon: float = 0.01
    """ε, the probability of a random answer on each tick (paper: 0.01; constant, the paper gives no schedule)."""
    batch_size: int = 64
    """Minibatch size (paper: 64)."""
    optimizer: str = "sgd"
    """"sgd", plain minibatch gradient descent (paper: "optimizer-gradient descent"), or "adam"."""
    target_sync: int = 500
    """Updates between target-network synchronisations (paper: not given)."""
    buffer_size: int = 100_000
    """Replay buffer capacity in transitions (paper: stored tuples A_j, size not given)."""
    warmup_steps: int = 64
    """Transitions stored before the first update (paper: not given; one minibatch)."""
    train_every: int = 1
    """Ticks between updates (paper: not given; every tick)."""
    initial_q_scale: float = 0.1
    """The output layer starts as the perceptron's, scaled so the largest |Q| on the range box is this
    (paper: not given; the perceptron's logits are hundreds, the rewards are tenths)."""
    configuration: str = ""
    """Train on one configuration only, e.g. "regular100" (the paper's Fig. 5); "" cycles the nine."""
    threshold_cm: float = DEFAULT_THRESHOLD_CM
    """The blocked threshold the controller's arbitration uses (Table 1: 20 cm)."""


# --- the network ----------------------------------------------------------------------------------


def initial_params(perceptron: DenseReluNetwork, config: PaperPqlfConfig) -> Params:
    """The Q-network at episode 0: the perceptron's hidden layer (goal weights 0) and its scaled output layer.

    Raises ``ValueError`` unless the perceptron is a one-hidden-layer network on the three sonars over the
    Q-network's range box (so the hidden units see the same conditioned inputs).
    """
    if perceptron.n_inputs != 3 or len(perceptron.layers) != 2 or perceptron.n_outputs != NUM_CLASSES:
        raise ValueError(f"expected a 3-input, one-hidden-layer, {NUM_CLASSES}-class perceptron")
    if not (
        np.array_equal(perceptron.input_low, INPUT_LOW[:3]) and np.array_equal(perceptron.input_high, INPUT_HIGH[:3])
    ):
        raise ValueError(
            f"the perceptron's range box {perceptron.input_low}…{perceptron.input_high} is not the Q-network's"
        )
    hidden, output = perceptron.layers
    w1 = np.hstack([hidden.weight, np.zeros((hidden.n_out, 2))])
    grid = np.stack(np.meshgrid(*[np.linspace(-1.0, 1.0, 21)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    scale = config.initial_q_scale / float(np.max(np.abs(perceptron.forward_conditioned(grid))))
    return [w1, hidden.bias.copy(), scale * output.weight, scale * output.bias]


def to_network(params: Params, config: PaperPqlfConfig, seed: int, episodes: int) -> DenseReluNetwork:
    """The trained Q-network in the model format of the tuned PQLF (``python -m export`` takes it)."""
    return q_network(
        [DenseLayer(params[0], params[1]), DenseLayer(params[2], params[3])],
        {"variant": "paper", "seed": seed, "episodes": episodes, "config": asdict(config)},
    )


# --- training -------------------------------------------------------------------------------------


@dataclass
class PaperState:
    """Everything a checkpoint holds."""

    params: Params
    target: Params
    optimizer: Optimizer
    buffer: dict[str, FloatArray]
    """Replay buffer: obs (N, 5), action (the answer), reward, next_obs (N, 5), done (terminal, no bootstrap)."""
    size: int
    cursor: int
    updates: int
    history: list[EpisodeRecord]

    @property
    def episodes_done(self) -> int:
        return len(self.history)


def new_state(config: PaperPqlfConfig, perceptron: DenseReluNetwork) -> PaperState:
    params = initial_params(perceptron, config)
    n = config.buffer_size
    buffer = {name: np.zeros((n, 5) if name.endswith("obs") else n) for name in BUFFER_FIELDS}
    optimizer = Optimizer(config.optimizer, config.learning_rate, params)
    return PaperState(params, [p.copy() for p in params], optimizer, buffer, 0, 0, 0, [])


def _store(state: PaperState, obs: FloatArray, answer: int, r: float, obs2: FloatArray, done: bool) -> None:
    i, buf = state.cursor, state.buffer
    buf["obs"][i], buf["action"][i], buf["reward"][i], buf["next_obs"][i], buf["done"][i] = obs, answer, r, obs2, done
    state.cursor = (i + 1) % len(buf["action"])
    state.size = min(state.size + 1, len(buf["action"]))


def td_targets(target: Params, reward: FloatArray, next_obs: FloatArray, done: FloatArray, gamma: float) -> FloatArray:
    """``r + γ · max_a′ Q_target(s′, a′)``, without the bootstrap at terminal steps."""
    result: FloatArray = reward + gamma * (1.0 - done) * q_values(target, condition(next_obs)).max(axis=1)
    return result


DIVERGED: Final = 1e4
"""A parameter beyond this has diverged: 160 × the perceptron's largest weight (~60), and beyond what the
firmware's fixed point (int8 weights, int32 accumulators) can hold beside the sane ones."""


def _update(state: PaperState, config: PaperPqlfConfig, rng: np.random.Generator) -> None:
    """One minibatch step. A step that would take a parameter beyond ±:data:`DIVERGED` (plain gradient descent
    diverging, as at α 0.1) is not taken: the network stays at its last sane parameters, and a diverged run
    goes on with them (still seeded and resumable: nothing but the parameters changes)."""
    idx = rng.integers(state.size, size=config.batch_size)
    buf = state.buffer
    with np.errstate(over="ignore", invalid="ignore"):
        y = td_targets(state.target, buf["reward"][idx], buf["next_obs"][idx], buf["done"][idx], config.gamma)
        actions: NDArray[np.int64] = buf["action"][idx].astype(np.int64)
        obs = condition(buf["obs"][idx])
        _, grads = td_loss_and_grads(state.params, obs, actions, y, np.zeros(len(idx)), 0.0)
        before = [p.copy() for p in state.params]
        state.optimizer.step(state.params, grads)
    if not all(np.all(np.abs(p) <= DIVERGED) for p in state.params):  # NaN fails the comparison too
        for p, old in zip(state.params, before, strict=True):
            p[...] = old
    state.updates += 1
    if state.updates % config.target_sync == 0:
        state.target = [p.copy() for p in state.params]


def run_episode(state: PaperState, config: PaperPqlfConfig, seed: int, episode: int, env: Any) -> EpisodeRecord:
    """One ε-greedy episode, an update every ``train_every`` ticks once the buffer holds ``warmup_steps``.

    Execution, as for the tuned PQLF: the network's answer goes through the
    controller's arbitration (``controller.goal.arbitrate``) and executor
    (:class:`training.rl_common.ClassActions`) before the plant sees it. The action
    the agent learns about is its *answer* (arbitration is part of the environment
    it acts on), so ``max_a′`` ranges over all eight answers, each of which has a
    real consequence. Episodes are the nine configurations in turn (or one, e.g.
    ``regular100`` for Fig. 5) on training scenario seeds
    (:data:`training.rl_common.TRAIN_SCENARIO_SEED0` + episode, far from any
    evaluation seed). All randomness comes from ``(seed, episode)``: the same seed
    gives a byte-identical network; a checkpoint resumes exactly.
    """
    rng = np.random.default_rng([seed, episode, 3])
    obs32, info = env.reset(seed=episode_seed(seed, episode), options=episode_options(episode, config.configuration))
    obs = obs32.astype(np.float64)
    total, max_q_sum, steps = 0.0, 0.0, 0
    while True:
        q = q_values(state.params, condition(obs[None, :]))[0]
        max_q_sum += float(q.max())
        explore = rng.random() < config.epsilon
        answer = int(rng.integers(NUM_CLASSES)) if explore else int(np.argmax(q))
        obs2_32, reward, terminated, truncated, info = env.step(executed(obs, answer, config.threshold_cm))
        obs2 = obs2_32.astype(np.float64)
        _store(state, obs, answer, float(reward), obs2, bool(terminated))
        if state.size >= config.warmup_steps and steps % config.train_every == 0:
            _update(state, config, rng)
        total += float(reward)
        steps += 1
        obs = obs2
        if terminated or truncated:
            break
    return episode_record(episode, info, steps, total, max_q_sum)


def train(
    config: PaperPqlfConfig,
    seed: int,
    perceptron: DenseReluNetwork | None = None,
    state: PaperState | None = None,
    on_episode: Callable[[PaperState], None] | None = None,
    until: int | None = None,
) -> PaperState:
    """Start from the perceptron (or continue ``state``) and train up to ``config.episodes`` (or ``until``).

    Raises ``ValueError`` without a perceptron and without a state to continue.
    """
    if state is None:
        if perceptron is None:
            raise ValueError("the paper's PQLF starts from the supervised perceptron (or a checkpoint state)")
        state = new_state(config, perceptron)
    return run_episodes(state, config.episodes, config.max_steps, until,
                        lambda env, episode: run_episode(state, config, seed, episode, env), on_episode)  # fmt: skip


# --- checkpoints ----------------------------------------------------------------------------------


def save_checkpoint(state: PaperState, config: PaperPqlfConfig, seed: int, path: Path) -> None:
    """Everything to resume, as one ``.npz`` (written atomically)."""
    header = {"algo": ALGO, "seed": seed, "config": asdict(config), "size": state.size, "cursor": state.cursor,
              "updates": state.updates, "optimizer_steps": state.optimizer.step_count,
              "history_csv": history_csv(state.history)}  # fmt: skip
    arrays: dict[str, Any] = {"header": np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)}
    groups = {"p": state.params, "t": state.target, "m": state.optimizer.m, "v": state.optimizer.v}
    arrays.update({f"{key}{k}": values[k] for key, values in groups.items() for k in range(4)})
    arrays.update({f"buf_{name}": values[: state.size] for name, values in state.buffer.items()})
    out = io.BytesIO()
    np.savez_compressed(out, **arrays)
    write_bytes_atomic(path, out.getvalue())


def load_checkpoint(path: Path) -> tuple[PaperState, PaperPqlfConfig, dict[str, Any]]:
    """The state, its config and the header (seed); raises ``ValueError`` for another algorithm's file."""
    with np.load(path) as data:
        header = json.loads(bytes(data["header"]).decode())
        if header.get("algo") != ALGO:
            raise ValueError(f"{path} is not a {ALGO} checkpoint")
        config = PaperPqlfConfig(**header["config"])
        arrays = {key: [data[f"{key}{k}"].copy() for k in range(4)] for key in "ptmv"}
        optimizer = Optimizer(config.optimizer, config.learning_rate, arrays["p"])
        optimizer.m, optimizer.v, optimizer.step_count = arrays["m"], arrays["v"], int(header["optimizer_steps"])
        buffer = {}
        for name in BUFFER_FIELDS:
            stored = data[f"buf_{name}"]
            buffer[name] = np.zeros((config.buffer_size, *stored.shape[1:]))
            buffer[name][: len(stored)] = stored
    state = PaperState(arrays["p"], arrays["t"], optimizer, buffer, int(header["size"]), int(header["cursor"]),
                       int(header["updates"]), read_history_csv(header["history_csv"]))  # fmt: skip
    return state, config, header
