"""The Algorithm 2 dataset: size, range, labels from the table, frequencies against the analytic ones."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from controller.steering import NUM_CLASSES, classify_many
from training.dataset import DatasetConfig, analytic_class_probabilities, make_dataset


@pytest.fixture(scope="module")
def data():
    return make_dataset(DatasetConfig(), seed=11)


def test_size_split_and_range(data):
    assert len(data.y_train) == 7500
    assert len(data.y_test) == 2500
    x = data.x_all
    assert x.shape == (10_000, 3)
    assert x.min() >= 0.0
    assert x.max() < 100.0
    assert np.all(x == np.floor(x))  # whole centimetres, like the sonar


def test_labels_come_from_the_table(data):
    assert np.array_equal(data.y_all, classify_many(data.x_all))


def test_split_is_stratified(data):
    train = np.bincount(data.y_train, minlength=NUM_CLASSES) / len(data.y_train)
    test = np.bincount(data.y_test, minlength=NUM_CLASSES) / len(data.y_test)
    assert np.all(np.abs(train - test) < 0.002)
    assert np.bincount(data.y_test, minlength=NUM_CLASSES)[7] > 0


@pytest.mark.parametrize("resolution", [1.0, 0.0])
def test_label_frequencies_match_analytic_probabilities(resolution):
    config = DatasetConfig(resolution_cm=resolution)
    expected = analytic_class_probabilities(config)
    assert expected[0] == pytest.approx(0.512)
    counts = np.bincount(make_dataset(config, seed=5).y_all, minlength=NUM_CLASSES)
    chi2 = stats.chisquare(counts, expected * counts.sum())
    assert chi2.pvalue > 1e-3, (counts, expected * counts.sum())


def test_frequency_check_detects_a_wrong_threshold():
    """The chi-square check above is not vacuous: a 25 cm threshold is rejected."""
    counts = np.bincount(make_dataset(DatasetConfig(threshold_cm=25.0), seed=5).y_all, minlength=NUM_CLASSES)
    expected = analytic_class_probabilities(DatasetConfig())
    assert stats.chisquare(counts, expected * counts.sum()).pvalue < 1e-6


def test_same_seed_same_data_other_seed_other_data():
    a, b, c = (make_dataset(DatasetConfig(), seed=s) for s in (1, 1, 2))
    assert np.array_equal(a.x_train, b.x_train) and np.array_equal(a.y_test, b.y_test)
    assert not np.array_equal(a.x_train, c.x_train)


def test_continuous_samples_when_resolution_is_zero():
    x = make_dataset(DatasetConfig(resolution_cm=0.0), seed=1).x_all
    assert np.any(x != np.floor(x))
