"""The shipped classifier against the table on every input the firmware can see (the finite domain).

The sonars send whole cm and every backend clamps to the trained range, so the perceptron's
inputs are the integer vectors of its clamp box (``controller.domain``: 101³ = 1,030,301 for
[0, 100] cm). Here each backend is checked on all of them: the float model, the fixed-point
integer reference (numpy-vectorised, the same integer operations as
``controller.fixed_point``), the ONNX graph under onnxruntime and the host-compiled C kernel
(``host_runner --domain``, which enumerates the box itself in the same order).

``python -m export`` refuses a network below 100 % (float, fixed point or ONNX) unless told to
ship it anyway; ``python -m export.build`` refuses a C kernel that differs from the reference
by one id, or (without the same permission) one below 100 %. The check applies to classifiers
of the three ranges whose outputs are the table's classes; other networks (the PQLF Q-network,
whose argmax is a learned choice, not the table) get ``applies: false`` and the reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from controller.domain import MAX_DOMAIN_POINTS, domain_points, domain_size
from controller.errors import ExportError
from controller.fixed_point import ACT_MAX, FixedPointModel
from controller.mlp import DenseReluNetwork
from controller.policies import RANGE_INPUTS
from controller.steering import STEERING_TABLE, classify_many
from export.host_c import run

IntArray = NDArray[np.int64]
MAX_LISTED: Final = 10
"""Disagreeing inputs listed in a report."""
_CHUNK: Final = 1 << 17
ALLOW_FLAG: Final = "--allow-domain-disagreement"


def applies(input_names: Sequence[str], output_names: Sequence[str]) -> str | None:
    """``None`` when the check applies, else why not."""
    if tuple(input_names) != RANGE_INPUTS:
        return f"inputs {list(input_names)} are not the three ranges {list(RANGE_INPUTS)}"
    if list(output_names) != [row.name for row in STEERING_TABLE]:
        return "outputs are not the table's classes"
    return None


def fixed_outputs(model: FixedPointModel, points: IntArray) -> IntArray:
    """Raw output integers of :meth:`FixedPointModel.infer_reference` for many vectors at once.

    int64 throughout: the proven int32 accumulator times a unit's multiplier below 2**31, plus the
    rounding half, stays below 2**63; ``>>`` on int64 floors, as Python's and C's arithmetic shift.
    """
    x = np.clip(points.astype(np.int64), model.input_low, model.input_high)
    for layer in model.layers[:-1]:
        assert layer.multiplier is not None and layer.shift is not None
        acc = x @ np.array(layer.weight, dtype=np.int64).T + np.array(layer.bias, dtype=np.int64)
        multiplier, shift = np.array(layer.multiplier, dtype=np.int64), np.array(layer.shift, dtype=np.int64)
        x = np.clip((acc * multiplier + np.left_shift(1, shift - 1)) >> shift, 0, ACT_MAX)  # per output unit
    last = model.layers[-1]
    out: IntArray = x @ np.array(last.weight, dtype=np.int64).T + np.array(last.bias, dtype=np.int64)
    return out


def fixed_predict(model: FixedPointModel, points: IntArray) -> IntArray:
    """Class ids (argmax, lowest index wins a tie) for many vectors, in chunks."""
    parts = [fixed_outputs(model, points[i : i + _CHUNK]).argmax(axis=1) for i in range(0, len(points), _CHUNK)]
    return np.concatenate(parts).astype(np.int64)


def float_predict(network: DenseReluNetwork, points: IntArray) -> IntArray:
    parts = [network.predict(points[i : i + _CHUNK].astype(np.float64)) for i in range(0, len(points), _CHUNK)]
    return np.concatenate(parts)


def onnx_predict(model: bytes, points: IntArray) -> IntArray:
    from export.onnx_export import run_onnx

    ids: IntArray = run_onnx(model, points.astype(np.float32)).argmax(axis=1).astype(np.int64)
    return ids


def agreement(predicted: IntArray, points: IntArray, labels: IntArray) -> dict[str, Any]:
    """Share equal to the table, the count that is not, and the first few of them."""
    wrong = np.flatnonzero(predicted != labels)
    return {
        "agreement": 1.0 - len(wrong) / len(labels),
        "disagreements": len(wrong),
        "first_disagreements": [
            {"inputs": points[i].tolist(), "got": int(predicted[i]), "table": int(labels[i])}
            for i in wrong[:MAX_LISTED]
        ],
    }


def model_domain(model: FixedPointModel) -> tuple[IntArray, IntArray]:
    """Every integer vector of the fixed-point model's clamp box and the table's class for each."""
    size = domain_size(model.input_low, model.input_high)
    if size > MAX_DOMAIN_POINTS:
        raise ExportError(f"the input domain has {size} points, more than {MAX_DOMAIN_POINTS} to enumerate")
    points = domain_points(model.input_low, model.input_high)
    return points, classify_many(points.astype(np.float64))


def check_export(
    network: DenseReluNetwork, fixed: FixedPointModel, onnx_model: bytes, allow: bool = False
) -> dict[str, Any]:
    """Float, fixed point and ONNX against the table on the whole domain (for ``manifest.json``).

    Raises :class:`ExportError` when one of them is below 100 %, unless ``allow``.
    """
    reason = applies(network.input_names, network.output_names)
    if reason is not None:
        return {"applies": False, "why": reason}
    points, labels = model_domain(fixed)
    report: dict[str, Any] = {
        "applies": True,
        "n_points": len(points),
        "box": {"low": list(fixed.input_low), "high": list(fixed.input_high)},
        "float": agreement(float_predict(network, points), points, labels),
        "fixed": agreement(fixed_predict(fixed, points), points, labels),
        "onnx": agreement(onnx_predict(onnx_model, points), points, labels),
    }
    below = [name for name in ("float", "fixed", "onnx") if report[name]["disagreements"]]
    report["exact"] = not below
    if below and not allow:
        details = "; ".join(
            f"{name}: {report[name]['disagreements']} wrong, e.g. {report[name]['first_disagreements'][:3]}"
            for name in below
        )
        raise ExportError(
            f"the network disagrees with the table on the finite input domain ({len(points)} points) — {details}; "
            f"retrain (python -m training repairs the domain) or pass {ALLOW_FLAG} to ship it anyway"
        )
    return report


def run_host_domain(runner: Path, model: FixedPointModel) -> IntArray:
    """The host runner's ids over the whole clamp box (``host_runner --domain lo0 hi0 ...``)."""
    box = [str(v) for pair in zip(model.input_low, model.input_high, strict=True) for v in pair]
    out = run([str(runner), "--domain", *box], timeout=600.0)
    return np.array(out.split(), dtype=np.int64)


def check_host(runner: Path, model: FixedPointModel, allow: bool = False) -> dict[str, Any]:
    """The compiled C kernel on the whole domain: identical to the reference, and against the table.

    Raises :class:`ExportError` when one id differs from the Python reference, or when the
    classifier disagrees with the table and ``allow`` is false.
    """
    reason = applies(model.input_names, model.output_names)
    if reason is not None:
        return {"applies": False, "why": reason}
    points, labels = model_domain(model)
    host = run_host_domain(runner, model)
    if len(host) != len(points):
        raise ExportError(f"host runner printed {len(host)} ids for a domain of {len(points)} points")
    reference = fixed_predict(model, points)
    differ = np.flatnonzero(host != reference)
    if len(differ):
        first = [{"inputs": points[i].tolist(), "c": int(host[i]), "python": int(reference[i])} for i in differ[:3]]
        raise ExportError(f"C kernel differs from the Python reference on {len(differ)} domain points: {first}")
    report: dict[str, Any] = {"applies": True, "n_points": len(points), "identical_to_reference": True}
    report.update(agreement(host, points, labels))
    if report["disagreements"] and not allow:
        raise ExportError(
            f"C kernel disagrees with the table on {report['disagreements']} of {len(points)} domain points, "
            f"e.g. {report['first_disagreements'][:3]}; pass {ALLOW_FLAG} to build it anyway"
        )
    return report
