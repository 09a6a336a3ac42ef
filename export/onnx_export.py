"""Float :class:`DenseReluNetwork` → ONNX (opset 17): float32 in, the firmware's input conversion inside.

Graph: ``inputs`` (float32, [N, n_inputs], the float model's units: cm, rad, m) → Cast to double →
Mul(per_unit) → Max/Min to the integer clamp box → integer conversion → Sub/Div to [-1, 1] → Cast to
float32 → (MatMul → Add → Relu)* → MatMul → Add → ``outputs`` (float32, [N, n_outputs]).

The integer conversion is the firmware's (:func:`firmware_inputs`): an input the firmware receives as
an integer (the sonar ranges) is floored, as the sensor reports whole cm; one the controller converts
(the goal's bearing → mrad, distance → cm) is rounded half away from zero, as C99 ``lround`` (built
from Abs, Floor and Sign: ONNX ``Round`` is half-to-even). In double, so a float32 input converts
exactly; only a value the caller rounded to float32 first may land across a .5 step (within one
float32 ulp) from the ``fixed`` policy, which converts the double. Dense layers are MatMul + Add
(weights ``[in][out]``), what ``onnxruntime.quantization.quantize_dynamic`` handles; the
serialisation is deterministic.
"""

from __future__ import annotations

from typing import Any, Final

import numpy as np
import onnx
from numpy.typing import NDArray
from onnx import TensorProto, helper, numpy_helper

from controller.domain import integer_box
from controller.errors import ExportError
from controller.mlp import DenseReluNetwork
from controller.units import integer_input

OPSET: Final = 17
INPUT_NAME: Final = "inputs"
OUTPUT_NAME: Final = "outputs"
PRODUCER: Final = "pqlf.export"
FloatArray = NDArray[np.float64]


def _const(name: str, values: Any, dtype: type[np.generic] = np.float64) -> onnx.TensorProto:
    return numpy_helper.from_array(np.ascontiguousarray(values, dtype=dtype), name=name)


def _node(op: str, inputs: list[str], output: str, **attributes: Any) -> onnx.NodeProto:
    return helper.make_node(op, inputs, [output], name=output, **attributes)


def conversion(network: DenseReluNetwork) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """Per input: integer steps per float unit, the integer clamp box, and whether it is floored (else rounded)."""
    per_unit = np.array([integer_input(name).per_unit for name in network.input_names], dtype=np.float64)
    low, high = integer_box((network.input_low * per_unit).tolist(), (network.input_high * per_unit).tolist())
    return per_unit, np.array(low, dtype=np.float64), np.array(high, dtype=np.float64), per_unit == 1.0


def firmware_inputs(network: DenseReluNetwork, inputs: Any) -> FloatArray:
    """What the graph feeds its network for ``inputs``, in float units (numpy, for checks and tests).

    float32 first (the graph's input type), then each input becomes the firmware's integer
    (floored, or rounded half away from zero, in the integer clamp box) and is divided back.
    """
    per_unit, low, high, floored = conversion(network)
    x = np.asarray(inputs, dtype=np.float32).astype(np.float64)
    boxed = np.clip(x * per_unit, low, high)
    magnitude = np.abs(boxed)
    whole = np.floor(magnitude)
    rounded = np.sign(boxed) * (whole + (magnitude - whole >= 0.5))
    result: FloatArray = np.where(floored, np.floor(boxed), rounded) / per_unit
    return result


def _conversion_nodes(network: DenseReluNetwork) -> tuple[list[onnx.NodeProto], list[onnx.TensorProto]]:
    """float32 input → the firmware's integers → [-1, 1], as float32 ``h0``."""
    per_unit, low, high, floored = conversion(network)
    initializers = [
        _const("per_unit", per_unit),
        _const("box_low", low),
        _const("box_high", high),
        _const("center", network.input_center * per_unit),
        _const("half_range", network.input_half_range * per_unit),
    ]
    nodes = [
        _node("Cast", [INPUT_NAME], "x64", to=TensorProto.DOUBLE),
        _node("Mul", ["x64", "per_unit"], "scaled"),
        _node("Max", ["scaled", "box_low"], "boxed_low"),
        _node("Min", ["boxed_low", "box_high"], "boxed"),
    ]
    if floored.all():
        nodes.append(_node("Floor", ["boxed"], "integers"))
    else:
        initializers += [_const("half", 0.5), _const("floored", floored, np.bool_)]
        nodes += [
            _node("Floor", ["boxed"], "floor"),
            _node("Abs", ["boxed"], "magnitude"),
            _node("Floor", ["magnitude"], "whole"),
            _node("Sub", ["magnitude", "whole"], "fraction"),  # exact
            _node("GreaterOrEqual", ["fraction", "half"], "round_up"),
            _node("Cast", ["round_up"], "step", to=TensorProto.DOUBLE),
            _node("Add", ["whole", "step"], "away"),
            _node("Sign", ["boxed"], "sign"),
            _node("Mul", ["sign", "away"], "rounded"),
            _node("Where", ["floored", "floor", "rounded"], "integers"),
        ]
    nodes += [
        _node("Sub", ["integers", "center"], "centered"),
        _node("Div", ["centered", "half_range"], "scaled64"),
        _node("Cast", ["scaled64"], "h0", to=TensorProto.FLOAT),
    ]
    return nodes, initializers


def build_onnx(network: DenseReluNetwork, model_sha256: str = "") -> onnx.ModelProto:
    """The ONNX model for ``network``; checked with ``onnx.checker`` (raises :class:`ExportError`)."""
    nodes, initializers = _conversion_nodes(network)
    current = "h0"
    last = len(network.layers) - 1
    for index, layer in enumerate(network.layers):
        initializers += [_const(f"w{index}", layer.weight.T, np.float32), _const(f"b{index}", layer.bias, np.float32)]
        target = OUTPUT_NAME if index == last else f"z{index + 1}"
        nodes += [
            _node("MatMul", [current, f"w{index}"], f"m{index}"),
            _node("Add", [f"m{index}", f"b{index}"], target),
        ]
        if index != last:
            nodes.append(_node("Relu", [target], f"h{index + 1}"))
            current = f"h{index + 1}"
    graph = helper.make_graph(
        nodes,
        "pqlf_mlp",
        [helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, ["N", network.n_inputs])],
        [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, ["N", network.n_outputs])],
        initializer=initializers,
        doc_string=(
            f"inputs: {', '.join(network.input_names)} (float32, raw units; converted to the firmware's "
            f"integers and clamped inside); outputs: {', '.join(network.output_names)}"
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


def run_onnx(model_bytes: bytes, inputs: Any) -> FloatArray:
    """Outputs of the ONNX model under onnxruntime (CPU, one thread); inputs are fed as float32."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(model_bytes, options, providers=["CPUExecutionProvider"])
    result = session.run([OUTPUT_NAME], {INPUT_NAME: np.ascontiguousarray(inputs, dtype=np.float32)})
    return np.asarray(result[0], dtype=np.float64)


def parity(model_bytes: bytes, network: DenseReluNetwork, inputs: Any) -> dict[str, Any]:
    """ONNX vs the float model on what the firmware sees (:func:`firmware_inputs`): output error and argmax.

    ``max_rel_diff`` is the largest error over ``max(1, largest |output|)``: float32 keeps about
    seven significant digits, so the error of a logit of 800 is not that of a logit of 1.
    """
    expected = network.forward(firmware_inputs(network, inputs))
    got = run_onnx(model_bytes, inputs)
    error = float(np.max(np.abs(got - expected))) if len(expected) else 0.0
    return {
        "n": len(expected),
        "max_abs_diff": error,
        "max_rel_diff": error / max(1.0, float(np.max(np.abs(expected), initial=0.0))),
        "argmax_identical": bool(np.array_equal(got.argmax(axis=1), expected.argmax(axis=1))),
        "compared_with": "the float model on the firmware's integer inputs (floored ranges, rounded goal)",
    }
