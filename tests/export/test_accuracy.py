"""The fully trained default model: fixed-point accuracy and float/fixed agreement on the test split."""

from __future__ import annotations

import numpy as np


def test_fixed_point_accuracy_and_agreement(default_export):
    data = default_export.data
    fixed = default_export.fixed
    fixed_pred = np.array([fixed.predict([int(v) for v in row]) for row in data.x_test])
    float_pred = default_export.network.predict(data.x_test)
    agreement = float(np.mean(fixed_pred == float_pred))
    fixed_accuracy = float(np.mean(fixed_pred == data.y_test))
    assert agreement >= 0.999
    assert fixed_accuracy >= 0.995
    accuracy = default_export.manifest["accuracy"]
    assert accuracy["n_test"] == 2500
    assert accuracy["float_fixed_agreement"] == agreement
    assert accuracy["fixed_test_accuracy"] == fixed_accuracy
    assert accuracy["float_test_accuracy"] == float(np.mean(float_pred == data.y_test))


def test_manifest_lists_every_artefact_with_its_sha256(default_export):
    import hashlib

    manifest = default_export.manifest
    listed = {entry["path"]: entry for entry in manifest["artefacts"]}
    assert set(listed) == {
        "perceptron/model.json",
        "perceptron/dataset.csv",
        "model.onnx",
        "fixed_point.json",
        "pqlf_model.h",
        "pqlf_infer.h",
        "pqlf_infer.c",
    }
    for path, entry in listed.items():
        data = (default_export.artifacts / path).read_bytes()
        assert entry["sha256"] == hashlib.sha256(data).hexdigest()
        assert entry["bytes"] == len(data) and entry["role"]
    assert manifest["model"]["sha256"] == listed["perceptron/model.json"]["sha256"]
    assert manifest["training"]["seed"] == 0
    assert manifest["training"]["config"]["learning_rate"] == 0.01
    assert manifest["fixed_point"]["number_format"]["rounding"] == "half-up"
    assert manifest["fixed_point"]["calibration"] == "training set"
