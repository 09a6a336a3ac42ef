"""Float :class:`DenseReluNetwork` → ONNX (opset 17), with the input clamping and scaling inside the graph.

Graph: ``inputs`` (double, [N, n_inputs], the model's raw input units) → Max(low) → Min(high)
→ Sub(center) → Div(half_range) → (Gemm(transB=1) → Relu)* → Gemm(transB=1) → ``outputs``
(double, [N, n_outputs]). Gemm with ``transB=1`` takes the weights in the same ``[out][in]``
layout as ``model.json`` and the C header. Double precision keeps the parity with the float64
model far below 1e-5. The serialisation is deterministic (no timestamps; fixed producer).
"""

from __future__ import annotations

from typing import Any, Final

import numpy as np
import onnx
from numpy.typing import NDArray
from onnx import TensorProto, helper, numpy_helper

from controller.errors import ExportError
from controller.mlp import DenseReluNetwork

OPSET: Final = 17
INPUT_NAME: Final = "inputs"
OUTPUT_NAME: Final = "outputs"
PRODUCER: Final = "pqlf.export"


def _const(name: str, values: NDArray[np.float64]) -> onnx.TensorProto:
    return numpy_helper.from_array(np.ascontiguousarray(values, dtype=np.float64), name=name)


def build_onnx(network: DenseReluNetwork, model_sha256: str = "") -> onnx.ModelProto:
    """The ONNX model for ``network``; checked with ``onnx.checker`` (raises :class:`ExportError`)."""
    initializers = [
        _const("input_low", network.input_low),
        _const("input_high", network.input_high),
        _const("input_center", network.input_center),
        _const("input_half_range", network.input_half_range),
    ]
    nodes = [
        helper.make_node("Max", [INPUT_NAME, "input_low"], ["clamped_low"], name="clamp_low"),
        helper.make_node("Min", ["clamped_low", "input_high"], ["clamped"], name="clamp_high"),
        helper.make_node("Sub", ["clamped", "input_center"], ["centered"], name="center"),
        helper.make_node("Div", ["centered", "input_half_range"], ["h0"], name="scale"),
    ]
    current = "h0"
    last = len(network.layers) - 1
    for index, layer in enumerate(network.layers):
        initializers += [_const(f"w{index}", layer.weight), _const(f"b{index}", layer.bias)]
        target = OUTPUT_NAME if index == last else f"z{index + 1}"
        nodes.append(
            helper.make_node("Gemm", [current, f"w{index}", f"b{index}"], [target], name=f"dense{index}", transB=1)
        )
        if index != last:
            nodes.append(helper.make_node("Relu", [target], [f"h{index + 1}"], name=f"relu{index}"))
            current = f"h{index + 1}"
    graph = helper.make_graph(
        nodes,
        "pqlf_mlp",
        [helper.make_tensor_value_info(INPUT_NAME, TensorProto.DOUBLE, ["N", network.n_inputs])],
        [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.DOUBLE, ["N", network.n_outputs])],
        initializer=initializers,
        doc_string=(
            f"inputs: {', '.join(network.input_names)} (raw units, clamped inside); "
            f"outputs: {', '.join(network.output_names)}"
        ),
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", OPSET)],
        producer_name=PRODUCER,
        producer_version="1",
        doc_string=f"pqlf dense ReLU network; model.json sha256 {model_sha256}",
    )
    model.ir_version = 8  # ONNX 1.10+; what onnxruntime 1.17+ reads for opset 17
    helper.set_model_props(model, {"model_sha256": model_sha256})
    try:
        onnx.checker.check_model(model, full_check=True)
    except onnx.checker.ValidationError as error:
        raise ExportError(f"generated ONNX model is invalid: {error}") from error
    return model


def onnx_bytes(network: DenseReluNetwork, model_sha256: str = "") -> bytes:
    """Serialised ONNX model (deterministic)."""
    data: bytes = build_onnx(network, model_sha256).SerializeToString(deterministic=True)
    return data


def run_onnx(model_bytes: bytes, inputs: NDArray[np.float64]) -> NDArray[np.float64]:
    """Outputs of the ONNX model under onnxruntime (CPU, one thread)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(model_bytes, options, providers=["CPUExecutionProvider"])
    result = session.run([OUTPUT_NAME], {INPUT_NAME: np.ascontiguousarray(inputs, dtype=np.float64)})
    return np.asarray(result[0], dtype=np.float64)


def parity(model_bytes: bytes, network: DenseReluNetwork, inputs: NDArray[np.float64]) -> dict[str, Any]:
    """Max |output difference| and argmax agreement of ONNX vs the float model on ``inputs``."""
    expected = network.forward(inputs)
    got = run_onnx(model_bytes, inputs)
    return {
        "n": len(inputs),
        "max_abs_diff": float(np.max(np.abs(got - expected))) if len(inputs) else 0.0,
        "argmax_identical": bool(np.array_equal(got.argmax(axis=1), expected.argmax(axis=1))),
    }
