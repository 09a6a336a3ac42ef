"""ONNX: a valid opset-17 graph whose outputs match the float model, clamping and scaling inside it."""

from __future__ import annotations

import numpy as np
import onnx

from controller.mlp import DenseLayer, DenseReluNetwork
from export.build import boundary_vectors
from export.onnx_export import OPSET, build_onnx, parity, run_onnx


def test_graph_is_valid_with_opset_17(default_export):
    model = onnx.load(default_export.artifacts / "model.onnx")
    onnx.checker.check_model(model, full_check=True)
    assert model.opset_import[0].version >= 17 == OPSET
    assert {node.op_type for node in model.graph.node} >= {"Max", "Min", "Sub", "Div", "Gemm", "Relu"}


def test_parity_on_the_2500_test_samples(default_export):
    x = default_export.data.x_test
    assert len(x) == 2500
    got = run_onnx((default_export.artifacts / "model.onnx").read_bytes(), x)
    expected = default_export.network.forward(x)
    assert np.max(np.abs(got - expected)) <= 1e-5
    assert np.array_equal(got.argmax(axis=1), expected.argmax(axis=1))
    assert default_export.manifest["accuracy"]["onnx_parity"]["max_abs_diff"] <= 1e-5


def test_clamping_is_inside_the_graph(default_export):
    """Ranges training never saw (0, >= 100, 65535) give what the clamping float model gives."""
    x = np.array(boundary_vectors(3), dtype=np.float64)
    got = run_onnx((default_export.artifacts / "model.onnx").read_bytes(), x)
    assert np.max(np.abs(got - default_export.network.forward(x))) <= 1e-5
    assert np.allclose(
        got[x.max(axis=1) == 65535],
        default_export.network.forward(np.minimum(x, 100))[x.max(axis=1) == 65535],
    )


def test_parity_detects_a_different_network(default_export):
    network = default_export.network
    other = DenseReluNetwork(
        network.input_low,
        network.input_high,
        [DenseLayer(layer.weight * 1.001, layer.bias) for layer in network.layers],
    )
    model = build_onnx(other).SerializeToString()
    assert parity(model, network, default_export.data.x_test)["max_abs_diff"] > 1e-5
