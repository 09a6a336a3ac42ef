"""Export's reading of the labelled dataset a training run leaves beside its model (``dataset.csv``).

The format, its one writer and its one reader live in :mod:`controller.artifacts`; here a file
that does not fit becomes an :class:`~controller.errors.ExportError`, as every export failure is.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from controller.artifacts import DATASET_FILENAME, LabelledSplit
from controller.artifacts import read_dataset_csv as _read_dataset_csv
from controller.errors import ExportError, ModelError

__all__ = ["DATASET_FILENAME", "LabelledSplit", "read_dataset_csv"]


def read_dataset_csv(path: Path, input_names: Sequence[str]) -> LabelledSplit:
    """Read ``dataset.csv``; raises :class:`ExportError` when it is missing or does not fit the model."""
    try:
        return _read_dataset_csv(path, input_names)
    except ModelError as error:
        raise ExportError(str(error)) from error
