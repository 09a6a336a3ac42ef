"""Float :class:`DenseReluNetwork` → integer :class:`FixedPointModel` (format: ``controller.fixed_point``).

- **int16 weights**: the first layer sees raw centimetres, so its folded weights span orders of
  magnitude that 8 bits cannot hold; the Cortex-M multiplies 16×16→32 natively.
- **One scale per output unit** (per channel, as CMSIS-NN; symmetric, zero point 0), one multiplier
  and shift per hidden unit; the output layer shares one scale, so its integers compare as the floats.
- **Calibration**: each hidden unit's float maximum over the calibration set maps to
  :data:`ACT_CALIBRATED` = 2**14 (2x headroom below 32767); without a set, the interval bound over
  the clamp box. A unit never active there takes its layer's largest scale.
- **Integer input units** (``controller.units``): :func:`in_integer_units` rescales the trained range
  and :func:`folded_layers` folds it and the [-1, 1] scaling into layer 0.
- **No overflow by construction**: each unit's weight scale is the smallest for which the worst-case
  accumulator over every input of the clamp box stays below 2**31 (each hidden input at the largest
  activation it can reach, :meth:`FixedLayer.activation_max`); checked exactly in integers.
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
_MIN_MULTIPLIER = 2.0**-30
"""Smallest real requantisation multiplier (shift ≤ 62 holds down to 2**-32)."""


@dataclass(frozen=True)
class LayerReport:
    """What the quantiser chose for one layer (recorded in the manifest)."""

    acc_scales: tuple[float, ...]
    """Real value of one accumulator step, per output unit (one shared value on the output layer)."""
    output_scales: tuple[float, ...] | None
    """Real value of one activation step, per output unit (hidden layers)."""
    calibrated_max: tuple[float, ...] | None
    """Each unit's float activation maximum that maps to ``ACT_CALIBRATED`` (hidden layers)."""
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


def interval_maxima(network: DenseReluNetwork, low: list[int], high: list[int]) -> list[FloatArray]:
    """Upper bound of every hidden unit's activation over the integer clamp box (interval arithmetic)."""
    lo = np.array(low, dtype=np.float64)
    hi = np.array(high, dtype=np.float64)
    maxima = []
    for weight, bias in folded_layers(network)[:-1]:
        pos, neg = np.maximum(weight, 0.0), np.minimum(weight, 0.0)
        lo, hi = (
            np.maximum(pos @ lo + neg @ hi + bias, 0.0),
            np.maximum(pos @ hi + neg @ lo + bias, 0.0),
        )
        maxima.append(hi)
    return maxima


def activation_maxima(
    network: DenseReluNetwork, calibration_inputs: FloatArray | None, calibration: str
) -> tuple[list[FloatArray], str]:
    """Each hidden unit's activation maximum (per layer), and its source: the calibration set or the interval bound.

    Activations do not depend on the input unit, so the float network sees the float inputs.
    """
    if calibration_inputs is None or len(calibration_inputs) == 0:
        integer_network = in_integer_units(network)
        low, high = integer_input_range(integer_network)
        return interval_maxima(integer_network, low, high), "interval bound"
    return [h.max(axis=0) for h in hidden_activations(network, calibration_inputs)], calibration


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


def _row_scales(weight: FloatArray, bias: FloatArray, bound: FloatArray) -> FloatArray:
    """Per row, the smallest accumulator scale keeping its weights in int16 and its worst |acc| in int32."""
    need = np.abs(weight) @ bound + np.abs(bias)
    slack = 0.5 * (float(bound.sum()) + 1.0)
    scales: FloatArray = np.maximum(
        np.max(np.abs(weight), axis=1) / WEIGHT_MAX, need / (_BOUND_TARGET * ACC_LIMIT - slack)
    )
    scales[scales == 0.0] = 1.0  # an all-zero unit
    return scales


def _quantize_layer(
    weight: FloatArray, bias: FloatArray, input_bound: list[int], floor: FloatArray | None
) -> tuple[FixedLayer, FloatArray, int]:
    """int16 weights and int32 bias with one accumulator scale per row, at least ``floor`` (``None``: one
    scale shared by every row).

    ``weight`` applies to the integer inputs (their scales folded in). Returns the layer (no
    requantisation yet), the scales and the exact worst-case accumulator.
    """
    bound = np.array(input_bound, dtype=np.float64)
    scales = _row_scales(weight, bias, bound)
    shared = floor is None
    # with a floor, a unit with near-zero weights keeps a representable multiplier
    scales = np.full_like(scales, scales.max()) if floor is None else np.maximum(scales, floor)
    for _ in range(100):
        q_w = np.rint(weight / scales[:, None]).astype(np.int64)
        q_b = np.rint(bias / scales).astype(np.int64)
        layer = FixedLayer(tuple(map(tuple, q_w.tolist())), tuple(q_b.tolist()), None, None)
        rows = [
            FixedLayer((row,), (b,), None, None).acc_bound(input_bound)
            for row, b in zip(layer.weight, layer.bias, strict=True)
        ]
        bad = np.array([r > ACC_LIMIT for r in rows]) | (np.max(np.abs(q_w), axis=1) > WEIGHT_MAX)
        if not bad.any():
            return layer, scales, max(rows)
        scales = scales * np.where(bad | shared, 1.001, 1.0)
    raise ExportError("could not find a weight scale that keeps the accumulator inside int32")


def _activation_scales(calibrated: FloatArray) -> FloatArray:
    """Per unit: its calibrated maximum maps to ``ACT_CALIBRATED``; a unit never active there takes the layer's
    largest scale (so its column does not dominate the next layer's weights), an all-dead layer 1."""
    layer_max = float(calibrated.max()) if calibrated.size else 0.0
    fallback = layer_max if layer_max > 0 else float(ACT_CALIBRATED)
    scales: FloatArray = np.where(calibrated > 0, calibrated, fallback) / ACT_CALIBRATED
    return scales


def quantize(
    network: DenseReluNetwork,
    calibration_inputs: FloatArray | None = None,
    model_sha256: str = "",
    calibration: str = "training set",
) -> tuple[FixedPointModel, list[LayerReport]]:
    """Quantise ``network`` with its inputs in integer units (:func:`in_integer_units`).

    Per output unit (per channel): each hidden unit has its own weight scale and its own activation
    scale (its calibrated maximum maps to ``ACT_CALIBRATED``), joined by its own multiplier and shift;
    the next layer's weights take each input unit's activation scale. The output layer shares one
    scale, so its raw integers compare (argmax) as the float outputs do.

    ``calibration_inputs`` (the float model's units, shape (n, n_inputs)) set the activation
    scales; ``calibration`` names where they come from (recorded in the metadata). Raises
    :class:`ExportError` when the network cannot be represented safely.
    """
    units = input_units(network)
    maxima, source = activation_maxima(network, calibration_inputs, calibration)
    network = in_integer_units(network)
    low, high = integer_input_range(network)
    n_hidden = len(network.layers) - 1
    input_scales = np.ones(network.n_inputs)
    box_low, box_high = list(low), list(high)
    input_bound = [max(abs(lo), abs(hi)) for lo, hi in zip(low, high, strict=True)]
    layers: list[FixedLayer] = []
    reports: list[LayerReport] = []
    for index, (weight, bias) in enumerate(folded_layers(network)):
        hidden = index < n_hidden
        calibrated = maxima[index] if hidden else np.zeros(0)
        out_scales = _activation_scales(calibrated)
        floor = out_scales * _MIN_MULTIPLIER if hidden else None
        layer, acc_scales, worst = _quantize_layer(weight * input_scales[None, :], bias, input_bound, floor)
        max_abs = max(abs(w) for row in layer.weight for w in row)
        if not hidden:
            layers.append(layer)
            reports.append(LayerReport(tuple(acc_scales.tolist()), None, None, worst, max_abs))
            break
        requant = [requant_parameters(a / o) for a, o in zip(acc_scales.tolist(), out_scales.tolist(), strict=True)]
        multipliers, shifts = (tuple(int(r[k]) for r in requant) for k in (0, 1))
        layers.append(FixedLayer(layer.weight, layer.bias, multipliers, shifts))
        # the next layer's proof takes what each unit can reach, not ACT_MAX: finer output weights
        box_low, box_high = [0] * layer.n_out, layers[-1].activation_max(box_low, box_high)
        reports.append(LayerReport(tuple(acc_scales.tolist()), tuple(out_scales.tolist()),
                                   tuple(calibrated.tolist()), worst, max_abs))  # fmt: skip
        input_scales, input_bound = out_scales, box_high
    fixed = FixedPointModel(
        input_low=tuple(low),
        input_high=tuple(high),
        layers=tuple(layers),
        output_scale=reports[-1].acc_scales[0],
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

    def g(values: tuple[float, ...] | None) -> list[float] | None:
        return None if values is None else [float(f"{v:.12g}") for v in values]

    return {
        "acc_scales": g(report.acc_scales),
        "output_scales": g(report.output_scales),
        "calibrated_max": g(report.calibrated_max),
        "acc_bound": report.acc_bound,
        "max_abs_weight": report.max_abs_weight,
    }
