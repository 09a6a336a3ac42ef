"""PQLF's shipped learner: the perceptron's prior, overruled where paired Monte Carlo evidence says so.

The gain to learn (drive on beside one blocked side instead of turning 45° away from it) is worth about
the prior's margin in return, and one-step TD compares manoeuvres across different futures, so it ranks
them by noise (``docs/PQLF_RECORD.md``). Here the manoeuvres are compared on the *same* future (common
random numbers), and the prior decides wherever that comparison is not significant: a learned,
state-dependent confidence instead of one fixed margin.

Q-function: tabular over *bins* — the (L, F, R) blocked pattern and the band (``band_cm`` wide) of the
nearest blocked range — like the paper's Q-learning over bucketed sonar states. Every blocked tick is in
one bin; clear ticks are goal seeking whatever is chosen (``controller.goal.arbitrate``). Learning is
Monte Carlo policy iteration from the prior (:func:`train` gives the algorithm); :func:`to_network`
writes the policy as one ReLU network, exact on whole-cm readings; every sample, bin and decision is
kept (:class:`EvidenceResult`) and reported.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from controller.files import write_json_atomic, write_text_atomic
from controller.goal import table_class
from controller.mlp import DenseLayer, DenseReluNetwork
from controller.steering import CLEAR_CLASS, DEFAULT_THRESHOLD_CM, NUM_CLASSES, STEERING_TABLE
from training.pqlf import INPUT_HIGH, INPUT_LOW, PqlfConfig, executed, perceptron_patterns, q_network, table_patterns
from training.qlearning import episode_seed
from training.rl_common import EpisodeRecord, episode_options, make_env, write_curves

FloatArray = NDArray[np.float64]
Bin = tuple[int, int]
"""(blocked pattern L·4 + F·2 + R, band of the nearest blocked range)."""

CANDIDATES: Final = tuple(
    row.class_id
    for i, row in enumerate(STEERING_TABLE)
    if row.class_id != CLEAR_CLASS and all(o.steering_deg != row.steering_deg for o in STEERING_TABLE[1:i])
)
"""One class per distinct steering command (LEFT_FRONT turns as FRONT does)."""


def candidate_index(class_id: int) -> int:
    """The candidate whose steering command ``class_id`` executes."""
    steering = STEERING_TABLE[class_id].steering_deg
    return next(i for i, c in enumerate(CANDIDATES) if STEERING_TABLE[c].steering_deg == steering)


@dataclass(frozen=True)
class EvidenceConfig:
    """Hyperparameters (docs/PQLF_RECORD.md says what each was chosen on: development seeds only)."""

    iterations: int = 1
    """Policy-improvement steps: one, since a second drives on beside a side down to 4 cm and collides more
    (docs/PQLF_RECORD.md, "Pooled runs, one improvement step")."""
    episodes: int = 240
    """Training episodes per iteration (cycling through the nine configurations)."""
    max_steps: int = 1000
    sample_probability: float = 0.03
    near_boost: float = 3.0
    near_boost_cm: float = 14.0
    horizon: int = 100
    """Ticks of each rollout, the hold included (10 s; what lies beyond is left out of every copy alike).
    Longer horizons scored within the spread between runs and cost more (docs/PQLF_RECORD.md): the cheapest
    ships, ``make paper`` has 30 minutes."""
    hold: int = 10
    """Ticks a candidate is kept while the same sonars stay blocked, before π_k takes over."""
    gamma: float = 0.99
    confidence_z: float = 2.0
    """z of the lower bound that overrules the prior (z 3 overrules fewer bins and scored less:
    docs/PQLF_RECORD.md)."""
    min_samples: int = 10
    bin_cap: int = 40
    """Samples after which a bin is not sampled again (checked between rounds)."""
    round_episodes: int = 48
    band_cm: int = 2
    max_run_bands: int = 10
    """Adjacent bands whose samples are pooled into one decision (1: bin by bin; docs/PQLF_RECORD.md compares
    the two)."""
    threshold_cm: float = DEFAULT_THRESHOLD_CM
    prior_margin: float = PqlfConfig.prior_margin
    configuration: str = ""
    """Train on one configuration only (e.g. "regular100"); "" cycles the nine."""


def bin_of(left: float, front: float, right: float, config: EvidenceConfig) -> Bin | None:
    """The bin of a reading (None while no sonar is blocked)."""
    t = config.threshold_cm
    ranges = (left, front, right)
    blocked = [r < t for r in ranges]
    if not any(blocked):
        return None
    nearest = min(r for r, b in zip(ranges, blocked, strict=True) if b)
    bands = math.ceil(t / config.band_cm)
    return 4 * blocked[0] + 2 * blocked[1] + blocked[2], min(max(int(nearest // config.band_cm), 0), bands - 1)


@dataclass
class EvidencePolicy:
    """π: the prior's class in every blocked pattern, replaced by ``decisions`` in their bins."""

    prior_class: dict[int, int]
    """Blocked pattern → the perceptron's class."""
    decisions: dict[Bin, int] = field(default_factory=dict)

    def decide(self, obs: Sequence[float] | FloatArray, config: EvidenceConfig) -> int:
        b = bin_of(float(obs[0]), float(obs[1]), float(obs[2]), config)
        if b is None:
            return CLEAR_CLASS
        return self.decisions.get(b, self.prior_class[b[0]])

    def base(self, b: Bin) -> int:
        return self.decisions.get(b, self.prior_class[b[0]])


def pattern_classes(patterns: FloatArray) -> dict[int, int]:
    """Blocked pattern (L·4 + F·2 + R) → the class whose pattern it is."""
    return {int(4 * v[0] + 2 * v[1] + v[2]): a for a, v in enumerate(patterns) if a != CLEAR_CLASS}


@dataclass(frozen=True)
class Sample:
    bin: Bin
    base: int
    returns: tuple[float, ...]
    """Discounted return per candidate (``nan`` where racing dropped it)."""


def rollout(env: Any, obs: FloatArray, first: int, policy: EvidencePolicy, config: EvidenceConfig) -> float:
    """The discounted return of keeping ``first`` (same sonars blocked, ≤ ``hold`` ticks), then π."""
    t = config.threshold_cm
    start = table_class(float(obs[0]), float(obs[1]), float(obs[2]), t)
    ret, discount, kept = 0.0, 1.0, True
    for k in range(config.horizon):
        kept = kept and k < config.hold and table_class(float(obs[0]), float(obs[1]), float(obs[2]), t) == start
        chosen = first if kept else policy.decide(obs, config)
        obs32, reward, terminated, truncated, _ = env.step(executed(obs, chosen, t))
        obs = obs32.astype(np.float64)
        ret += discount * float(reward)
        discount *= config.gamma
        if terminated or truncated:
            break
    return ret


@dataclass(frozen=True)
class EpisodeJob:
    seed: int
    episode: int
    config: EvidenceConfig
    policy: EvidencePolicy
    closed: frozenset[Bin]
    """Bins not sampled any more (at ``bin_cap``)."""
    dropped: dict[Bin, frozenset[int]]
    """Candidates (indices) not rolled out any more, per bin."""


def run_episode(job: EpisodeJob) -> tuple[EpisodeRecord, list[Sample]]:
    """One training episode under π with its paired rollouts."""
    config, policy = job.config, job.policy
    rng = np.random.default_rng([job.seed, job.episode, 5])
    env = make_env(config.max_steps)
    obs32, info = env.reset(seed=episode_seed(job.seed, job.episode),
                            options=episode_options(job.episode, config.configuration))  # fmt: skip
    obs, samples, total, steps = obs32.astype(np.float64), [], 0.0, 0
    while True:
        b = bin_of(float(obs[0]), float(obs[1]), float(obs[2]), config)
        if b is not None and b not in job.closed and not env.stopping:
            near = min(obs[:3]) < config.near_boost_cm
            if rng.random() < config.sample_probability * (config.near_boost if near else 1.0):
                base, skip = policy.base(b), job.dropped.get(b, frozenset())
                returns = tuple(math.nan if (i in skip and i != candidate_index(base))
                                else rollout(copy.deepcopy(env), obs.copy(), c, policy, config)
                                for i, c in enumerate(CANDIDATES))  # fmt: skip
                samples.append(Sample(b, base, returns))
        obs32, reward, terminated, truncated, info = env.step(executed(obs, policy.decide(obs, config),
                                                                       config.threshold_cm))  # fmt: skip
        obs, total, steps = obs32.astype(np.float64), total + float(reward), steps + 1
        if terminated or truncated:
            break
    max_q = float(np.mean([np.nanmax(s.returns) for s in samples])) if samples else math.nan  # Monte Carlo max Q
    record = EpisodeRecord(job.episode, info["scenario"], steps, total, max_q, bool(info["is_success"]),
                           bool(info["collision"]))  # fmt: skip
    return record, samples


@dataclass(frozen=True)
class BinStats:
    """The paired advantages of one bin's candidates over π_k's class there."""

    iteration: int
    bin: Bin
    base: int
    n: tuple[int, ...]
    mean: tuple[float, ...]
    se: tuple[float, ...]
    decision: int
    """π_{k+1}'s class in the bin."""


@dataclass(frozen=True)
class Run:
    """Adjacent bands of one pattern given one class on their pooled paired evidence."""

    iteration: int
    pattern: int
    bands: tuple[int, int]
    """First and last band (inclusive)."""
    decision: int
    n: int
    mean: float
    se: float


def _band_stats(group: Sequence[Sample], iteration: int, b: Bin) -> BinStats:
    base = group[0].base
    returns = np.array([s.returns for s in group])
    diffs = returns - returns[:, [candidate_index(base)]]
    n = np.sum(np.isfinite(diffs), axis=0)
    mean = np.array([np.nanmean(d) if k else math.nan for d, k in zip(diffs.T, n, strict=True)])
    sd = np.array([np.nanstd(d, ddof=1) if k > 1 else math.inf for d, k in zip(diffs.T, n, strict=True)])
    se = sd / np.sqrt(np.maximum(n, 1))
    return BinStats(iteration, b, base, tuple(int(k) for k in n), tuple(float(x) for x in mean),
                    tuple(float(x) for x in se), base)  # fmt: skip


def pooled(stats: Sequence[BinStats], i: int) -> tuple[int, float, float]:
    """Candidate ``i``'s paired advantage over the union of the bins' samples: (n, mean, standard error).

    Exact from each bin's n, mean and SE: the pooled sum of squares is the bins' own plus their means'
    spread around the pooled mean."""
    n = np.array([s.n[i] for s in stats], dtype=np.float64)
    mean = np.array([s.mean[i] for s in stats])
    sd = np.array([s.se[i] for s in stats]) * np.sqrt(n)
    total = float(n.sum())
    grand = float(n @ mean) / total
    squares = float(np.sum((n - 1) * sd**2) + n @ (mean - grand) ** 2)
    return int(total), grand, math.sqrt(squares / (total - 1) / total) if total > 1 else math.inf


def choose_runs(stats: Sequence[BinStats], iteration: int, config: EvidenceConfig) -> list[Run]:
    """One pattern's bins (sorted by band): the runs of adjacent bands to give a new class.

    A run's pooled lower bound (mean − z·SE) must be above 0, and each of its bins needs ``min_samples``
    samples of the class; among such sets of disjoint runs, the one with the largest estimated gain
    (Σ mean · n) is taken (dynamic programming over the bands). ``max_run_bands`` 1 decides bin by bin."""
    best: list[tuple[float, list[Run]]] = [(0.0, [])]
    for j in range(1, len(stats) + 1):
        choice = best[j - 1]  # the j-th bin keeps π_k's class
        for i in range(j - 1, max(j - config.max_run_bands, 0) - 1, -1):
            part = stats[i:j]
            if part[-1].bin[1] - part[0].bin[1] != j - 1 - i:
                break  # a band in between was never sampled
            for c, cls in enumerate(CANDIDATES):
                if any(s.n[c] < config.min_samples for s in part):
                    continue
                n, mean, se = pooled(part, c)
                if mean - config.confidence_z * se > 0 and best[i][0] + mean * n > choice[0]:
                    run = Run(iteration, part[0].bin[0], (part[0].bin[1], part[-1].bin[1]), cls, n, mean, se)
                    choice = (best[i][0] + mean * n, [*best[i][1], run])
        best.append(choice)
    return best[-1][1]


def sampled_bins(samples: Sequence[Sample], iteration: int) -> list[BinStats]:
    """Each sampled bin's statistics (in bin order), π_k's class as its decision."""
    by_bin: dict[Bin, list[Sample]] = {}
    for s in samples:
        by_bin.setdefault(s.bin, []).append(s)
    return [_band_stats(by_bin[b], iteration, b) for b in sorted(by_bin)]


def bin_stats(samples: Sequence[Sample], iteration: int, config: EvidenceConfig) -> list[BinStats]:
    """Per bin: each candidate's paired advantage (mean, standard error) and the class π_{k+1} takes."""
    return decide(samples, iteration, config)[0]


def decide(samples: Sequence[Sample], iteration: int, config: EvidenceConfig) -> tuple[list[BinStats], list[Run]]:
    """Every sampled bin's statistics and π_{k+1}'s class there, and the runs that gave those classes."""
    stats = sampled_bins(samples, iteration)
    runs = [run for pattern in sorted({s.bin[0] for s in stats})
            for run in choose_runs([s for s in stats if s.bin[0] == pattern], iteration, config)]  # fmt: skip
    new = {(r.pattern, band): r.decision for r in runs for band in range(r.bands[0], r.bands[1] + 1)}
    return [replace(s, decision=new.get(s.bin, s.base)) for s in stats], runs


def racing(samples: Sequence[Sample], config: EvidenceConfig) -> tuple[frozenset[Bin], dict[Bin, frozenset[int]]]:
    """Bins at ``bin_cap`` and, per bin, the candidates significantly worse than π_k's class there."""
    stats = sampled_bins(samples, 0)
    closed = frozenset(s.bin for s in stats if s.n[candidate_index(s.base)] >= config.bin_cap)  # π_k's: every sample
    upper = {s.bin: np.asarray(s.mean) + config.confidence_z * np.asarray(s.se) for s in stats}
    dropped = {s.bin: frozenset(i for i, u in enumerate(upper[s.bin]) if s.n[i] >= config.min_samples and u < 0)
               for s in stats}  # fmt: skip
    return closed, dropped


@dataclass
class EvidenceResult:
    policy: EvidencePolicy
    stats: list[BinStats]
    history: list[EpisodeRecord]
    samples: int
    runs: list[Run] = field(default_factory=list)


def _map(jobs: list[EpisodeJob], workers: int) -> list[tuple[EpisodeRecord, list[Sample]]]:
    if workers <= 1:
        return [run_episode(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(run_episode, jobs))


def train(config: EvidenceConfig, seed: int, patterns: FloatArray, workers: int = 1,
          on_iteration: Callable[[int, list[BinStats]], None] | None = None) -> EvidenceResult:  # fmt: skip
    """Monte Carlo policy iteration from the prior; the same for any ``workers``.

    Learning is Monte Carlo policy iteration (Sutton & Barto 2018, ch. 5; options and their interruption,
    Sutton, Precup & Singh 1999). Policy π₀ answers the perceptron's class in every bin (exactly the prior of
    :mod:`training.pqlf`, margin and all). Iteration k:

    1. Run π_k on training episodes (scenario seeds never evaluated); at a blocked tick, with probability
       ``sample_probability`` (× ``near_boost`` while the nearest blocked range is under ``near_boost_cm``, where
       π₀ rarely goes), copy the environment once per candidate manoeuvre (one class per distinct steering
       command). Each copy keeps its candidate while the same sonars stay blocked, up to ``hold`` ticks, then
       follows π_k, for ``horizon`` ticks; all copies share the plant and its random generators, so their
       discounted returns differ only by the manoeuvre (paired evidence of Q^π_k(s, a) − Q^π_k(s, π_k(s))).
       Episodes run in rounds of ``round_episodes``: after a round, a bin with ``bin_cap`` samples is not sampled
       again, and a candidate whose upper bound (mean + z·SE) is below 0 is not rolled out again there (racing).
    2. Per blocked pattern, a candidate becomes π_{k+1}'s class over a *run* of adjacent bands where its
       paired advantage, pooled over the run's samples, has a lower bound mean − ``confidence_z`` · SE above 0
       (each bin with at least ``min_samples`` samples of it); of all sets of disjoint such runs the one with the
       largest estimated gain (Σ mean · n) is taken (:func:`choose_runs`). Elsewhere π_k's class stays. Pooling is
       what a bin alone cannot do: a gain of ~0.05 in return is within one bin's noise (SE 0.02–0.07) and clear
       over five (the policy improvement theorem needs the change to gain on the states it covers, not on each).

    The deployed network answers every tick, so a kept manoeuvre is re-chosen each tick (interrupting an option
    for a better one does not make a policy worse). :func:`to_network` writes π as one ReLU network, exact on
    whole-cm readings: the prior's Q-values plus, in each overruled bin, the bin's class one ``prior_margin``
    above the prior's class. Every sample, bin and decision is kept (:class:`EvidenceResult`) and reported.
    """
    policy = EvidencePolicy(pattern_classes(patterns))
    all_stats, all_runs, history, count = [], [], [], 0
    for k in range(config.iterations):
        samples: list[Sample] = []
        first = k * config.episodes
        for start in range(first, first + config.episodes, config.round_episodes):
            closed, dropped = racing(samples, config)
            end = min(start + config.round_episodes, first + config.episodes)
            jobs = [EpisodeJob(seed, e, config, policy, closed, dropped) for e in range(start, end)]
            for record, found in _map(jobs, workers):
                history.append(record)
                samples += [s for s in found if s.bin not in closed]
        stats, runs = decide(samples, k, config)
        count += len(samples)
        policy = EvidencePolicy(policy.prior_class, {**policy.decisions, **{s.bin: s.decision for s in stats}})
        policy.decisions = {b: c for b, c in policy.decisions.items() if c != policy.prior_class[b[0]]}
        all_stats += stats
        all_runs += runs
        if on_iteration is not None:
            on_iteration(k, stats)
    return EvidenceResult(policy, all_stats, history, count, all_runs)


# --- π as one ReLU network ------------------------------------------------------------------------


def _band_edges(j: int, config: EvidenceConfig) -> tuple[float, float]:
    bands = math.ceil(config.threshold_cm / config.band_cm)
    upper = config.threshold_cm if j == bands - 1 else float((j + 1) * config.band_cm)
    return float(j * config.band_cm), upper


def decision_runs(decisions: dict[Bin, int], config: EvidenceConfig) -> list[tuple[int, float, float, int]]:
    """Adjacent bands of one pattern with one class, merged: (pattern, low cm, high cm, class) — fewer units."""
    runs: list[tuple[int, float, float, int]] = []
    for (pattern, band), c in sorted(decisions.items()):
        low, high = _band_edges(band, config)
        if runs and runs[-1][0] == pattern and runs[-1][3] == c and runs[-1][2] == low:
            runs[-1] = (pattern, runs[-1][1], high, c)
        else:
            runs.append((pattern, low, high, c))
    return runs


def _run_terms(pattern: int, low: float, high: float, config: EvidenceConfig) -> list[list[tuple[int, float, bool]]]:
    """ "``pattern`` blocked, nearest in [low, high)" as disjoint conjunctions of literals (sonar, edge e,
    True: r < e / False: r ≥ e): one per blocked sonar that is the nearest (ties go to the first)."""
    t = config.threshold_cm
    blocked = [bool(pattern >> (2 - k) & 1) for k in range(3)]
    terms = []
    for k in (i for i in range(3) if blocked[i]):
        term = [(k, high, True), (k, low, False)]
        for other in range(3):
            if other == k:
                continue
            if not blocked[other]:
                term.append((other, t, False))
            else:
                term += [(other, t, True), (other, high if other < k else low, False)]
        if _possible(term):
            terms.append(term)
    return terms


def _possible(term: list[tuple[int, float, bool]]) -> bool:
    """Whether some reading satisfies every literal (each sonar's interval [max ≥-edge, min <-edge) non-empty)."""
    for k in range(3):
        low = max([e for s, e, below in term if s == k and not below], default=-math.inf)
        high = min([e for s, e, below in term if s == k and below], default=math.inf)
        if low >= high:
            return False
    return True


def to_network(policy: EvidencePolicy, patterns: FloatArray, config: EvidenceConfig, seed: int) -> DenseReluNetwork:
    """π as a two-hidden-layer ReLU network, exact on whole-cm readings.

    Layer 1: per sonar and edge e, ``relu(e − r)`` and ``relu(e − 1 − r)``; their difference is [r < e].
    Layer 2: the three blocked indicators, then one unit per conjunction of a run of overruled bins
    (``relu(2·(Σ literals − count) + 1)``: 1 when every literal holds, else 0, with room for rounding).
    Output: the prior's Q-values (margin ``prior_margin`` per differing sonar) plus, in an overruled bin,
    its class lifted to one margin above the prior's class.
    """
    t, m = config.threshold_cm, config.prior_margin
    conjunctions = [(pattern, c, term) for pattern, low, high, c in decision_runs(policy.decisions, config)
                    for term in _run_terms(pattern, low, high, config)]  # fmt: skip
    edges = sorted({(k, t) for k in range(3)} | {(lit[0], lit[1]) for _, _, term in conjunctions for lit in term})
    edges = [(k, e) for k, e in edges if e > 0]
    centre, half = (INPUT_HIGH[0] + INPUT_LOW[0]) / 2, (INPUT_HIGH[0] - INPUT_LOW[0]) / 2
    w1, b1 = np.zeros((2 * len(edges), 5)), np.zeros(2 * len(edges))
    for i, (k, e) in enumerate(edges):
        w1[2 * i, k] = w1[2 * i + 1, k] = -half  # r = centre + half · u
        b1[2 * i], b1[2 * i + 1] = e - centre, e - 1.0 - centre
    column = {edge: i for i, edge in enumerate(edges)}

    def literal(k: int, e: float, below: bool) -> tuple[FloatArray, float]:
        """[r_k < e] (below) or [r_k ≥ e] as layer-1 weights and a constant."""
        w = np.zeros(2 * len(edges))
        if e > 0:
            w[2 * column[(k, e)]], w[2 * column[(k, e)] + 1] = 1.0, -1.0
        return (w, 0.0) if below else (-w, 1.0)

    rows, biases = [], []
    for k in range(3):
        w, c = literal(k, t, True)
        rows.append(w)
        biases.append(c)
    for _, _, term in conjunctions:
        parts = [literal(*lit) for lit in term]
        rows.append(2.0 * np.sum([w for w, _ in parts], axis=0))
        biases.append(2.0 * (sum(c for _, c in parts) - len(parts)) + 1.0)
    w2, b2 = np.array(rows), np.array(biases)
    prior_w = 2.0 * m * patterns
    prior_b = -m * np.sum(patterns, axis=1)
    prior_w, prior_b = prior_w - prior_w.mean(axis=0), prior_b - prior_b.mean()
    w3 = np.zeros((NUM_CLASSES, len(rows)))
    w3[:, :3] = prior_w
    for u, (pattern, c, _) in enumerate(conjunctions):
        bits = np.array([pattern >> 2 & 1, pattern >> 1 & 1, pattern & 1], dtype=np.float64)
        q = prior_w @ bits + prior_b
        w3[c, 3 + u] = q[policy.prior_class[pattern]] - q[c] + m
    return q_network(
        [DenseLayer(w1, b1), DenseLayer(w2, b2), DenseLayer(w3, prior_b)],
        {
            "learner": "evidence",
            "seed": seed,
            "config": asdict(config),
            "decisions": [[b[0], b[1], c] for b, c in sorted(policy.decisions.items())],
        },
    )


def prior_patterns(perceptron: DenseReluNetwork | None, config: EvidenceConfig) -> FloatArray:
    """Each class's blocked pattern, read from the perceptron (or the table's own for ``None``)."""
    return table_patterns() if perceptron is None else perceptron_patterns(perceptron, config.threshold_cm)


# --- what was learned, as files ---------------------------------------------------------------------

PATTERN_NAMES: Final = {4: "L", 2: "F", 1: "R", 6: "L+F", 5: "L+R", 3: "F+R", 7: "L+F+R"}


def run_label(run: Run, config: EvidenceConfig) -> str:
    low, high = _band_edges(run.bands[0], config)[0], _band_edges(run.bands[1], config)[1]
    return f"{PATTERN_NAMES[run.pattern]} blocked, nearest {low:g}–{high:g} cm"


def evidence_markdown(result: EvidenceResult, config: EvidenceConfig) -> str:
    """The runs of bins where the evidence overruled π_k, their pooled paired advantage, and the final policy."""
    z = config.confidence_z
    lines = [
        f"PQLF's evidence: {config.iterations} iteration{'s' if config.iterations > 1 else ''} × "
        f"{config.episodes} training episodes, "
        f"{result.samples} sampled states; a class replaces π_k's over a run of adjacent bins (up to "
        f"{config.max_run_bands} {config.band_cm}-cm bands) where its pooled paired advantage's lower bound "
        f"(mean − {z:g}·SE, ≥ {config.min_samples} samples in each bin) is above 0.",
        "",
        "| iteration | bins | n | π_k's class | new class | advantage (mean ± SE) |",
        "|---|---|---|---|---|---|",
    ]
    for run in result.runs:
        bases = {s.base for s in result.stats if s.iteration == run.iteration and s.bin[0] == run.pattern
                 and run.bands[0] <= s.bin[1] <= run.bands[1]}  # fmt: skip
        lines.append(
            f"| {run.iteration} | {run_label(run, config)} | {run.n} | "
            f"{' / '.join(STEERING_TABLE[c].name for c in sorted(bases))} | "
            f"{STEERING_TABLE[run.decision].name} | {run.mean:+.3f} ± {run.se:.3f} |"
        )
    lines += [
        "",
        "Shipped policy: the perceptron's class except in "
        + (
            ", ".join(
                f"{PATTERN_NAMES[p]} blocked, nearest {low:g}–{high:g} cm → {STEERING_TABLE[c].name}"
                for p, low, high, c in decision_runs(result.policy.decisions, config)
            )
            or "no bin"
        )
        + ".",
    ]
    return "\n".join(lines) + "\n"


def _finite(values: Sequence[float]) -> list[float | None]:
    """JSON has no NaN or infinity: a candidate never rolled out (or once) has no mean or error."""
    return [v if math.isfinite(v) else None for v in values]


def write_result(result: EvidenceResult, config: EvidenceConfig, seed: int, patterns: FloatArray, out: Path) -> None:
    """model.json (the network), evidence.json (every bin's statistics), evidence.md, history and curves."""
    to_network(result.policy, patterns, config, seed).save(out / "model.json")
    bins = [{**asdict(s), "mean": _finite(s.mean), "se": _finite(s.se)} for s in result.stats]
    write_json_atomic(out / "evidence.json", {"seed": seed, "config": asdict(config), "samples": result.samples,
                                              "bins": bins, "runs": [asdict(r) for r in result.runs]})  # fmt: skip
    write_text_atomic(out / "evidence.md", evidence_markdown(result, config))
    write_curves(result.history, out, "PQLF (evidence)")
