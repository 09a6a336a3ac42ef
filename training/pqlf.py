"""PQLF's TD learner: the perceptron's prior plus a learned Q-network (Eq. 5), read top to bottom.

Not the shipped PQLF (that is :mod:`training.pqlf_evidence`, which keeps this module's prior): no variant
of this learner beat the table on development seeds (``docs/PQLF_RECORD.md`` records each and its score).
It trains Fig. 5's PQLF curves.

Fusion (our reading; the paper does not say how): ``Q(s, a) = P(s, a) + Q_θ(s, a)``. ``P`` is the prior,
the perceptron's decision rule with a fixed margin (:func:`prior_params`); ``Q_θ`` is a one-hidden-layer
ReLU network on the five inputs whose output layer starts at zero, so the greedy policy starts as the
perceptron's; the loss is the TD error (Eq. 5) plus a shrink of the learned advantage, so the prior
decides where the replay data says nothing (:func:`td_loss_and_grads`). The sum is one ReLU network
(:func:`to_network`) that the export path takes like the perceptron. The chosen class goes through the
controller's arbitration, a class chosen while a sonar is blocked is kept (a semi-Markov decision), and
the Q-learning (n-step returns, exploration, checkpoints) is set out at :func:`run_episode`.
"""

from __future__ import annotations

import copy
import io
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Final, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from controller.files import write_bytes_atomic
from controller.goal import arbitrate, arbitrate_many, table_class
from controller.mlp import DenseLayer, DenseReluNetwork
from controller.policies import PQLF_INPUTS
from controller.steering import CLEAR_CLASS, DEFAULT_THRESHOLD_CM, NUM_CLASSES, STEERING_TABLE, classify_many
from training.perceptron import Optimizer, init_params
from training.qlearning import episode_seed
from training.rl_common import EpisodeRecord, episode_options, history_csv, make_env, read_history_csv

FloatArray = NDArray[np.float64]
Params = list[FloatArray]
INPUT_LOW: Final = (0.0, 0.0, 0.0, -math.pi, 0.0)
INPUT_HIGH: Final = (100.0, 100.0, 100.0, math.pi, 30.0)
"""The Q-network's input box: the perceptron's range box (beyond 1 m all ranges look alike), distance up to the
Free room's diagonal."""


@dataclass(frozen=True)
class PqlfConfig:
    """Hyperparameters. Paper: γ 0.9, ε 0.01, lr 0.01, batch 64, MSE loss (Eq. 5); our γ and lr differ (below)."""

    episodes: int = 400
    """Training episodes (cycling through the nine configurations)."""
    max_steps: int = 1000
    """Decisions (100 ms ticks) per episode before truncation."""
    hidden: int = 32
    """Units in the learned network's hidden layer (the exported network adds the perceptron's)."""
    learning_rate: float = 0.001
    """Adam step size (paper: 0.01; at 0.01 the learned part's noise outgrows the prior's margin within
    a few dozen episodes)."""
    gamma: float = 0.99
    """Discount factor per 100 ms tick (paper: 0.9; at 0.9 the horizon is 1 s, 20 cm of travel — shorter
    than any manoeuvre's consequence; 0.99 sees 10 s, and Table 12 shows both)."""
    epsilon: float = 0.01
    """Probability of starting an exploratory class on a clear tick (paper: 0.01)."""
    explore_hold: int = 30
    """An exploratory class is held for 1 … this many ticks (uniform)."""
    blocked_epsilon: float = 0.2
    """Probability of starting an exploratory class at a decision while a sonar is blocked (the only ticks
    where the class matters; a decision lasts up to ``decision_hold`` ticks)."""
    decision_hold: int = 20
    """A greedy class chosen while a sonar is blocked is kept while the same sonars stay blocked, up to this
    many ticks (1: a decision every tick)."""
    n_step: int = 30
    """Ticks of reward in a TD target before bootstrapping (cut at the next free decision; 1: one-step)."""
    batch_size: int = 64
    """Minibatch size (paper: 64)."""
    buffer_size: int = 100_000
    warmup_steps: int = 2_000
    """Transitions collected before the first update."""
    train_every: int = 2
    """Ticks between updates."""
    target_sync: int = 500
    """Updates between target-network synchronisations."""
    grad_clip: float = 10.0
    """Largest gradient norm per update."""
    advantage_shrink: float = 1.0
    """Weight of the squared learned advantage in the loss: the learned part departs from the prior's
    ranking only as far as the TD targets keep pushing it (where data is thin, the prior decides)."""
    prior_margin: float = 0.1
    """How far the perceptron's class is ahead of the others in the prior (per differing sonar), in Q units."""
    threshold_cm: float = DEFAULT_THRESHOLD_CM
    configuration: str = ""
    """Train on one configuration only, e.g. "regular100" (the paper's Fig. 5); "" cycles the nine."""
    rollout_probability: float = 0.0
    """Probability that a blocked decision is also valued by paired rollouts (:func:`paired_rollouts`); 0 = off,
    the default (docs/PQLF_RECORD.md says what they did on development seeds)."""
    rollout_horizon: int = 100
    """Ticks of each paired rollout before it bootstraps on the target network."""
    rollout_hold: int = 1
    """Ticks a class chosen while blocked is kept in a rollout while the same sonars stay blocked (1: the
    controller's per-tick answer, as deployed; ``decision_hold``: as in training)."""


# --- the two parts and their sum ------------------------------------------------------------------


def condition(x: FloatArray) -> FloatArray:
    """Raw observations (n, 5) → the network's inputs in [-1, 1] (clamped to the input box)."""
    low, high = np.asarray(INPUT_LOW), np.asarray(INPUT_HIGH)
    result: FloatArray = (np.clip(x, low, high) - (high + low) / 2) / ((high - low) / 2)
    return result


def q_values(params: Params, u: FloatArray) -> FloatArray:
    """A one-hidden-layer ReLU network on conditioned inputs: the learned part, the prior or their sum."""
    w1, b1, w2, b2 = params
    result: FloatArray = np.maximum(u @ w1.T + b1, 0.0) @ w2.T + b2
    return result


def perceptron_patterns(perceptron: DenseReluNetwork, threshold_cm: float) -> FloatArray:
    """The (L, F, R) blocked pattern (8, 3) of each class, read from the perceptron's answers.

    The perceptron is asked once per pattern (a blocked sonar at a quarter of the threshold, a clear one at
    four times it); raises ``ValueError`` unless the eight answers are the eight classes.
    """
    bits = np.array([[(p >> 2) & 1, (p >> 1) & 1, p & 1] for p in range(8)], dtype=np.float64)
    ranges = np.where(bits > 0, 0.25 * threshold_cm, 4.0 * threshold_cm)
    classes = perceptron.predict(ranges)
    if sorted(classes.tolist()) != list(range(NUM_CLASSES)):
        raise ValueError(f"the perceptron answers {classes.tolist()} on the eight blocked patterns, not each class")
    patterns = np.zeros((NUM_CLASSES, 3))
    patterns[classes] = bits
    return patterns


def table_patterns() -> FloatArray:
    """The (L, F, R) blocked pattern (8, 3) of each class of the seven-case table itself."""
    return np.array([[float(b) for b in row.blocked] for row in STEERING_TABLE])


def prior_params(perceptron: DenseReluNetwork | None, config: PqlfConfig) -> Params:
    """The prior network: ``prior_margin`` · (2 v_a·b − |v_a|²), centred over the classes.

    ``P`` in ``Q(s, a) = P(s, a) + Q_θ(s, a)``: the perceptron's decision rule with a fixed margin. Each
    class ``a`` has the (left, front, right) blocked pattern ``v_a`` on which the perceptron answers ``a``;
    on every state the perceptron's class leads by ``m`` (``prior_margin``) per differing sonar. Exact on
    whole-cm readings, where a smooth regression of the perceptron would blur the ranges just under 20 cm,
    where the robot spends its blocked ticks.

    ``b`` are the three blocked indicators, each two ReLU units (``relu(T − r) − relu(T − 1 − r)``: 1 at
    ``T − 1`` cm and below, 0 from ``T`` up — exact on whole-cm readings); ``v_a`` is class a's pattern.
    At every pattern the class whose pattern it is leads by ``prior_margin`` times the Hamming distance.
    ``perceptron=None`` takes the patterns from the table (what the perceptron learns; for tests and exports).
    """
    patterns = table_patterns() if perceptron is None else perceptron_patterns(perceptron, config.threshold_cm)
    centre, half = (INPUT_HIGH[0] + INPUT_LOW[0]) / 2, (INPUT_HIGH[0] - INPUT_LOW[0]) / 2
    t, m = config.threshold_cm, config.prior_margin
    w1, b1 = np.zeros((6, 5)), np.zeros(6)
    for k in range(3):
        w1[2 * k, k] = w1[2 * k + 1, k] = -half  # r = centre + half · u
        b1[2 * k], b1[2 * k + 1] = t - centre, t - 1.0 - centre
    w2 = np.zeros((NUM_CLASSES, 6))
    w2[:, 0::2], w2[:, 1::2] = 2.0 * m * patterns, -2.0 * m * patterns
    b2 = -m * np.sum(patterns, axis=1)
    w2 -= w2.mean(axis=0)
    b2 -= b2.mean()
    return [w1, b1, w2, b2]


def total_q(params: Params, prior: Params, u: FloatArray) -> FloatArray:
    result: FloatArray = q_values(params, u) + q_values(prior, u)
    return result


def td_loss_and_grads(params: Params, u: FloatArray, actions: NDArray[np.int64], targets: FloatArray,
                      prior_taken: FloatArray, shrink: float) -> tuple[float, Params]:  # fmt: skip
    """MSE between Q(s, a) = prior + Q_θ and the targets (Eq. 5) plus ``shrink`` · mean squared learned
    advantage (Q_θ minus its mean over the classes); gradients for θ only.

    Where the replay data says nothing, the learned part does not reorder the classes and the perceptron
    decides (the principled "fall back where the Q values are not confident"); where TD targets keep
    disagreeing with the prior by more than its margin (a collision costs 1, the margin is 0.1), they win.
    """
    w1, b1, w2, b2 = params
    n = len(actions)
    z = u @ w1.T + b1
    h = np.maximum(z, 0.0)
    q = h @ w2.T + b2
    rows = np.arange(n)
    err = q[rows, actions] + prior_taken - targets
    advantage = q - q.mean(axis=1, keepdims=True)
    grad_q = (2.0 * shrink / q.size) * advantage
    grad_q[rows, actions] += 2.0 * err / n
    grad_z = (grad_q @ w2) * (z > 0)
    loss = float(np.mean(err**2) + shrink * np.mean(advantage**2))
    return loss, [grad_z.T @ u, grad_z.sum(0), grad_q.T @ h, grad_q.sum(0)]


def clip_grads(grads: Params, limit: float) -> None:
    norm = math.sqrt(sum(float(np.sum(g * g)) for g in grads))
    if norm > limit:
        for g in grads:
            g *= limit / norm


def to_network(params: Params, prior: Params, config: PqlfConfig, seed: int, episodes: int) -> DenseReluNetwork:
    """The fused Q-function as one network: hidden units side by side, output layers added.

    Both parts are one-hidden-layer ReLU networks on the same inputs, so their sum is one too: a
    :class:`controller.mlp.DenseReluNetwork` whose argmax is the policy and that the export path takes
    like the perceptron.
    """
    w1 = np.vstack([params[0], prior[0]])
    b1 = np.concatenate([params[1], prior[1]])
    w2 = np.hstack([params[2], prior[2]])
    b2 = params[3] + prior[3]
    return q_network(
        [DenseLayer(w1, b1), DenseLayer(w2, b2)],
        {
            "seed": seed,
            "episodes": episodes,
            "learned_hidden": int(params[0].shape[0]),
            "prior_hidden": int(prior[0].shape[0]),
            "config": asdict(config),
        },
    )


def q_network(layers: list[DenseLayer], metadata: dict[str, Any]) -> DenseReluNetwork:
    """A PQLF Q-network: the five PQLF inputs in their box, one Q-value per class (what ``python -m export``
    and the controller's ``fixed`` backend take); ``metadata`` says which learner and how."""
    return DenseReluNetwork(
        input_low=np.asarray(INPUT_LOW),
        input_high=np.asarray(INPUT_HIGH),
        layers=layers,
        input_names=list(PQLF_INPUTS),
        output_names=[row.name for row in STEERING_TABLE],
        metadata={"kind": "pqlf", "outputs": "q_values", **metadata},
    )


# --- training state -------------------------------------------------------------------------------

BUFFER_FIELDS: Final = ("obs", "action", "reward", "next_obs", "done", "discount")


@dataclass
class PqlfState:
    """Everything a checkpoint holds."""

    params: Params
    target: Params
    prior: Params
    optimizer: Optimizer
    buffer: dict[str, FloatArray]
    """Replay buffer arrays: obs (N, 5), action, reward (the n-step return), next_obs (N, 5) (the state k ticks
    later), done, discount (γ^k, k ≤ n the ticks the return covers)."""
    size: int
    cursor: int
    updates: int
    history: list[EpisodeRecord]

    @property
    def episodes_done(self) -> int:
        return len(self.history)


def new_state(config: PqlfConfig, seed: int, perceptron: DenseReluNetwork | None) -> PqlfState:
    """Random hidden layer, zero output layer: Q starts as the prior.

    ``Q_θ`` is a one-hidden-layer ReLU network on the five inputs (left, front, right cm, goal bearing
    rad, goal distance m) whose output layer starts at zero: the greedy policy starts as the perceptron's
    exactly.
    """
    rng = np.random.default_rng([seed, 0xF05E])
    params = init_params(5, config.hidden, NUM_CLASSES, rng)
    params[2][:] = 0.0
    prior = prior_params(perceptron, config)
    n = config.buffer_size
    buffer = {"obs": np.zeros((n, 5)), "action": np.zeros(n), "reward": np.zeros(n),
              "next_obs": np.zeros((n, 5)), "done": np.zeros(n), "discount": np.zeros(n)}  # fmt: skip
    return PqlfState(params, [p.copy() for p in params], prior, Optimizer("adam", config.learning_rate, params),
                     buffer, 0, 0, 0, [])  # fmt: skip


def _store(state: PqlfState, obs: FloatArray, a: int, r: float, obs2: FloatArray, done: bool, discount: float) -> None:
    i, buf = state.cursor, state.buffer
    buf["obs"][i], buf["action"][i], buf["reward"][i], buf["next_obs"][i], buf["done"][i] = obs, a, r, obs2, done
    buf["discount"][i] = discount
    state.cursor = (i + 1) % len(buf["action"])
    state.size = min(state.size + 1, len(buf["action"]))


def _update(state: PqlfState, config: PqlfConfig, rng: np.random.Generator) -> None:
    idx = rng.integers(state.size, size=config.batch_size)
    buf = state.buffer
    u, u2 = condition(buf["obs"][idx]), condition(buf["next_obs"][idx])
    actions = buf["action"][idx].astype(np.int64)
    q2 = total_q(state.target, state.prior, u2)
    a2 = executed_many(buf["next_obs"][idx], q2.argmax(axis=1), config.threshold_cm)
    next_q = q2[np.arange(len(idx)), a2]
    targets = buf["reward"][idx] + buf["discount"][idx] * (1.0 - buf["done"][idx]) * next_q
    prior_taken = q_values(state.prior, u)[np.arange(len(idx)), actions]
    _, grads = td_loss_and_grads(state.params, u, actions, targets, prior_taken, config.advantage_shrink)
    clip_grads(grads, config.grad_clip)
    state.optimizer.step(state.params, grads)
    state.updates += 1
    if state.updates % config.target_sync == 0:
        state.target = [p.copy() for p in state.params]


def executed(obs: FloatArray, chosen: int, threshold_cm: float) -> int:
    """The class the controller acts on for ``chosen`` (``controller.goal.arbitrate``)."""
    return arbitrate(table_class(float(obs[0]), float(obs[1]), float(obs[2]), threshold_cm), chosen)[0]


def executed_many(x: FloatArray, chosen: NDArray[np.int64], threshold_cm: float) -> NDArray[np.int64]:
    """:func:`executed` for observations (n, 5) and answers (n,)."""
    return arbitrate_many(classify_many(x[:, :3], threshold_cm), chosen)


def greedy(state: PqlfState, obs: FloatArray) -> int:
    """The argmax of the fused Q-function (what the exported network answers)."""
    return int(np.argmax(total_q(state.params, state.prior, condition(obs[None, :]))[0]))


def _flush(state: PqlfState, pending: list[tuple[FloatArray, int, float]], gamma: float, boot_obs: FloatArray,
           done: bool, count: int) -> None:  # fmt: skip
    """Store the first ``count`` open ticks with their returns up to now, bootstrapping on ``boot_obs``."""
    for _ in range(count):
        ret = sum(gamma**i * r for i, (_, _, r) in enumerate(pending))
        _store(state, pending[0][0], pending[0][1], ret, boot_obs, done, gamma ** len(pending))
        pending.pop(0)


def _rollout(
    env: Any, state: PqlfState, config: PqlfConfig, obs: FloatArray, first: int
) -> tuple[float, FloatArray, bool, float]:
    """Run ``env`` (a copy) from ``obs``: ``first`` kept while the same sonars stay blocked (up to
    ``rollout_hold`` ticks), then the greedy policy, for ``rollout_horizon`` ticks; (return, state to bootstrap
    on, terminal, γ^ticks)."""
    t, ret, discount = config.threshold_cm, 0.0, 1.0
    held_table, hold, held = table_class(float(obs[0]), float(obs[1]), float(obs[2]), t), config.rollout_hold, first
    for _ in range(config.rollout_horizon):
        table = table_class(float(obs[0]), float(obs[1]), float(obs[2]), t)
        if table != held_table:
            hold = 0
        held_table = table
        if hold == 0:
            held, hold = greedy(state, obs), (config.rollout_hold if table != CLEAR_CLASS else 1)
        hold -= 1
        obs32, reward, terminated, truncated, _ = env.step(executed(obs, held, t))
        ret += discount * float(reward)
        discount *= config.gamma
        obs = obs32.astype(np.float64)
        if terminated:
            return ret, obs, True, discount
        if truncated:
            break
    return ret, obs, False, discount


def paired_rollouts(state: PqlfState, config: PqlfConfig, env: Any, obs: FloatArray) -> int:
    """Value every distinct class the controller could execute in ``obs`` on its own copy of ``env``.

    The copies share the plant's state and its random generators (sensor noise, movers), so the returns differ
    only by the class taken (common random numbers): a paired comparison of the manoeuvres, where one-step TD
    compares them across different futures. Each is stored as one transition with its return and discount.
    Returns how many were stored.
    """
    classes = sorted({executed(obs, c, config.threshold_cm) for c in range(NUM_CLASSES)})
    for first in classes:
        ret, boot, done, discount = _rollout(copy.deepcopy(env), state, config, obs, first)
        _store(state, obs, first, ret, boot, done, discount)
    return len(classes)


def run_episode(state: PqlfState, config: PqlfConfig, seed: int, episode: int, env: Any) -> EpisodeRecord:
    """One training episode: decisions, exploration, n-step returns and updates.

    Execution: the chosen class goes through the controller's arbitration
    (``controller.goal.arbitrate``) before the environment executes it, in
    training as in evaluation, and the transition stores the class executed.
    What the agent can change is which manoeuvre is taken while a sonar is blocked
    (turn left or right, drive on along a wall, leave a corridor that closes in);
    while nothing is blocked the controller steers to the goal.

    Decisions (semi-Markov, our choice): the payoff of a manoeuvre (drive on along a
    wall instead of turning away, leave a corridor that closes in) shows tens of
    ticks later, far below what one 100 ms tick changes. So a class chosen while a
    sonar is blocked is kept while the same sonars stay blocked, up to
    ``decision_hold`` ticks, and Q(s, a) is the value of keeping ``a`` that long and
    then acting greedily. The evaluated network still answers every tick (as a
    receding-horizon use of these values); where its answer stays the same within
    a blocked pattern, that is the held decision.

    Q-learning: replay buffer, minibatch 64, ``n_step``-tick returns: each tick's
    target is ``Σ_{i<k} γ^i r_i + γ^k · Q_target(s_k, a′)``, where the return runs
    ``k ≤ n_step`` ticks and stops early at the next free decision (a tick where a
    class is chosen while a sonar is blocked, greedy or exploratory: Watkins' cut,
    so a return does not run on past a new choice; an exploratory class started on
    a clear tick is not cut when it acts), at a terminal step (then no bootstrap)
    or at truncation; ``a′`` is the class the controller would execute for the
    greedy answer in ``s_k`` (in a clear state only goal seeking can happen). Ticks
    without a free choice (clear ticks, ticks inside a held decision) do not cut
    the return. Target network synchronised every ``target_sync`` updates, Adam.

    Exploration: on a tick without a decision in force, a random class is started
    with probability ``blocked_epsilon`` (0.2) if a sonar is blocked and ε (0.01, the
    paper's) otherwise, and held for 1 … ``explore_hold`` ticks (temporally
    extended ε-greedy): exploration goes where the class matters, since on a clear
    tick the controller steers to the goal whatever is chosen. Because a blocked
    decision lasts up to ``decision_hold`` ticks, 0.2 per decision is of the order
    of the paper's 0.01 per tick.

    All randomness comes from ``(seed, episode)``; a
    checkpoint holds the parameters, optimiser moments, target network, prior,
    replay buffer (with each transition's return and discount γ^k) and history;
    episodes end with no open returns, so a resumed run continues exactly.
    """
    rng = np.random.default_rng([seed, episode, 2])
    rollout_rng = np.random.default_rng([seed, episode, 3])
    obs32, info = env.reset(seed=episode_seed(seed, episode), options=episode_options(episode, config.configuration))
    obs = obs32.astype(np.float64)
    total, max_q_sum, steps, hold, held_class, held_table, exploring = 0.0, 0.0, 0, 0, 0, CLEAR_CLASS, False
    pending: list[tuple[FloatArray, int, float]] = []  # ticks whose return is still open
    while True:
        q = total_q(state.params, state.prior, condition(obs[None, :]))[0]
        max_q_sum += float(q[executed(obs, int(np.argmax(q)), config.threshold_cm)])
        table = table_class(float(obs[0]), float(obs[1]), float(obs[2]), config.threshold_cm)
        blocked = table != CLEAR_CLASS
        if table != held_table and not exploring:
            hold = 0  # a greedy decision lasts while the same sonars stay blocked
        held_table = table
        decision = hold == 0 and blocked  # a tick where the class is chosen freely
        if (decision and config.rollout_probability > 0 and not env.stopping
                and rollout_rng.random() < config.rollout_probability):  # fmt: skip
            paired_rollouts(state, config, env, obs)
        if hold == 0:
            exploring = bool(rng.random() < (config.blocked_epsilon if blocked else config.epsilon))
            if exploring:
                hold, held_class = int(rng.integers(1, config.explore_hold + 1)), int(rng.integers(NUM_CLASSES))
            else:
                hold, held_class = (config.decision_hold if blocked else 1), int(np.argmax(q))
        hold -= 1
        a = executed(obs, held_class, config.threshold_cm)
        if decision:  # open returns stop here and bootstrap on the greedy value of this state
            _flush(state, pending, config.gamma, obs, False, len(pending))
        obs2_32, reward, terminated, truncated, info = env.step(a)
        obs2 = obs2_32.astype(np.float64)
        pending.append((obs, a, float(reward)))
        if terminated or truncated:
            _flush(state, pending, config.gamma, obs2, bool(terminated), len(pending))
        elif len(pending) == config.n_step:
            _flush(state, pending, config.gamma, obs2, False, 1)
        if state.size >= config.warmup_steps and steps % config.train_every == 0:
            _update(state, config, rng)
        total += float(reward)
        steps += 1
        obs = obs2
        if terminated or truncated:
            break
    return episode_record(episode, info, steps, total, max_q_sum)


def train(
    config: PqlfConfig,
    seed: int,
    perceptron: DenseReluNetwork | None = None,
    state: PqlfState | None = None,
    on_episode: Callable[[PqlfState], None] | None = None,
    until: int | None = None,
) -> PqlfState:
    """Start from the perceptron (or continue ``state``) and train up to ``config.episodes``.

    Raises ``ValueError`` without a perceptron and without a state to continue.
    """
    if state is None:
        if perceptron is None:
            raise ValueError("PQLF needs the supervised perceptron (or a checkpoint state) to start from")
        state = new_state(config, seed, perceptron)
    return run_episodes(state, config.episodes, config.max_steps, until,
                        lambda env, episode: run_episode(state, config, seed, episode, env), on_episode)  # fmt: skip


class _Trained(Protocol):
    history: list[EpisodeRecord]


S = TypeVar("S", bound=_Trained)


def episode_record(episode: int, info: dict[str, Any], steps: int, total: float, max_q_sum: float) -> EpisodeRecord:
    """The record of a finished episode from its last ``info`` and the sums over its ``steps`` ticks."""
    return EpisodeRecord(episode, info["scenario"], steps, total, max_q_sum / steps,
                         bool(info["is_success"]), bool(info["collision"]))  # fmt: skip


def run_episodes(
    state: S,
    episodes: int,
    max_steps: int,
    until: int | None,
    run: Callable[[Any, int], EpisodeRecord],
    on_episode: Callable[[S], None] | None,
) -> S:
    """Append ``run(env, k)`` to the history for episodes ``len(history) … min(until, episodes) − 1`` on one
    training environment, calling ``on_episode`` after each (both PQLF recipes train this way)."""
    env = make_env(max_steps)
    end = episodes if until is None else min(until, episodes)
    for episode in range(len(state.history), end):
        state.history.append(run(env, episode))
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
        arrays[f"p{k}"], arrays[f"t{k}"], arrays[f"q{k}"] = state.params[k], state.target[k], state.prior[k]
        arrays[f"m{k}"], arrays[f"v{k}"] = state.optimizer.m[k], state.optimizer.v[k]
    for name, values in state.buffer.items():
        arrays[f"buf_{name}"] = values[: state.size]
    out = io.BytesIO()
    np.savez_compressed(out, **arrays)
    write_bytes_atomic(path, out.getvalue())


def load_checkpoint(path: Path) -> tuple[PqlfState, dict[str, Any]]:
    """The state and the header (seed, config); raises ``ValueError`` for another algorithm's file."""
    with np.load(path) as data:
        header = json.loads(bytes(data["header"]).decode())
        if header.get("algo") != "pqlf":
            raise ValueError(f"{path} is not a PQLF checkpoint")
        config = header["config"]
        params = [data[f"p{k}"].copy() for k in range(4)]
        optimizer = Optimizer("adam", float(config["learning_rate"]), params)
        optimizer.m = [data[f"m{k}"].copy() for k in range(4)]
        optimizer.v = [data[f"v{k}"].copy() for k in range(4)]
        optimizer.step_count = int(header["adam_steps"])
        buffer = {}
        for name in BUFFER_FIELDS:
            stored = data[f"buf_{name}"]
            full = np.zeros((int(config["buffer_size"]), *stored.shape[1:]))
            full[: len(stored)] = stored
            buffer[name] = full
        state = PqlfState(params, [data[f"t{k}"].copy() for k in range(4)], [data[f"q{k}"].copy() for k in range(4)],
                          optimizer, buffer, int(header["size"]), int(header["cursor"]), int(header["updates"]),
                          read_history_csv(header["history_csv"]))  # fmt: skip
    return state, header
