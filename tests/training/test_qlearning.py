"""Tabular Q-learning: state buckets, seeded and resumable training, the CLI's files."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from training.qlearning import N_STATES, QLearningConfig, QTable, load_checkpoint, save_checkpoint, state_index, train
from training.rl import main as rl_main

TINY = replace(QLearningConfig(), episodes=3, max_steps=60)


def test_state_index_buckets_ranges_and_bearing():
    assert state_index([10, 10, 10, 0.0, 5.0]) == 0
    assert state_index([100, 100, 100, 0.0, 5.0]) == (26 * 8)
    assert state_index([100, 100, 100, math.pi / 2, 5.0]) == 26 * 8 + 2
    assert state_index([100, 100, 100, -math.pi / 2, 5.0]) == 26 * 8 + 6
    assert max(state_index([r, r, r, b, 1.0]) for r in (0, 30, 90) for b in np.linspace(-3.14, 3.14, 9)) < N_STATES


def test_same_seed_same_table_and_resume_matches_uninterrupted(tmp_path):
    full = train(TINY, seed=3)
    assert np.array_equal(full.table.q, train(TINY, seed=3).table.q)
    part = train(TINY, seed=3, until=2)
    save_checkpoint(part, TINY, 3, tmp_path / "c.json")
    state, _ = load_checkpoint(tmp_path / "c.json")
    resumed = train(TINY, seed=3, state=state)
    assert np.array_equal(resumed.table.q, full.table.q)
    assert np.allclose([r.reward for r in resumed.history], [r.reward for r in full.history], atol=1e-6)


def test_cli_writes_table_curves_and_checkpoint(tmp_path):
    out = tmp_path / "ql"
    assert rl_main(["--algo", "ql", "--out", str(out), "--episodes", "2", "--max-steps", "40"]) == 0
    for name in ("qtable.json", "history.csv", "reward.png", "max_q.png", "summary.json", "checkpoint.json"):
        assert (out / name).stat().st_size > 0, name
    assert QTable.load(out / "qtable.json").q.shape == (N_STATES, 8)
    assert rl_main(["--algo", "ql", "--out", str(out), "--episodes", "3", "--max-steps", "40", "--resume"]) == 0
    assert len((out / "history.csv").read_text().splitlines()) == 1 + 3
