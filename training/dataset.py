"""The paper's Algorithm 2 dataset: three sonar ranges and the table's class.

Each sonar is uniform in [0, 100) cm. The sonars report whole centimetres
(MaxBotix ASCII, uint16 cm on every link), so by default each sample is
quantised to the sensor's 1 cm resolution, exactly what the controller will
see; ``resolution_cm=0`` keeps continuous values. The split is stratified by
class so that the rare class 7 (all three blocked, ~0.8 %) is represented in
both parts in proportion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller.steering import DEFAULT_THRESHOLD_CM, NUM_CLASSES, blocked_probabilities, classify_many

SENSOR_NAMES = ("left_cm", "front_cm", "right_cm")


@dataclass(frozen=True)
class DatasetConfig:
    """How the dataset is drawn (Algorithm 2)."""

    n_samples: int = 10_000
    """Distance samples (paper: 10,000)."""
    low_cm: float = 0.0
    high_cm: float = 100.0
    """Each sonar is uniform in [low_cm, high_cm)."""
    resolution_cm: float = 1.0
    """Sensor resolution: samples are floored to a multiple of this; 0 keeps them continuous."""
    threshold_cm: float = DEFAULT_THRESHOLD_CM
    test_fraction: float = 0.25
    """Held-out share (paper: 75 % train / 25 % test)."""


@dataclass(frozen=True)
class Dataset:
    x_train: NDArray[np.float64]
    y_train: NDArray[np.int64]
    x_test: NDArray[np.float64]
    y_test: NDArray[np.int64]

    @property
    def x_all(self) -> NDArray[np.float64]:
        return np.concatenate([self.x_train, self.x_test])

    @property
    def y_all(self) -> NDArray[np.int64]:
        return np.concatenate([self.y_train, self.y_test])


def draw_ranges(config: DatasetConfig, rng: np.random.Generator) -> NDArray[np.float64]:
    """``n_samples`` readings of (left, front, right) in cm."""
    x = rng.uniform(config.low_cm, config.high_cm, size=(config.n_samples, 3))
    if config.resolution_cm > 0:
        x = np.floor(x / config.resolution_cm) * config.resolution_cm
    return x


def stratified_split(
    labels: NDArray[np.int64], test_fraction: float, rng: np.random.Generator
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Train and test indices, each class split in the same proportion."""
    if not 0.0 < test_fraction < 1.0:
        raise ValueError(f"test fraction must be in (0, 1), got {test_fraction}")
    train_parts, test_parts = [], []
    for class_id in range(NUM_CLASSES):
        members = rng.permutation(np.flatnonzero(labels == class_id))
        n_test = round(len(members) * test_fraction)
        test_parts.append(members[:n_test])
        train_parts.append(members[n_test:])
    train = rng.permutation(np.concatenate(train_parts))
    test = rng.permutation(np.concatenate(test_parts))
    return train.astype(np.int64), test.astype(np.int64)


def make_dataset(config: DatasetConfig, seed: int) -> Dataset:
    """Draw, label with the table, split; the same seed gives the same arrays."""
    rng = np.random.default_rng(seed)
    x = draw_ranges(config, rng)
    y = classify_many(x, config.threshold_cm)
    train, test = stratified_split(y, config.test_fraction, rng)
    return Dataset(x[train], y[train], x[test], y[test])


def analytic_class_probabilities(config: DatasetConfig) -> NDArray[np.float64]:
    """Class probabilities implied by independent uniform sonars."""
    span = config.high_cm - config.low_cm
    blocked_span = min(max(config.threshold_cm - config.low_cm, 0.0), span)
    if config.resolution_cm > 0:
        # Floored values: x < threshold exactly when the draw falls below ceil(threshold/res)*res.
        edge = np.ceil(config.threshold_cm / config.resolution_cm) * config.resolution_cm
        blocked_span = min(max(edge - config.low_cm, 0.0), span)
    return blocked_probabilities(blocked_span / span)
