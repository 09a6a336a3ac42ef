"""Float :class:`DenseReluNetwork` → integer :class:`FixedPointModel` (format: ``controller.fixed_point``).

Choices, and why:

- **int16 weights** (not int8): the perceptron's first layer sees raw centimetres, so folding the
  [-1, 1] scaling into it gives weights spanning several orders of magnitude; 8 bits lose
  too much of them (argmax flips near the 20 cm edge). int16 costs 2 bytes per weight — 352 B
  of flash for 3→16→8 — and the Cortex-M multiplies 16×16→32 natively (no soft helpers).
- **One scale per layer** for weights and activations (symmetric, zero point 0): the kernel
  stays one loop, and int16 leaves enough resolution that per-channel scales are not needed.
- **Calibration**: each hidden layer's float activation maximum over the calibration set
  (the training split; for the Q-network, which has no dataset, ``python -m export`` passes a
  seeded uniform sample of its input box) maps to :data:`ACT_CALIBRATED` = 2**14, leaving 2x
  headroom before saturation at 32767. Without a calibration set the interval bound over the
  clamp box is used.
- **Integer input units** (``controller.units``): the goal's bearing and distance reach the kernel
  as mrad and cm. :func:`in_integer_units` rescales the trained range (``x = n / k`` turns
  ``(x − c)/h`` into ``(n − k·c)/(k·h)``), so :func:`folded_layers` folds the unit and the [-1, 1]
  scaling into layer 0 together; the inputs are renamed with their unit.
- **No overflow by construction**: the weight scale of a layer is the smallest one for which
  the worst-case accumulator over *every* input in the clamp box (hidden inputs at their
  saturation limit) stays below 2**31; the result is checked exactly in integers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.errors import ExportError
from controller.fixed_point import (
    ACC_LIMIT,
    ACT_CALIBRATED,
    ACT_MAX,
    WEIGHT_MAX,
    FixedLayer,
    FixedPointModel,
)
from controller.mlp import DenseReluNetwork
from controller.units import ROUNDING as INPUT_ROUNDING
from controller.units import integer_input

FloatArray = NDArray[np.float64]

_BOUND_TARGET = 0.999
"""Fraction of the int32 range the worst-case accumulator may use before rounding slack."""


@dataclass(frozen=True)
class LayerReport:
    """What the quantiser chose for one layer (recorded in the manifest)."""

    weight_scale: float
    input_scale: float
    output_scale: float | None
    calibrated_max: float | None
    acc_bound: int
    max_abs_weight: int


def units_per_input(network: DenseReluNetwork) -> FloatArray:
    """Integer steps per float unit of every input (1 for whole-cm ranges, 1000 for rad → mrad, …)."""
    return np.array([integer_input(name).per_unit for name in network.input_names], dtype=np.float64)


def in_integer_units(network: DenseReluNetwork) -> DenseReluNetwork:
    """The same function of the inputs in their integer units, inputs renamed (``goal_bearing_mrad``)."""
    per_unit = units_per_input(network)
    if np.all(per_unit == 1.0):
        return network
    return DenseReluNetwork(
        input_low=network.input_low * per_unit,
        input_high=network.input_high * per_unit,
        layers=list(network.layers),
        input_names=[integer_input(name).name for name in network.input_names],
        output_names=list(network.output_names),
        metadata=dict(network.metadata),
    )


def input_units(network: DenseReluNetwork) -> list[dict[str, Any]]:
    """What ``fixed_point.json`` records about each integer input (its source, unit and rounding)."""
    result = []
    for name in network.input_names:
        entry = integer_input(name)
        result.append(
            {
                "name": entry.name,
                "from": entry.float_name,
                "per_unit": entry.per_unit,
                "rounding": INPUT_ROUNDING,
                "meaning": entry.meaning,
            }
        )
    return result


def integer_input_range(network: DenseReluNetwork) -> tuple[list[int], list[int]]:
    """The clamp box in integers: ``[ceil(low), floor(high)]`` per input; raises :class:`ExportError`."""
    low = [math.ceil(v) for v in network.input_low.tolist()]
    high = [math.floor(v) for v in network.input_high.tolist()]
    for index, (lo, hi) in enumerate(zip(low, high, strict=True)):
        if lo > hi:
            raise ExportError(f"input {index}: no integer inside the trained range [{lo}, {hi}]")
        if max(abs(lo), abs(hi)) > ACC_LIMIT:
            raise ExportError(f"input {index}: trained range does not fit int32")
    return low, high


def folded_layers(network: DenseReluNetwork) -> list[tuple[FloatArray, FloatArray]]:
    """The float layers with the [-1, 1] input scaling folded into the first one.

    ``W·((x − c)/h) + b = (W/h)·x + (b − (W/h)·c)``: the first layer then takes raw inputs.
    """
    first = network.layers[0]
    weight = first.weight / network.input_half_range[None, :]
    bias = first.bias - weight @ network.input_center
    return [(weight, bias)] + [(layer.weight, layer.bias) for layer in network.layers[1:]]


def hidden_activations(network: DenseReluNetwork, inputs: FloatArray) -> list[FloatArray]:
    """Post-ReLU activations of every hidden layer for a batch of raw inputs."""
    h = network.condition(inputs)
    result = []
    for layer in network.layers[:-1]:
        h = np.maximum(h @ layer.weight.T + layer.bias, 0.0)
        result.append(h)
    return result


def interval_maxima(network: DenseReluNetwork, low: list[int], high: list[int]) -> list[float]:
    """Upper bound of every hidden layer's activations over the integer clamp box (interval arithmetic)."""
    lo = np.array(low, dtype=np.float64)
    hi = np.array(high, dtype=np.float64)
    maxima = []
    for weight, bias in folded_layers(network)[:-1]:
        pos, neg = np.maximum(weight, 0.0), np.minimum(weight, 0.0)
        lo, hi = (
            np.maximum(pos @ lo + neg @ hi + bias, 0.0),
            np.maximum(pos @ hi + neg @ lo + bias, 0.0),
        )
        maxima.append(float(hi.max()))
    return maxima


def activation_maxima(
    network: DenseReluNetwork, calibration_inputs: FloatArray | None, calibration: str
) -> tuple[list[float], str]:
    """Each hidden layer's activation maximum, and its source: the calibration set or the interval bound.

    Activations do not depend on the input unit, so the float network sees the float inputs.
    """
    if calibration_inputs is None or len(calibration_inputs) == 0:
        integer_network = in_integer_units(network)
        low, high = integer_input_range(integer_network)
        return interval_maxima(integer_network, low, high), "interval bound"
    return [float(h.max()) for h in hidden_activations(network, calibration_inputs)], calibration


def requant_parameters(real_multiplier: float) -> tuple[int, int]:
    """``(multiplier, shift)``, ``multiplier · 2**-shift ≈ real_multiplier``, multiplier in [2**30, 2**31)."""
    if not math.isfinite(real_multiplier) or real_multiplier <= 0:
        raise ExportError(f"requantisation multiplier must be positive and finite, got {real_multiplier}")
    mantissa, exponent = math.frexp(real_multiplier)  # real = mantissa · 2**exponent, mantissa in [0.5, 1)
    multiplier = round(mantissa * 2**31)
    shift = 31 - exponent
    if multiplier == 2**31:
        multiplier //= 2
        shift -= 1
    if not 1 <= shift <= 62:
        raise ExportError(f"requantisation scale {real_multiplier:g} needs shift {shift}, outside 1..62")
    return multiplier, shift


def _quantize_layer(
    weight: FloatArray, bias: FloatArray, input_scale: float, input_bound: list[int]
) -> tuple[list[list[int]], list[int], float, int]:
    """int16 weights, int32 bias, the weight scale and the exact worst-case accumulator."""
    bound = np.array(input_bound, dtype=np.float64)
    need = float(np.max(np.abs(weight) @ bound + np.abs(bias) / input_scale))
    slack = 0.5 * (float(bound.sum()) + 1.0)
    max_w = float(np.max(np.abs(weight)))
    scale = max(max_w / WEIGHT_MAX, need / (_BOUND_TARGET * ACC_LIMIT - slack))
    if scale == 0.0:
        scale = 1.0  # an all-zero layer
    for _ in range(100):
        q_w = [[int(v) for v in row] for row in np.rint(weight / scale).astype(np.int64)]
        q_b = [int(v) for v in np.rint(bias / (scale * input_scale)).astype(np.int64)]
        layer = FixedLayer(tuple(map(tuple, q_w)), tuple(q_b), None, None)
        worst = layer.acc_bound(input_bound)
        if worst <= ACC_LIMIT and all(abs(w) <= WEIGHT_MAX for row in q_w for w in row):
            return q_w, q_b, scale, worst
        scale *= 1.001
    raise ExportError("could not find a weight scale that keeps the accumulator inside int32")


def quantize(
    network: DenseReluNetwork,
    calibration_inputs: FloatArray | None = None,
    model_sha256: str = "",
    calibration: str = "training set",
) -> tuple[FixedPointModel, list[LayerReport]]:
    """Quantise ``network`` with its inputs in integer units (:func:`in_integer_units`).

    ``calibration_inputs`` (the float model's units, shape (n, n_inputs)) set the activation
    scales; ``calibration`` names where they come from (recorded in the metadata). Raises
    :class:`ExportError` when the network cannot be represented safely.
    """
    units = input_units(network)
    maxima, source = activation_maxima(network, calibration_inputs, calibration)
    network = in_integer_units(network)
    low, high = integer_input_range(network)
    n_hidden = len(network.layers) - 1
    input_scale = 1.0
    input_bound = [max(abs(lo), abs(hi)) for lo, hi in zip(low, high, strict=True)]
    layers: list[FixedLayer] = []
    reports: list[LayerReport] = []
    for index, (weight, bias) in enumerate(folded_layers(network)):
        q_w, q_b, w_scale, worst = _quantize_layer(weight, bias, input_scale, input_bound)
        acc_scale = w_scale * input_scale
        hidden = index < n_hidden
        out_scale: float | None = None
        calibrated: float | None = None
        multiplier: int | None = None
        shift: int | None = None
        if hidden:
            calibrated = maxima[index]
            out_scale = calibrated / ACT_CALIBRATED if calibrated > 0 else 1.0
            multiplier, shift = requant_parameters(acc_scale / out_scale)
        layers.append(FixedLayer(tuple(map(tuple, q_w)), tuple(q_b), multiplier, shift))
        max_abs = max(abs(w) for row in q_w for w in row)
        reports.append(LayerReport(w_scale, input_scale, out_scale, calibrated, worst, max_abs))
        if out_scale is not None:
            input_scale = out_scale
            input_bound = [ACT_MAX] * len(q_b)
    fixed = FixedPointModel(
        input_low=tuple(low),
        input_high=tuple(high),
        layers=tuple(layers),
        output_scale=reports[-1].weight_scale * reports[-1].input_scale,
        input_names=tuple(network.input_names),
        output_names=tuple(network.output_names),
        model_sha256=model_sha256,
        metadata={
            "calibration": source,
            "inputs": units,
            "layers": [report_dict(r) for r in reports],
        },
    )
    return fixed, reports


def report_dict(report: LayerReport) -> dict[str, Any]:
    """A layer report as JSON-ready values (floats rounded to 12 significant digits for stable text)."""

    def g(value: float | None) -> float | None:
        return None if value is None else float(f"{value:.12g}")

    return {
        "weight_scale": g(report.weight_scale),
        "input_scale": g(report.input_scale),
        "output_scale": g(report.output_scale),
        "calibrated_max": g(report.calibrated_max),
        "acc_bound": report.acc_bound,
        "max_abs_weight": report.max_abs_weight,
    }
