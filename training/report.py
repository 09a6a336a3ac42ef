"""Files a training run leaves behind: history CSV, the accuracy plot (paper Fig. 7), confusion matrix."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from controller.artifacts import format_dataset_csv
from controller.files import write_bytes_atomic, write_text_atomic
from controller.steering import STEERING_TABLE
from training.dataset import SENSOR_NAMES, Dataset
from training.perceptron import EpochRecord


def history_csv(history: Sequence[EpochRecord]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["epoch", "train_loss", "train_accuracy", "validation_loss", "test_accuracy"])
    for r in history:
        writer.writerow(
            [
                r.epoch,
                f"{r.train_loss:.6f}",
                f"{r.train_accuracy:.6f}",
                f"{r.validation_loss:.6f}",
                f"{r.test_accuracy:.6f}",
            ]
        )
    return out.getvalue()


def confusion_csv(matrix: NDArray[np.int64]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["true \\ predicted", *(row.name for row in STEERING_TABLE)])
    for row, counts in zip(STEERING_TABLE, matrix, strict=True):
        writer.writerow([row.name, *counts.tolist()])
    return out.getvalue()


def plot_accuracy(history: Sequence[EpochRecord], path: Path, title: str = "Perceptron accuracy per epoch") -> None:
    """Train and test accuracy against epochs, the paper's Fig. 7, as a PNG (no timestamp in it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    epochs = [r.epoch for r in history]
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    ax.plot(epochs, [100 * r.train_accuracy for r in history], label="train (fit part)")
    ax.plot(epochs, [100 * r.test_accuracy for r in history], label="test (held out)")
    ax.set_xlabel("epoch")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # epochs are whole: no 2.5 ticks
    ax.set_ylabel("accuracy (%)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata={"Software": None})
    plt.close(fig)
    write_bytes_atomic(path, buffer.getvalue())


def write_history(history: Sequence[EpochRecord], path: Path) -> None:
    write_text_atomic(path, history_csv(history))


def dataset_csv(data: Dataset) -> str:
    """The labelled split as ``dataset.csv`` (the format of ``controller.artifacts``, which export reads)."""
    return format_dataset_csv(SENSOR_NAMES, data.x_train, data.y_train, data.x_test, data.y_test)
