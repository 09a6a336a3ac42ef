"""Same training seed → byte-identical artefacts; another seed → different ones."""

from __future__ import annotations

import pytest

from export.pipeline import export_model

from .conftest import train_into

QUICK = {"max_epochs": 15, "patience": 0}


def _export(root, seed):
    model_dir = root / "artifacts" / "perceptron"
    model_dir.mkdir(parents=True)
    train_into(model_dir, seed, **QUICK)
    export_model(model_dir, root / "artifacts")
    return {
        p.relative_to(root).as_posix(): p.read_bytes() for p in sorted((root / "artifacts").rglob("*")) if p.is_file()
    }


@pytest.mark.slow
def test_same_seed_gives_byte_identical_artifacts(tmp_path):
    first = _export(tmp_path / "a", seed=7)
    second = _export(tmp_path / "b", seed=7)
    assert "artifacts/manifest.json" in first and "artifacts/pqlf_model.h" in first
    assert len(first) == 8  # model.json, dataset.csv, 5 exported files, manifest
    assert first.keys() == second.keys()
    for name in first:
        assert first[name] == second[name], name
    other = _export(tmp_path / "c", seed=8)
    for name in (
        "artifacts/perceptron/model.json",
        "artifacts/pqlf_model.h",
        "artifacts/model.onnx",
        "artifacts/fixed_point.json",
        "artifacts/manifest.json",
    ):
        assert other[name] != first[name], name
