"""PQLF: the perceptron prior, seeded and resumable training, a model the export path takes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from controller.mlp import DenseReluNetwork
from controller.policies import PQLF_INPUTS
from controller.steering import classify_many
from training import pqlf
from training.rl import main as rl_main

TINY = replace(pqlf.PqlfConfig(), episodes=2, max_steps=60, warmup_steps=20, prior_samples=3000, prior_epochs=20)


def test_prior_makes_the_greedy_policy_the_tables():
    state = pqlf.new_state(TINY, seed=0, perceptron=None)
    rng = np.random.default_rng(5)
    x = rng.uniform(pqlf.INPUT_LOW, pqlf.INPUT_HIGH, size=(2000, 5))
    x[:1000, :3] = rng.uniform(0, 60, size=(1000, 3))
    greedy = pqlf.q_values(state.params, pqlf.condition(x)).argmax(axis=1)
    agreement = np.mean(greedy == classify_many(x[:, :3]))
    assert agreement > 0.8, agreement


def test_resume_matches_uninterrupted(tmp_path):
    full = pqlf.train(TINY, seed=1)
    part = pqlf.train(TINY, seed=1, until=1)
    pqlf.save_checkpoint(part, TINY, 1, tmp_path / "c.npz")
    state, header = pqlf.load_checkpoint(tmp_path / "c.npz")
    assert header["seed"] == 1
    resumed = pqlf.train(TINY, seed=1, state=state)
    for a, b in zip(resumed.params, full.params, strict=True):
        assert np.array_equal(a, b)


def test_cli_writes_a_five_input_q_network(tmp_path):
    out = tmp_path / "pqlf"
    args = ["--algo", "pqlf", "--out", str(out), "--episodes", "1", "--max-steps", "40", "--perceptron", "table"]
    assert rl_main(args) == 0
    net = DenseReluNetwork.load(out)
    assert tuple(net.input_names) == PQLF_INPUTS and net.n_outputs == 8 and len(net.layers) == 2
    for name in ("history.csv", "reward.png", "max_q.png", "checkpoint.npz", "summary.json"):
        assert (out / name).stat().st_size > 0, name
