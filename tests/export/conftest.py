"""Shared fixtures: one fully trained default perceptron, exported and built once per session.

Training the paper's default (seed 0, up to 1000 epochs with early stopping) takes ~10-30 s;
everything else reuses it. The dataset file the export reads is written here from the same
training run (``training`` does not write it yet).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from controller.artifacts import format_dataset_csv
from controller.fixed_point import FixedPointModel
from controller.mlp import DenseReluNetwork
from export.build import boundary_vectors, build_all
from export.dataset_file import DATASET_FILENAME, LabelledSplit, read_dataset_csv
from export.pipeline import ExportResult, export_model

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def train_into(model_dir: Path, seed: int, **overrides: object) -> DenseReluNetwork:
    """Train the perceptron (training's own code) and leave model.json + dataset.csv in ``model_dir``."""
    from dataclasses import replace

    from training.perceptron import PerceptronConfig, train

    config = replace(PerceptronConfig(), **overrides)
    result = train(config, seed)
    result.network.save(model_dir / "model.json")
    data = result.dataset
    text = format_dataset_csv(result.network.input_names, data.x_train, data.y_train, data.x_test, data.y_test)
    (model_dir / DATASET_FILENAME).write_text(text, encoding="utf-8")
    return result.network


@dataclass(frozen=True)
class DefaultExport:
    network: DenseReluNetwork
    data: LabelledSplit
    artifacts: Path
    firmware: Path
    result: ExportResult
    fixed: FixedPointModel
    vectors: list[list[int]]
    """The boundary set (512) followed by all 10,000 dataset samples."""

    @property
    def manifest(self) -> dict[str, object]:
        return self.result.manifest


@pytest.fixture(scope="session")
def default_export(tmp_path_factory: pytest.TempPathFactory) -> DefaultExport:
    root = tmp_path_factory.mktemp("default")
    artifacts = root / "artifacts"
    model_dir = artifacts / "perceptron"
    model_dir.mkdir(parents=True)
    network = train_into(model_dir, seed=0)
    result = export_model(model_dir, artifacts)
    data = read_dataset_csv(model_dir / DATASET_FILENAME, list(network.input_names))
    dataset_rows = [[int(v) for v in row] for row in data.x_all.astype(np.int64).tolist()]
    vectors = boundary_vectors(3) + dataset_rows
    firmware = root / "firmware"
    build_all(artifacts, firmware, vectors, verify=False)
    return DefaultExport(network, data, artifacts, firmware, result, FixedPointModel.load(artifacts), vectors)
