"""The exhaustive check of the finite input domain: it finds a planted disagreement; the shipped network passes."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from controller.domain import domain_points
from controller.errors import ExportError
from controller.mlp import DenseLayer, DenseReluNetwork
from controller.steering import classify_many
from export.build import build_host_runner
from export.cli import main
from export.dataset_file import DATASET_FILENAME
from export.domain_check import ALLOW_FLAG, check_host, fixed_outputs, fixed_predict
from export.host_c import run
from export.pipeline import export_model


def test_vectorised_reference_is_the_integer_reference(default_export):
    fixed = default_export.fixed
    rng = np.random.default_rng(0)
    points = np.concatenate([rng.integers(-50, 200, (3000, 3)), [[0, 0, 0], [65535, 65535, 65535], [-(2**31)] * 3]])
    assert fixed_outputs(fixed, points).tolist() == [fixed.infer(row) for row in points.tolist()]
    assert fixed_predict(fixed, points).tolist() == [fixed.predict(row) for row in points.tolist()]


def test_the_shipped_network_is_exact_on_every_clamped_input(default_export):
    domain = default_export.manifest["accuracy"]["domain"]
    assert domain["applies"] and domain["exact"] and domain["n_points"] == 101**3
    for backend in ("float", "fixed", "onnx"):
        assert domain[backend]["agreement"] == 1.0 and domain[backend]["disagreements"] == 0, backend


def _planted(network: DenseReluNetwork) -> tuple[DenseReluNetwork, list[int]]:
    """The network with the runner-up's output bias raised just enough to win at its closest domain point."""
    points = domain_points([0, 0, 0], [100, 100, 100])
    logits = network.forward(points.astype(np.float64))
    labels = classify_many(points.astype(np.float64))
    rows = np.arange(len(points))
    own = logits[rows, labels].copy()
    logits[rows, labels] = -np.inf
    closest = int(np.argmin(own - logits.max(axis=1)))
    runner_up = int(logits[closest].argmax())
    bias = network.layers[-1].bias.copy()
    bias[runner_up] += own[closest] - logits[closest, runner_up] + 0.5
    layers = [*network.layers[:-1], DenseLayer(network.layers[-1].weight, bias)]
    planted = DenseReluNetwork(
        network.input_low, network.input_high, layers, network.input_names, network.output_names, network.metadata
    )
    return planted, points[closest].tolist()


def test_export_refuses_a_planted_disagreement_unless_allowed(default_export, tmp_path, capsys):
    planted, point = _planted(default_export.network)
    model_dir = tmp_path / "model"
    model_dir.mkdir()
    planted.save(model_dir / "model.json")
    shutil.copyfile(default_export.artifacts / "perceptron" / DATASET_FILENAME, model_dir / DATASET_FILENAME)
    with pytest.raises(ExportError, match=f"disagrees with the table.*{ALLOW_FLAG}"):
        export_model(model_dir, tmp_path / "refused", with_firmware=False)
    assert not (tmp_path / "refused").exists()  # refused before anything was written
    assert main(["--model", str(model_dir), "--out", str(tmp_path / "cli"), "--no-firmware"]) == 1
    assert "disagrees with the table" in capsys.readouterr().err

    allowed = export_model(model_dir, tmp_path / "allowed", with_firmware=False, allow_domain_disagreement=True)
    domain = allowed.manifest["accuracy"]["domain"]
    assert not domain["exact"]
    points = domain_points([0, 0, 0], [100, 100, 100]).astype(np.float64)
    wrong = planted.predict(points) != classify_many(points)
    assert wrong[np.flatnonzero((points == point).all(axis=1))[0]]  # the planted point is counted
    assert domain["float"]["disagreements"] == int(wrong.sum()) >= 1
    assert domain["fixed"]["disagreements"] >= 1 and domain["onnx"]["disagreements"] >= 1


def test_host_runner_enumerates_the_box_in_lexicographic_order(default_export):
    runner = default_export.firmware / "host_runner"
    out = run([str(runner), "--domain", "0", "2", "18", "21", "99", "101"])
    points = domain_points([0, 18, 99], [2, 21, 101])
    assert [int(v) for v in out.split()] == fixed_predict(default_export.fixed, points).tolist()
    bad = subprocess.run([str(runner), "--domain", "5", "1", "0", "0", "0", "0"], capture_output=True, text=True)
    assert bad.returncode == 2 and "LOW <= HIGH" in bad.stderr


def test_host_kernel_on_the_whole_domain(default_export):
    report = check_host(default_export.firmware / "host_runner", default_export.fixed)
    assert report["identical_to_reference"] and report["n_points"] == 1_030_301
    assert report["agreement"] == 1.0 and report["disagreements"] == 0


def test_host_check_catches_a_kernel_that_differs_from_the_reference(default_export, tmp_path):
    """One changed output bias in the C header, the Python reference untouched: the domain check must fail."""
    work = tmp_path / "src"
    shutil.copytree(default_export.firmware / "src", work)
    header = (work / "pqlf_model.h").read_text()
    marker = "static const int32_t pqlf_b1[8] = {\n    "
    start = header.index(marker) + len(marker)
    first = header[start:].split(",")[0]
    changed = header[:start] + str(int(first) + 2**24) + header[start + len(first) :]
    (work / "pqlf_model.h").write_text(changed)
    runner = build_host_runner(work, tmp_path / "bin")
    with pytest.raises(ExportError, match="differs from the Python reference"):
        check_host(runner, default_export.fixed)
