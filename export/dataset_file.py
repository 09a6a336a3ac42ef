"""The labelled dataset a training run leaves beside its model: ``dataset.csv``.

Format (UTF-8, LF, one header line)::

    split,<input name 1>,…,<input name n>,label
    train,12,55,3,4
    test,80,7,91,1

``split`` is ``train`` or ``test`` (rows in dataset order); inputs are numbers in the model's
input units; ``label`` is the class id. Export calibrates on the ``train`` rows and measures
accuracy on the ``test`` rows. ``export`` reads this file only; ``training`` writes it.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from controller.errors import ExportError

DATASET_FILENAME: Final = "dataset.csv"


@dataclass(frozen=True)
class LabelledSplit:
    """Train and test inputs (float, raw units) and labels."""

    x_train: NDArray[np.float64]
    y_train: NDArray[np.int64]
    x_test: NDArray[np.float64]
    y_test: NDArray[np.int64]

    @property
    def x_all(self) -> NDArray[np.float64]:
        return np.concatenate([self.x_train, self.x_test])


def format_dataset_csv(
    input_names: list[str],
    x_train: NDArray[np.float64],
    y_train: NDArray[np.int64],
    x_test: NDArray[np.float64],
    y_test: NDArray[np.int64],
) -> str:
    """The CSV text for a split (whole numbers are written without a decimal point)."""

    def number(value: float) -> str:
        return str(int(value)) if float(value).is_integer() else repr(float(value))

    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["split", *input_names, "label"])
    for split, xs, ys in (("train", x_train, y_train), ("test", x_test, y_test)):
        for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
            writer.writerow([split, *(number(v) for v in x), int(y)])
    return out.getvalue()


def read_dataset_csv(path: Path, input_names: list[str]) -> LabelledSplit:
    """Read ``dataset.csv``; raises :class:`ExportError` when it is missing or does not fit the model."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:  # a binary file is as unreadable as a missing one
        raise ExportError(f"cannot read dataset {path}: {error}") from error
    rows = list(csv.reader(io.StringIO(text)))
    expected = ["split", *input_names, "label"]
    if not rows or rows[0] != expected:
        raise ExportError(f"{path}: header must be {','.join(expected)}")
    parts: dict[str, tuple[list[list[float]], list[int]]] = {"train": ([], []), "test": ([], [])}
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(expected) or row[0] not in parts:
            raise ExportError(f"{path}:{number}: expected {len(expected)} fields starting with train or test")
        try:
            parts[row[0]][0].append([float(v) for v in row[1:-1]])
            parts[row[0]][1].append(int(row[-1]))
        except ValueError as error:
            raise ExportError(f"{path}:{number}: {error}") from error
    n_in = len(input_names)

    def arrays(name: str) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        xs, ys = parts[name]
        return np.array(xs, dtype=np.float64).reshape(-1, n_in), np.array(ys, dtype=np.int64)

    x_train, y_train = arrays("train")
    x_test, y_test = arrays("test")
    if len(y_test) == 0:
        raise ExportError(f"{path}: no test rows")
    return LabelledSplit(x_train, y_train, x_test, y_test)
