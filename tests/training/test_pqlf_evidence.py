"""PQLF's shipped learner: bins, the confidence gate, racing, the exact network, seeded training."""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import asdict, replace

import numpy as np
import pytest

from controller.steering import CLEAR_CLASS, STEERING_TABLE
from training import pqlf_evidence

CONFIG = pqlf_evidence.EvidenceConfig()
CORRIDOR, LEFT, RIGHT, FRONT, LEFT_FRONT = 2, 4, 5, 1, 3
READINGS = [*range(0, 26), 40, 99, 300]
"""Whole-cm readings: every band, the threshold's neighbours, far and beyond the input box."""


def policy(decisions: dict[pqlf_evidence.Bin, int]) -> pqlf_evidence.EvidencePolicy:
    return pqlf_evidence.EvidencePolicy(pqlf_evidence.pattern_classes(pqlf_evidence.table_patterns()), decisions)


def test_bins_are_the_blocked_pattern_and_the_nearest_blocked_band():
    assert pqlf_evidence.bin_of(30, 40, 20, CONFIG) is None  # 20 cm is clear (blocked is < 20)
    assert pqlf_evidence.bin_of(7, 40, 99, CONFIG) == (4, 3)
    assert pqlf_evidence.bin_of(30, 40, 19, CONFIG) == (1, 9)
    assert pqlf_evidence.bin_of(12, 3, 15, CONFIG) == (7, 1)  # nearest of the three
    assert pqlf_evidence.bin_of(0, 99, 99, CONFIG) == (4, 0)


def test_the_prior_policy_is_the_perceptrons_class_of_each_pattern():
    prior = policy({})
    for row in STEERING_TABLE:
        ranges = [5.0 if b else 50.0 for b in row.blocked]
        assert prior.decide(ranges, CONFIG) == row.class_id


@pytest.mark.parametrize(
    "decisions",
    [
        {},
        {(4, 4): CORRIDOR, (4, 9): CORRIDOR, (1, 5): CORRIDOR},
        {(5, 6): RIGHT, (3, 0): FRONT, (7, 5): LEFT, (7, 9): RIGHT, (6, 2): CORRIDOR, (2, 9): LEFT_FRONT},
    ],
    ids=["prior", "one-side bins", "multi-sonar bins"],
)
def test_network_answers_as_the_policy_on_every_whole_cm_reading(decisions):
    p = policy(decisions)
    network = pqlf_evidence.to_network(p, pqlf_evidence.table_patterns(), CONFIG, seed=0)
    x = np.array([[*lfr, 0.4, 3.0] for lfr in itertools.product(READINGS, repeat=3)], dtype=np.float64)
    assert np.array_equal(network.predict(x), [p.decide(row, CONFIG) for row in x])
    runs = pqlf_evidence.decision_runs(decisions, CONFIG)
    assert len(network.layers) == 3 and network.layers[1].n_out == 3 + sum(
        len(pqlf_evidence._run_terms(p, low, high, CONFIG)) for p, low, high, _ in runs
    )


def test_adjacent_bands_with_one_class_are_one_run():
    decisions = {(1, 6): CORRIDOR, (1, 7): CORRIDOR, (1, 8): CORRIDOR, (4, 7): CORRIDOR, (4, 9): CORRIDOR, (4, 8): LEFT}
    assert pqlf_evidence.decision_runs(decisions, CONFIG) == [
        (1, 12.0, 18.0, CORRIDOR),
        (4, 14.0, 16.0, CORRIDOR),
        (4, 16.0, 18.0, LEFT),
        (4, 18.0, 20.0, CORRIDOR),
    ]


def _samples(
    bin_: pqlf_evidence.Bin, base: int, better: int, gain: float, noise: float, n: int
) -> list[pqlf_evidence.Sample]:
    rng = np.random.default_rng(1)
    out = []
    for _ in range(n):
        common = rng.normal(-0.5, 0.3)  # the scenario's own luck: shared by every copy
        returns = [common + rng.normal(0.0, noise) for _ in pqlf_evidence.CANDIDATES]
        returns[pqlf_evidence.candidate_index(base)] = common
        returns[pqlf_evidence.candidate_index(better)] = common + gain + rng.normal(0.0, noise)
        out.append(pqlf_evidence.Sample(bin_, base, tuple(returns)))
    return out


def test_a_consistent_paired_gain_overrules_the_prior_and_a_noisy_one_does_not():
    consistent = pqlf_evidence.bin_stats(_samples((4, 6), LEFT, CORRIDOR, 0.05, 0.02, 40), 0, CONFIG)
    assert [s.decision for s in consistent] == [CORRIDOR]
    noisy = pqlf_evidence.bin_stats(_samples((4, 6), LEFT, CORRIDOR, 0.05, 0.5, 40), 0, CONFIG)
    assert [s.decision for s in noisy] == [LEFT]
    few = pqlf_evidence.bin_stats(_samples((4, 6), LEFT, CORRIDOR, 0.05, 0.02, CONFIG.min_samples - 1), 0, CONFIG)
    assert [s.decision for s in few] == [LEFT]


def test_racing_closes_full_bins_and_drops_significantly_worse_candidates():
    samples = _samples((1, 8), RIGHT, CORRIDOR, 0.05, 0.02, CONFIG.bin_cap)
    samples += _samples((4, 8), LEFT, CORRIDOR, 0.05, 0.02, 20)
    for s in samples[-20:]:  # in (4, 8) turning 90° right is clearly worse than the prior's 45°
        returns = list(s.returns)
        returns[pqlf_evidence.candidate_index(6)] = returns[pqlf_evidence.candidate_index(LEFT)] - 0.3
        samples[samples.index(s)] = replace(s, returns=tuple(returns))
    closed, dropped = pqlf_evidence.racing(samples, CONFIG)
    assert closed == {(1, 8)}
    assert pqlf_evidence.candidate_index(6) in dropped[(4, 8)]
    assert (
        pqlf_evidence.candidate_index(CORRIDOR) not in dropped[(4, 8)]
        and pqlf_evidence.candidate_index(LEFT) not in dropped[(4, 8)]
    )


def test_nan_returns_of_dropped_candidates_are_left_out_of_their_statistics():
    samples = _samples((4, 6), LEFT, CORRIDOR, 0.05, 0.02, 30)
    samples = [replace(s, returns=tuple(math.nan if i == 0 else r for i, r in enumerate(s.returns)))
               for s in samples[:10]] + samples[10:]  # fmt: skip
    (stats,) = pqlf_evidence.bin_stats(samples, 0, CONFIG)
    assert stats.n[0] == 20 and stats.n[1] == 30 and math.isfinite(stats.mean[0])


TINY = replace(CONFIG, iterations=2, episodes=4, round_episodes=2, max_steps=200, horizon=40, min_samples=2)


def test_training_is_seeded_and_the_same_for_any_number_of_workers():
    one = pqlf_evidence.train(TINY, 3, pqlf_evidence.table_patterns(), workers=1)
    two = pqlf_evidence.train(TINY, 3, pqlf_evidence.table_patterns(), workers=2)
    assert one.stats == two.stats and one.samples == two.samples > 0
    first = pqlf_evidence.to_network(one.policy, pqlf_evidence.table_patterns(), TINY, 3).to_json()
    assert first == pqlf_evidence.to_network(two.policy, pqlf_evidence.table_patterns(), TINY, 3).to_json()
    assert [r.episode for r in one.history] == list(range(2 * TINY.episodes))


def test_result_files_say_what_was_overruled(tmp_path):
    samples = [
        replace(s, returns=(*s.returns[:-1], math.nan)) for s in _samples((4, 6), LEFT, CORRIDOR, 0.05, 0.02, 40)
    ]
    # the 180° turn never rolled out: no mean, no error (not NaN in JSON)
    stats, runs = pqlf_evidence.decide(samples, 0, CONFIG)
    result = pqlf_evidence.EvidenceResult(policy({(4, 6): CORRIDOR}), stats, [], 40, runs)
    pqlf_evidence.write_result(result, CONFIG, 0, pqlf_evidence.table_patterns(), tmp_path)
    text = (tmp_path / "evidence.md").read_text()
    assert "L blocked, nearest 12–14 cm" in text and "| LEFT | CORRIDOR |" in text
    stored = json.loads((tmp_path / "evidence.json").read_text())
    assert stored["bins"][0]["decision"] == CORRIDOR and stored["samples"] == 40
    assert stored["bins"][0]["mean"][-1] is None and stored["bins"][0]["n"][-1] == 0
    assert stored["runs"] == [{**asdict(runs[0]), "bands": [6, 6]}] and runs[0].decision == CORRIDOR
    assert CLEAR_CLASS not in [d[2] for d in json.loads((tmp_path / "model.json").read_text())["metadata"]["decisions"]]


def test_a_manoeuvre_no_better_than_the_prior_does_not_overrule_it():
    """Overruling needs a lower bound strictly above 0: a manoeuvre whose returns equal the prior's (here the
    90° turn, rolled out first) is a tie, and the prior keeps the bin."""
    samples = [replace(s, returns=(s.returns[pqlf_evidence.candidate_index(LEFT)], *s.returns[1:]))
               for s in _samples((4, 6), LEFT, CORRIDOR, 0.05, 0.5, 40)]  # fmt: skip
    assert [s.decision for s in pqlf_evidence.bin_stats(samples, 0, CONFIG)] == [LEFT]


def test_pooled_statistics_are_those_of_the_bins_samples_together():
    samples = _samples((4, 6), LEFT, CORRIDOR, 0.05, 0.3, 15) + _samples((4, 7), LEFT, CORRIDOR, 0.2, 0.1, 25)
    stats = pqlf_evidence.bin_stats(samples, 0, CONFIG)
    c = pqlf_evidence.candidate_index(CORRIDOR)
    diffs = [s.returns[c] - s.returns[pqlf_evidence.candidate_index(LEFT)] for s in samples]
    n, mean, se = pqlf_evidence.pooled(stats, c)
    assert n == 40 and mean == pytest.approx(np.mean(diffs))
    assert se == pytest.approx(np.std(diffs, ddof=1) / math.sqrt(40))


def _bands(gains: dict[int, float], noise: float, n: int = 30) -> list[pqlf_evidence.Sample]:
    """Bins of the left side where driving on gains exactly ``gain`` on average, ± ``noise`` alternately."""
    out = []
    for band, gain in gains.items():
        for k in range(n):
            returns = [-0.5] * len(pqlf_evidence.CANDIDATES)
            returns[pqlf_evidence.candidate_index(CORRIDOR)] += gain + noise * (-1) ** k
            out.append(pqlf_evidence.Sample((4, band), LEFT, tuple(returns)))
    return out


def test_adjacent_bins_too_noisy_alone_are_decided_together():
    """Each bin: 0.05 ± 0.037 (lower bound −0.024); the three pooled: 0.05 ± 0.021 (+0.008)."""
    samples = _bands({4: 0.05, 5: 0.05, 6: 0.05}, noise=0.2)
    alone = pqlf_evidence.decide(samples, 0, replace(CONFIG, max_run_bands=1))
    assert [s.decision for s in alone[0]] == [LEFT] * 3 and alone[1] == []
    stats, runs = pqlf_evidence.decide(samples, 0, CONFIG)
    assert [s.decision for s in stats] == [CORRIDOR] * 3
    assert [(r.pattern, r.bands, r.decision, r.n) for r in runs] == [(4, (4, 6), CORRIDOR, 90)]


def test_a_losing_bin_splits_a_run_and_an_unsampled_band_ends_it():
    stats, runs = pqlf_evidence.decide(_bands({4: 0.1, 5: -0.2, 6: 0.1}, noise=0.02), 0, CONFIG)
    assert [s.decision for s in stats] == [CORRIDOR, LEFT, CORRIDOR]
    assert [r.bands for r in runs] == [(4, 4), (6, 6)]
    stats, runs = pqlf_evidence.decide(_bands({4: 0.05, 6: 0.05}, noise=0.2), 0, CONFIG)
    assert [s.decision for s in stats] == [LEFT, LEFT] and runs == []  # not one run: band 5 has no evidence
