"""The paper's PQLF recipe: the perceptron's hidden layer as the start, one-step TD targets, seeded runs, the CLI."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controller.mlp import DenseReluNetwork
from controller.policies import PQLF_INPUTS
from export.pipeline import export_model
from training import pqlf, pqlf_paper, qlearning
from training.perceptron import PerceptronConfig
from training.perceptron import train as train_perceptron
from training.pqlf import INPUT_HIGH, INPUT_LOW, condition, q_values
from training.rl import main as rl_main
from training.rl_common import TRAIN_SCENARIO_SEED0, episode_options

TINY = replace(pqlf_paper.PaperPqlfConfig(), episodes=2, max_steps=60, warmup_steps=20, target_sync=10)


@pytest.fixture(scope="module")
def perceptron() -> DenseReluNetwork:
    return train_perceptron(replace(PerceptronConfig(), max_epochs=40), seed=0).network


@pytest.fixture(scope="module")
def perceptron_dir(tmp_path_factory: pytest.TempPathFactory, perceptron: DenseReluNetwork) -> str:
    folder = tmp_path_factory.mktemp("perceptron")
    perceptron.save(folder / "model.json")
    return str(folder)


def test_the_paper_values_are_the_defaults():
    c = pqlf_paper.PaperPqlfConfig()
    assert (c.learning_rate, c.gamma, c.epsilon, c.batch_size, c.episodes, c.optimizer) == (
        0.01, 0.9, 0.01, 64, 1000, "sgd")  # fmt: skip


def test_hidden_layer_starts_as_the_perceptrons(perceptron):
    w1, b1, w2, b2 = pqlf_paper.initial_params(perceptron, TINY)
    hidden, output = perceptron.layers
    assert np.array_equal(w1[:, :3], hidden.weight) and np.array_equal(b1, hidden.bias)
    assert np.array_equal(w1[:, 3:], np.zeros((hidden.n_out, 2)))  # the goal inputs start unused
    scale = w2 / output.weight
    assert np.allclose(scale, scale.flat[0]) and scale.flat[0] > 0  # a positive scale keeps the perceptron's argmax
    x = np.random.default_rng(1).uniform(INPUT_LOW, INPUT_HIGH, size=(2000, 5))
    q = q_values([w1, b1, w2, b2], condition(x))
    assert np.array_equal(q.argmax(axis=1), perceptron.predict(x[:, :3]))
    assert np.abs(q).max() <= TINY.initial_q_scale * 1.001


def test_a_perceptron_on_another_range_is_refused(perceptron):
    other = DenseReluNetwork(perceptron.input_low, perceptron.input_high * 2, perceptron.layers)
    with pytest.raises(ValueError, match="range box"):
        pqlf_paper.initial_params(other, TINY)


def test_targets_are_one_step_with_the_max_over_all_answers():
    rng = np.random.default_rng(2)
    target = [rng.normal(size=(4, 5)), rng.normal(size=4), rng.normal(size=(8, 4)), rng.normal(size=8)]
    next_obs = rng.uniform(INPUT_LOW, INPUT_HIGH, size=(3, 5))
    reward, done = np.array([0.5, -1.0, 0.1]), np.array([0.0, 1.0, 0.0])
    y = pqlf_paper.td_targets(target, reward, next_obs, done, 0.9)
    best = q_values(target, condition(next_obs)).max(axis=1)
    assert np.allclose(y, [0.5 + 0.9 * best[0], -1.0, 0.1 + 0.9 * best[2]])


def test_episodes_use_development_scenario_seeds_only():
    assert all(episode_options(k, TINY.configuration)["scenario_seed"] >= 10_000 for k in range(20))
    assert episode_options(5, "regular100") == {"map_type": "regular", "n_obstacles": 100,
                                                "scenario_seed": TRAIN_SCENARIO_SEED0 + 5}  # fmt: skip
    with pytest.raises(ValueError, match="unknown configuration"):
        episode_options(0, "maze7")


def test_every_recipe_trains_on_one_configuration_when_asked(perceptron):
    """Fig. 5 and Table 12 train on Regular100 alone: Q-learning and both PQLF recipes honour it."""
    ql = qlearning.train(replace(qlearning.QLearningConfig(), episodes=3, max_steps=20, configuration="free50"), 0)
    tuned = pqlf.train(replace(pqlf.PqlfConfig(), episodes=3, max_steps=20, configuration="free50"), 0, perceptron)
    paper = pqlf_paper.train(replace(TINY, episodes=3, max_steps=20, configuration="free50"), 0, perceptron)
    for state in (ql, tuned, paper):
        assert [r.scenario.split("-")[0] for r in state.history] == ["free50"] * 3, state.history


def test_training_learns_and_resumes_exactly(tmp_path, perceptron):
    full = pqlf_paper.train(TINY, seed=1, perceptron=perceptron)
    start = pqlf_paper.initial_params(perceptron, TINY)
    assert full.updates > 0 and not np.array_equal(full.params[2], start[2])
    part = pqlf_paper.train(TINY, seed=1, perceptron=perceptron, until=1)
    pqlf_paper.save_checkpoint(part, TINY, 1, tmp_path / "c.npz")
    state, config, header = pqlf_paper.load_checkpoint(tmp_path / "c.npz")
    assert header["seed"] == 1 and config == TINY
    resumed = pqlf_paper.train(config, seed=1, state=state)
    for a, b in zip(resumed.params, full.params, strict=True):
        assert np.array_equal(a, b)


def test_cli_is_seeded_byte_for_byte_and_exportable(tmp_path, perceptron_dir):
    args = ["--algo", "pqlf-paper", "--episodes", "2", "--max-steps", "60", "--perceptron", perceptron_dir,
            "--no-plot"]  # fmt: skip
    models = []
    for run in ("a", "b", "c"):
        seed = "7" if run != "c" else "8"
        assert rl_main([*args, "--out", str(tmp_path / run), "--seed", seed]) == 0
        models.append((tmp_path / run / "model.json").read_bytes())
    assert models[0] == models[1] and models[0] != models[2]
    net = DenseReluNetwork.load(tmp_path / "a")
    assert tuple(net.input_names) == PQLF_INPUTS and net.metadata["variant"] == "paper"
    assert export_model(tmp_path / "a", tmp_path / "artefacts").manifest


def test_cli_refuses_tuned_only_flags(tmp_path, perceptron_dir):
    with pytest.raises(SystemExit, match="n-step"):
        rl_main(["--algo", "pqlf-paper", "--out", str(tmp_path), "--perceptron", perceptron_dir, "--n-step", "5"])


def test_a_diverging_run_keeps_its_last_sane_parameters(perceptron):
    """Plain gradient descent at a huge step diverges: the step is refused, the network stays exportable."""
    state = pqlf_paper.train(replace(TINY, learning_rate=1e6), seed=0, perceptron=perceptron)
    assert state.updates > 0
    assert all(np.all(np.abs(p) <= pqlf_paper.DIVERGED) for p in state.params)
    pqlf_paper.to_network(state.params, TINY, 0, state.episodes_done)  # finite: a valid model
