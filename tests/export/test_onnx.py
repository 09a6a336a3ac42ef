"""ONNX: a valid opset-17 float32 graph that sees what the firmware sees, and matches the float model there."""

from __future__ import annotations

import math

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper
from onnxruntime.quantization import QuantType, quantize_dynamic

from controller.fixed_point import FixedPointModel
from controller.mlp import DenseLayer, DenseReluNetwork
from controller.policies import PQLF_INPUTS
from controller.steering import NUM_CLASSES, classify_many
from controller.units import to_integer
from export.build import boundary_vectors
from export.onnx_export import OPSET, build_onnx, firmware_inputs, onnx_bytes, parity, run_onnx
from export.quantize import quantize


def test_graph_is_valid_with_opset_17_and_float32_in_and_out(default_export):
    model = onnx.load(default_export.artifacts / "model.onnx")
    onnx.checker.check_model(model, full_check=True)
    assert model.opset_import[0].version >= 17 == OPSET
    assert {node.op_type for node in model.graph.node} >= {"Floor", "Max", "Min", "Sub", "Div", "MatMul", "Relu"}
    for value in (*model.graph.input, *model.graph.output):
        assert value.type.tensor_type.elem_type == TensorProto.FLOAT, value.name
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    assert session.get_inputs()[0].type == "tensor(float)"  # float32 callers are served, float64 is not asked


def test_parity_on_the_2500_test_samples(default_export):
    x = default_export.data.x_test
    assert len(x) == 2500
    got = run_onnx((default_export.artifacts / "model.onnx").read_bytes(), x)
    expected = default_export.network.forward(x)
    assert np.max(np.abs(got - expected)) <= 1e-5 * max(1.0, np.max(np.abs(expected)))
    assert np.array_equal(got.argmax(axis=1), expected.argmax(axis=1))
    assert default_export.manifest["accuracy"]["onnx_parity"]["max_rel_diff"] <= 1e-5


def test_clamping_is_inside_the_graph(default_export):
    """Ranges training never saw (0, >= 100, 65535) give what the clamping float model gives."""
    x = np.array(boundary_vectors(3), dtype=np.float64)
    got = run_onnx((default_export.artifacts / "model.onnx").read_bytes(), x)
    expected = default_export.network.forward(np.minimum(x, 100))
    assert np.max(np.abs(got - expected)) <= 1e-5 * np.max(np.abs(expected))
    assert np.array_equal(got.argmax(axis=1), expected.argmax(axis=1))


def test_continuous_readings_agree_with_the_table(default_export):
    """The graph floors as the sensor does: [19.5, 20) cm is blocked, every draw agrees with the table."""
    model = (default_export.artifacts / "model.onnx").read_bytes()
    rng = np.random.default_rng(11)
    for low, high in ((0.0, 100.0), (18.0, 22.0)):
        x = rng.uniform(low, high, size=(20_000, 3)).astype(np.float32)
        assert np.array_equal(run_onnx(model, x).argmax(axis=1), classify_many(x.astype(np.float64))), (low, high)
    edge = np.array([[19.5, 19.99, 19.999999], [19.9999, 20.0, 20.5], [0.0, 19.75, 99.9]], dtype=np.float32)
    assert run_onnx(model, edge).argmax(axis=1).tolist() == classify_many(edge.astype(np.float64)).tolist() == [7, 4, 3]


def test_parity_detects_a_different_network(default_export):
    network = default_export.network
    other = DenseReluNetwork(
        network.input_low,
        network.input_high,
        [DenseLayer(layer.weight * 1.001, layer.bias) for layer in network.layers],
    )
    model = build_onnx(other).SerializeToString()
    assert parity(model, network, default_export.data.x_test)["max_abs_diff"] > 1e-3


def test_quantize_dynamic_quantises_the_dense_layers(default_export, tmp_path):
    """onnxruntime's dynamic quantisation finds float32 MatMul weights to turn into int8."""
    quantized = tmp_path / "model.int8.onnx"
    quantize_dynamic(str(default_export.artifacts / "model.onnx"), str(quantized), weight_type=QuantType.QInt8)
    model = onnx.load(quantized)
    assert [node.op_type for node in model.graph.node].count("MatMulInteger") == 2  # both layers
    assert any(init.data_type == TensorProto.INT8 for init in model.graph.initializer)
    x = default_export.data.x_test
    agreement = np.mean(run_onnx(quantized.read_bytes(), x).argmax(axis=1) == default_export.data.y_test)
    assert agreement > 0.5  # it runs and still classifies; int8 is not what ships (the fixed-point C is)


# --- the Q-network's five inputs: the same integer conversion as the fixed policy ---------------------


def _q_network(seed: int = 2) -> DenseReluNetwork:
    rng = np.random.default_rng(seed)
    return DenseReluNetwork(
        input_low=np.array([0.0, 0.0, 0.0, -math.pi, 0.0]),
        input_high=np.array([100.0, 100.0, 100.0, math.pi, 30.0]),
        layers=[
            DenseLayer(rng.normal(size=(6, 5)), np.zeros(6)),
            DenseLayer(rng.normal(size=(NUM_CLASSES, 6)), np.zeros(NUM_CLASSES)),
        ],
        input_names=list(PQLF_INPUTS),
    )


def _graph_integers(network: DenseReluNetwork, x: np.ndarray) -> np.ndarray:
    """The graph's internal ``integers`` tensor (exposed as a second output)."""
    model = build_onnx(network)
    model.graph.output.append(helper.make_tensor_value_info("integers", TensorProto.DOUBLE, ["N", 5]))
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    return np.asarray(session.run(["integers"], {"inputs": x.astype(np.float32)})[0])


def _fixed_policy_integers(fixed: FixedPointModel, row: np.ndarray) -> list[int]:
    per_unit = (1, 1, 1, 1000, 100)
    box = zip(per_unit, fixed.input_low, fixed.input_high, strict=True)
    return [to_integer(float(v), k, lo, hi) for v, (k, lo, hi) in zip(row, box, strict=True)]


def test_goal_inputs_convert_as_the_fixed_policy_on_float32_values():
    """Bearing → mrad, distance → cm, half away from zero (not ONNX's half-to-even), the same box."""
    network = _q_network()
    fixed, _ = quantize(network)
    rng = np.random.default_rng(3)
    draws = np.column_stack(
        [rng.integers(0, 120, (3000, 3)), rng.uniform(-3.3, 3.3, 3000), rng.uniform(-1.0, 35.0, 3000)]
    )
    ties = [[5, 5, 5, 0.0625, 0.125], [5, 5, 5, -0.0625, 0.625], [5, 5, 5, -0.1875, 0.375], [5, 5, 5, 4.0, 1e9]]
    x = np.concatenate([draws, ties]).astype(np.float32)  # float32 values: the fixed policy sees the same numbers
    got = _graph_integers(network, x)
    expected = np.array([_fixed_policy_integers(fixed, row) for row in x.astype(np.float64)])
    assert np.array_equal(got, expected)
    assert got[-4:, 3:].tolist() == [[63, 13], [-63, 63], [-188, 38], [3141, 3000]]  # half-even: 62, 12, -62, 62


def test_q_network_outputs_are_the_float_model_on_the_converted_inputs():
    network = _q_network()
    x = np.random.default_rng(4).uniform(network.input_low - 5, network.input_high + 5, (2000, 5))
    got = run_onnx(onnx_bytes(network), x)
    expected = network.forward(firmware_inputs(network, x))
    assert np.max(np.abs(got - expected)) <= 1e-5 * max(1.0, np.max(np.abs(expected)))
