"""PQLF: the perceptron prior, the fused network, the loss, seeded and resumable training, the CLI."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from controller.mlp import DenseReluNetwork
from controller.policies import PQLF_INPUTS
from controller.steering import classify_many
from training import pqlf
from training.perceptron import PerceptronConfig
from training.perceptron import train as train_perceptron
from training.rl import main as rl_main

TINY = replace(pqlf.PqlfConfig(), episodes=2, max_steps=60, warmup_steps=20)


@pytest.fixture(scope="module")
def perceptron() -> DenseReluNetwork:
    return train_perceptron(replace(PerceptronConfig(), max_epochs=40), seed=0).network


def random_states(n: int, seed: int) -> np.ndarray:
    """Whole-cm ranges (half of them near the threshold), any bearing and distance."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(pqlf.INPUT_LOW, pqlf.INPUT_HIGH, size=(n, 5))
    x[:, :3] = np.where(rng.random((n, 3)) < 0.5, rng.integers(0, 40, (n, 3)), rng.integers(0, 400, (n, 3)))
    return x


def test_prior_is_the_perceptrons_rule_with_a_fixed_margin(perceptron):
    config = replace(TINY, prior_margin=0.25)
    prior = pqlf.prior_params(perceptron, config)
    x = random_states(3000, 1)
    q = np.sort(pqlf.q_values(prior, pqlf.condition(x)), axis=1)
    best = pqlf.q_values(prior, pqlf.condition(x)).argmax(axis=1)
    assert np.array_equal(best, classify_many(x[:, :3]))  # the trained perceptron's patterns are the table's
    assert np.allclose(q[:, -1] - q[:, -2], 0.25)
    for a, b in zip(pqlf.prior_params(None, config), prior, strict=True):  # the table itself as prior
        assert np.array_equal(a, b)


def test_untrained_pqlf_is_the_prior_and_the_export_is_the_sum(perceptron):
    state = pqlf.new_state(TINY, seed=0, perceptron=perceptron)
    x = random_states(500, 2)
    u = pqlf.condition(x)
    assert np.allclose(pqlf.q_values(state.params, u), 0.0)
    state.params[2][:] = np.random.default_rng(3).normal(size=state.params[2].shape)  # as if trained
    net = pqlf.to_network(state.params, state.prior, TINY, seed=0, episodes=0)
    assert tuple(net.input_names) == PQLF_INPUTS and len(net.layers) == 2
    assert np.allclose(net.forward(x), pqlf.total_q(state.params, state.prior, u))


def test_loss_gradient_matches_finite_differences():
    rng = np.random.default_rng(4)
    params = [rng.normal(size=(6, 5)), rng.normal(size=6), rng.normal(size=(8, 6)), rng.normal(size=8)]
    u, actions = rng.uniform(-1, 1, (16, 5)), rng.integers(0, 8, 16)
    targets, prior_taken = rng.normal(size=16), rng.normal(size=16)
    _, grads = pqlf.td_loss_and_grads(params, u, actions, targets, prior_taken, shrink=0.7)
    for k, index in ((0, (2, 3)), (1, (4,)), (2, (5, 1)), (3, (4,))):
        bumped = [p.copy() for p in params]
        bumped[k][index] += 1e-6
        up, _ = pqlf.td_loss_and_grads(bumped, u, actions, targets, prior_taken, shrink=0.7)
        bumped[k][index] -= 2e-6
        down, _ = pqlf.td_loss_and_grads(bumped, u, actions, targets, prior_taken, shrink=0.7)
        assert math.isclose((up - down) / 2e-6, grads[k][index], rel_tol=1e-4, abs_tol=1e-7)


def test_targets_use_the_class_the_controller_executes():
    x = np.array([[300.0, 300.0, 300.0, 0.0, 5.0], [300.0, 10.0, 300.0, 0.0, 5.0], [300.0, 10.0, 300.0, 0.0, 5.0]])
    executed = pqlf.executed_many(x, np.array([6, 0, 6]), 20.0)
    assert executed.tolist() == [0, 1, 6]  # clear: goal seeking; "clear" while blocked: the table; else the policy


def test_resume_matches_uninterrupted(tmp_path, perceptron):
    full = pqlf.train(TINY, seed=1, perceptron=perceptron)
    part = pqlf.train(TINY, seed=1, perceptron=perceptron, until=1)
    pqlf.save_checkpoint(part, TINY, 1, tmp_path / "c.npz")
    state, header = pqlf.load_checkpoint(tmp_path / "c.npz")
    assert header["seed"] == 1
    resumed = pqlf.train(TINY, seed=1, state=state)
    assert full.updates > 0
    for a, b in zip(resumed.params, full.params, strict=True):
        assert np.array_equal(a, b)


def test_cli_writes_a_five_input_q_network(tmp_path, perceptron):
    perceptron.save(tmp_path / "perceptron" / "model.json")
    out = tmp_path / "pqlf"
    args = ["--algo", "pqlf", "--out", str(out), "--episodes", "1", "--max-steps", "40",
            "--perceptron", str(tmp_path / "perceptron")]  # fmt: skip
    assert rl_main(args) == 0
    net = DenseReluNetwork.load(out)
    assert tuple(net.input_names) == PQLF_INPUTS and net.n_outputs == 8 and len(net.layers) == 2
    for name in ("history.csv", "reward.png", "max_q.png", "checkpoint.npz", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    assert rl_main([*args[:5], "2", *args[6:], "--resume"]) == 0
    assert len((out / "history.csv").read_text().splitlines()) == 1 + 2


def test_n_step_returns_bootstrap_with_the_discount_of_the_ticks_covered():
    state = pqlf.new_state(replace(TINY, buffer_size=8), seed=0, perceptron=None)
    obs = [np.full(5, float(k)) for k in range(3)]
    pending = [(obs[0], 1, 1.0), (obs[1], 2, 2.0)]
    pqlf._flush(state, pending, 0.5, obs[2], False, 2)
    buf = state.buffer
    assert pending == [] and state.size == 2
    assert buf["reward"][:2].tolist() == [2.0, 2.0] and buf["discount"][:2].tolist() == [0.25, 0.5]
    assert buf["action"][:2].tolist() == [1, 2] and np.array_equal(buf["next_obs"][1], obs[2])


def test_paired_rollouts_value_each_executable_class_from_the_same_state_without_moving_the_episode(perceptron):
    from training.rl_common import episode_options, make_env

    config = replace(TINY, rollout_horizon=15, buffer_size=64)
    state = pqlf.new_state(config, seed=0, perceptron=perceptron)
    env, twin = make_env(60), make_env(60)
    options = episode_options(1)  # a Regular map: a wall within reach of a sonar soon
    env.reset(seed=5, options=options)
    twin.reset(seed=5, options=options)
    blocked = np.array([[300.0, 10.0, 300.0, 0.0, 5.0]])  # front blocked: six distinct manoeuvres, "clear" = FRONT
    stored = pqlf.paired_rollouts(state, config, env, blocked[0])
    classes = sorted(set(pqlf.executed_many(np.repeat(blocked, 8, axis=0), np.arange(8), 20.0).tolist()))
    assert stored == len(classes) == 7 and state.size == 7
    assert sorted(state.buffer["action"][:7].astype(int).tolist()) == classes
    assert np.all(state.buffer["obs"][:7] == blocked[0])
    assert np.all(state.buffer["discount"][:7] <= 1.0)
    for _ in range(5):  # the episode's own environment did not move: it steps as its untouched twin does
        a, b = env.step(0), twin.step(0)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]


def test_training_with_paired_rollouts_is_seeded_and_resumes_exactly(tmp_path, perceptron):
    config = replace(TINY, rollout_probability=1.0, rollout_horizon=10, max_steps=120)
    full = pqlf.train(config, seed=2, perceptron=perceptron)
    again = pqlf.train(config, seed=2, perceptron=perceptron)
    part = pqlf.train(config, seed=2, perceptron=perceptron, until=1)
    pqlf.save_checkpoint(part, config, 2, tmp_path / "c.npz")
    resumed = pqlf.train(config, seed=2, state=pqlf.load_checkpoint(tmp_path / "c.npz")[0])
    plain = pqlf.train(replace(config, rollout_probability=0.0), seed=2, perceptron=perceptron)
    assert full.size > plain.size  # the rollouts added transitions
    for a, b, c in zip(full.params, again.params, resumed.params, strict=True):
        assert np.array_equal(a, b) and np.array_equal(a, c)


def test_cli_passes_rollout_flags_to_pqlf_and_refuses_them_for_the_paper_recipe(tmp_path):
    from training.rl import paper_config, parse_args, pqlf_config

    flags = ["--out", str(tmp_path), "--rollout-probability", "0.25", "--rollout-horizon", "150"]
    flags += ["--rollout-hold", "20"]
    config = pqlf_config(parse_args(["--algo", "pqlf", *flags]))
    assert (config.rollout_probability, config.rollout_horizon, config.rollout_hold) == (0.25, 150, 20)
    with pytest.raises(SystemExit, match="--rollout-probability"):
        paper_config(parse_args(["--algo", "pqlf-paper", *flags]))
