"""Perceptron training: determinism of the model file, the CLI's outputs, and the accuracy targets."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from controller.domain import domain_points
from controller.mlp import DenseReluNetwork
from controller.steering import NUM_CLASSES, classify_many
from training.cli import main as training_main
from training.perceptron import DomainRepairConfig, PerceptronConfig, confusion_matrix, train

NO_REPAIR = DomainRepairConfig(max_rounds=0)
QUICK = replace(PerceptronConfig(), max_epochs=15, patience=0, repair=NO_REPAIR)


@pytest.mark.slow
def test_same_seed_gives_byte_identical_model_file(tmp_path):
    for name in ("a", "b"):
        assert (
            training_main(
                ["--out", str(tmp_path / name), "--seed", "7", "--epochs", "15", "--no-plot", "--repair-rounds", "0"]
            )
            == 0
        )
    first = (tmp_path / "a" / "model.json").read_bytes()
    assert first == (tmp_path / "b" / "model.json").read_bytes()
    assert (tmp_path / "a" / "history.csv").read_bytes() == (tmp_path / "b" / "history.csv").read_bytes()


@pytest.mark.slow
def test_other_seed_gives_other_model():
    a = train(QUICK, seed=1).network
    b = train(QUICK, seed=2).network
    assert not np.array_equal(a.layers[0].weight, b.layers[0].weight)


def test_cli_writes_model_history_plot_confusion_and_summary(tmp_path, capsys):
    out, summary_file = tmp_path / "model", tmp_path / "summary.json"
    assert (
        training_main(
            ["--out", str(out), "--json", str(summary_file), "--epochs", "3", "--patience", "0", "--repair-rounds", "0"]
        )
        == 0
    )
    for name in ("model.json", "history.csv", "accuracy.png", "confusion.csv", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads(summary_file.read_text())
    for key in (
        "test_accuracy",
        "train_accuracy",
        "per_class_accuracy",
        "epochs",
        "seed",
        "n_train",
        "n_test",
        "seconds",
        "stopped_early",
        "config",
        "domain",
    ):
        assert key in summary, key
    assert summary["domain"]["n_points"] == 101**3 and summary["domain"]["repair_rounds"] == 0
    assert summary["epochs"] == 3
    assert summary["n_train"] + summary["n_test"] == 10_000
    assert summary["config"]["learning_rate"] == 0.01 and summary["config"]["batch_size"] == 64
    assert len((out / "history.csv").read_text().splitlines()) == 1 + 3
    assert (out / "accuracy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "test accuracy" in capsys.readouterr().out
    model = DenseReluNetwork.load(out)
    assert model.n_inputs == 3 and model.n_outputs == NUM_CLASSES


def test_model_clamps_inputs_to_the_trained_range():
    network = train(QUICK, seed=3).network
    far = network.forward([[100.0, 100.0, 100.0]])
    assert np.array_equal(network.forward([[400.0, 65535.0, 1e9]]), far)
    assert np.array_equal(network.forward([[-5.0, 0.0, 0.0]]), network.forward([[0.0, 0.0, 0.0]]))


def test_paper_defaults_are_visible_in_the_config():
    config = PerceptronConfig()
    assert (config.learning_rate, config.batch_size, config.max_epochs) == (0.01, 64, 1000)
    assert config.dataset.n_samples == 10_000 and config.dataset.test_fraction == 0.25


def test_confusion_matrix_rows_are_true_classes():
    matrix = confusion_matrix(np.array([1, 1, 2]), np.array([1, 2, 2]))
    assert matrix[1, 1] == 1 and matrix[2, 1] == 1 and matrix[2, 2] == 1 and matrix.sum() == 3


@pytest.mark.slow
def test_full_training_meets_the_accuracy_targets():
    """The default configuration (paper's hyperparameters): ≥ 99.5 % overall and ≥ 95 % on every class."""
    result = train(PerceptronConfig(), seed=0)
    summary = result.summary(PerceptronConfig(), 0)
    assert summary["test_accuracy"] >= 0.995, summary
    assert min(v for v in summary["per_class_accuracy"].values() if v is not None) >= 0.95, summary


def test_dataset_file_is_what_export_reads(tmp_path):
    """training writes dataset.csv (it may not import export/); export reads back exactly the split."""
    from export.dataset_file import read_dataset_csv
    from training.dataset import SENSOR_NAMES, DatasetConfig, make_dataset
    from training.report import dataset_csv

    data = make_dataset(DatasetConfig(n_samples=200), seed=4)
    (tmp_path / "dataset.csv").write_text(dataset_csv(data), encoding="utf-8")
    back = read_dataset_csv(tmp_path / "dataset.csv", list(SENSOR_NAMES))
    for ours, theirs in ((data.x_train, back.x_train), (data.y_train, back.y_train), (data.x_test, back.x_test)):
        assert np.array_equal(ours, theirs)
    assert np.array_equal(data.y_test, back.y_test)


def _domain_predictions(network):
    points = domain_points([0, 0, 0], [100, 100, 100])
    return network.predict(points.astype(np.float64)), classify_many(points.astype(np.float64))


@pytest.mark.slow
def test_repair_makes_a_briefly_trained_network_exact_on_every_clamped_input():
    """15 epochs leave thousands of whole-cm inputs wrong; the repair step fixes every one (checked here afresh)."""
    unrepaired = train(QUICK, seed=5)
    got, table = _domain_predictions(unrepaired.network)
    assert np.sum(got != table) == unrepaired.domain.disagreements > 0
    assert unrepaired.domain.repair_rounds == 0 and unrepaired.domain.agreement < 1.0

    repaired = train(replace(QUICK, repair=DomainRepairConfig()), seed=5)
    got, table = _domain_predictions(repaired.network)
    assert np.array_equal(got, table)
    report = repaired.domain
    assert report.agreement == 1.0 and report.disagreements == 0 and report.below_margin == 0
    assert report.min_margin >= report.margin and 1 <= report.repair_rounds <= DomainRepairConfig().max_rounds
    assert report.rounds[0].disagreements == unrepaired.domain.disagreements  # same start, same seed
    assert np.array_equal(repaired.dataset.x_train, unrepaired.dataset.x_train)  # the Algorithm 2 data is untouched
