"""The export pipeline as a library: a trained model folder → ONNX, fixed-point parameters, C, manifest.

``python -m export`` is its command line; the evaluation calls :func:`quantize_for_export` and
:func:`sample_agreement` directly."""

from __future__ import annotations

import hashlib
import logging
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from controller.artifacts import ONNX_FILENAME
from controller.errors import ExportError
from controller.files import write_bytes_atomic, write_json_atomic, write_text_atomic
from controller.fixed_point import FIXED_POINT_FILENAME, FixedPointModel
from controller.mlp import MODEL_FILENAME, DenseReluNetwork, layer_sizes
from controller.units import round_half_away
from export.arm import ARM_CFLAGS, CPUS, toolchain_version
from export.build import boundary_vectors, build_cortex, clamp_edge_vectors, prepare_sources
from export.c_codegen import KERNEL_HEADER, KERNEL_SOURCE, MODEL_HEADER, model_header, static_source
from export.cmac_build import cmac_figures
from export.controller_cost import controller_figures
from export.dataset_file import DATASET_FILENAME, LabelledSplit, read_dataset_csv
from export.domain_check import check_export, fixed_outputs
from export.manifest import MANIFEST_FILENAME, build_manifest
from export.onnx_export import onnx_bytes, parity
from export.quantize import quantize, units_per_input

log = logging.getLogger("export")

ONNX_TOLERANCE: Final = 1e-5
CALIBRATION_SAMPLES: Final = 20_000
"""Without a dataset (the Q-network) the activations are calibrated on this many uniform states."""
CALIBRATION_SEED: Final = 0
AGREEMENT_SAMPLES: Final = 100_000
"""Uniform states the float/fixed agreement is measured on (a step of 0.001 %; vectorised, ~1 s)."""
AGREEMENT_SEED: Final = 1
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ExportResult:
    manifest: dict[str, Any]
    files: dict[str, Path]


def integer_rows(network: DenseReluNetwork, x: FloatArray) -> list[list[int]]:
    """Float-unit rows in the fixed-point model's integer units (``controller.units``, ties away from zero).

    Raises :class:`ExportError` when an input that is already integral in the firmware (a whole-cm
    range) is fractional: its float and fixed-point results would not be comparable.
    """
    per_unit = units_per_input(network)
    whole = per_unit == 1.0
    if not np.all(x[:, whole] == np.floor(x[:, whole])):
        raise ExportError("the fixed-point path takes whole-number ranges; the dataset has fractional values")
    return [[round_half_away(v) for v in row] for row in (x * per_unit).tolist()]


def uniform_inputs(network: DenseReluNetwork, n: int, seed: int) -> FloatArray:
    """A seeded uniform sample of the trained input box, in the float model's units."""
    sample: FloatArray = np.random.default_rng(seed).uniform(
        network.input_low, network.input_high, (n, network.n_inputs)
    )
    return sample


def sample_agreement(network: DenseReluNetwork, fixed: FixedPointModel) -> dict[str, Any]:
    """Float vs fixed point on a seeded uniform sample of the integer box: argmax agreement and output error.

    Where the float top-two margin exceeds twice the largest output error, the argmax cannot flip:
    ``agreement_beyond_margin`` checks that.
    """
    rng = np.random.default_rng(AGREEMENT_SEED)
    low, high = np.array(fixed.input_low), np.array(fixed.input_high)
    ints = rng.integers(low, high + 1, size=(AGREEMENT_SAMPLES, len(low)))
    expected = network.forward(ints / units_per_input(network))
    got = fixed_outputs(fixed, ints).astype(np.float64) * fixed.output_scale
    error = float(np.max(np.abs(got - expected)))
    top2 = np.sort(expected, axis=1)[:, -2:]
    clear = top2[:, 1] - top2[:, 0] > 2 * error
    same = got.argmax(axis=1) == expected.argmax(axis=1)
    return {
        "n": AGREEMENT_SAMPLES,
        "seed": AGREEMENT_SEED,
        "float_fixed_agreement": float(np.mean(same)),
        "max_abs_output_diff": error,
        "n_beyond_margin": int(clear.sum()),
        "agreement_beyond_margin": float(np.mean(same[clear])) if clear.any() else None,
    }


def evaluate(network: DenseReluNetwork, fixed: FixedPointModel, data: LabelledSplit | None) -> dict[str, Any]:
    """Float and fixed-point accuracy and agreement on the test split, the boundary set and a uniform sample."""
    result: dict[str, Any] = {}
    if data is not None:
        float_pred = network.predict(data.x_test)
        fixed_pred = np.array([fixed.predict(row) for row in integer_rows(network, data.x_test)], dtype=np.int64)
        result.update(
            n_test=len(data.y_test),
            float_test_accuracy=float(np.mean(float_pred == data.y_test)),
            fixed_test_accuracy=float(np.mean(fixed_pred == data.y_test)),
            float_fixed_agreement=float(np.mean(float_pred == fixed_pred)),
        )
    else:
        result.update(n_test=0, float_test_accuracy=None, fixed_test_accuracy=None, float_fixed_agreement=None)
    if network.n_inputs <= 4:
        boundary = boundary_vectors(network.n_inputs)
        float_b = network.predict(np.array(boundary, dtype=np.float64))
        fixed_b = np.array([fixed.predict(v) for v in boundary])
        result["boundary_float_fixed_agreement"] = float(np.mean(float_b == fixed_b))
    result["uniform_sample"] = sample_agreement(network, fixed)
    return result


def onnx_check(
    model: bytes, network: DenseReluNetwork, fixed: FixedPointModel, data: LabelledSplit | None
) -> dict[str, Any]:
    """Parity on the test split, or on the boundary set / a uniform sample plus the clamp edges.

    Raises :class:`ExportError` beyond tolerance.
    """
    if data is not None:
        inputs, where = data.x_test, "test split"
    elif network.n_inputs <= 4:
        inputs, where = np.array(boundary_vectors(network.n_inputs), dtype=np.float64), "boundary set"
    else:
        edges = np.array(clamp_edge_vectors(fixed, n_random=0), dtype=np.float64) / units_per_input(network)
        inputs = np.concatenate([uniform_inputs(network, 2500, seed=0), edges])
        where = "uniform sample of the trained range (2500) and the clamp edges"
    check = parity(model, network, inputs)
    check["on"] = where
    check["tolerance"] = ONNX_TOLERANCE
    if check["max_rel_diff"] > ONNX_TOLERANCE or not check["argmax_identical"]:
        raise ExportError(f"ONNX model disagrees with the float model: {check}")
    return check


def firmware_sizes(out: Path) -> dict[str, Any]:
    """Cross-compile the exported kernel for each CPU in a scratch folder and measure it; with it the whole
    controller (``export.controller_cost``) and the AES-CMAC the secured links will add (``export.cmac_build``)."""
    with tempfile.TemporaryDirectory(prefix="pqlf-fw-") as scratch:
        work = Path(scratch)
        src = prepare_sources(out, work / "src")
        cortex = {cpu: build_cortex(src, work, cpu) for cpu in CPUS}
        controller = controller_figures(out, work / "controller")
        cmac = cmac_figures(work / "cmac")
    for sizes in cortex.values():
        sizes.pop("object", None)
    firmware = {"toolchain": toolchain_version(), "cflags": [*ARM_CFLAGS, "-mcpu=<cpu>"], "cortex": cortex}
    return firmware | {"controller": controller, "cmac": cmac}


def quantize_for_export(network: DenseReluNetwork, data: LabelledSplit | None, model_sha: str) -> FixedPointModel:
    """Calibrate on the training split, or (no dataset: the Q-network) on a seeded uniform sample of the box."""
    if data is not None:
        fixed, _ = quantize(network, data.x_train, model_sha256=model_sha)
        return fixed
    sample = uniform_inputs(network, CALIBRATION_SAMPLES, CALIBRATION_SEED)
    source = f"uniform sample of the input box, n={CALIBRATION_SAMPLES}, seed {CALIBRATION_SEED}"
    fixed, _ = quantize(network, sample, model_sha256=model_sha, calibration=source)
    return fixed


def export_model(
    model_dir: Path,
    out: Path,
    dataset: Path | None = None,
    with_firmware: bool = True,
    allow_domain_disagreement: bool = False,
) -> ExportResult:
    """Write every artefact into ``out`` and return the manifest; raises :class:`PqlfError` subclasses.

    A classifier of the ranges that disagrees with the table on one input of its finite domain
    (``export.domain_check``) is refused before anything is written, unless ``allow_domain_disagreement``.
    """
    model_file = model_dir / MODEL_FILENAME if model_dir.is_dir() else model_dir
    network = DenseReluNetwork.load(model_file)
    model_sha = hashlib.sha256(model_file.read_bytes()).hexdigest()
    if dataset is None and (model_file.parent / DATASET_FILENAME).is_file():
        dataset = model_file.parent / DATASET_FILENAME
    data = read_dataset_csv(dataset, list(network.input_names)) if dataset is not None else None

    fixed = quantize_for_export(network, data, model_sha)
    onnx_model = onnx_bytes(network, model_sha)
    domain = check_export(network, fixed, onnx_model, allow_domain_disagreement)
    files = {"model.json": model_file}
    if dataset is not None:
        files["dataset.csv"] = dataset
    files[ONNX_FILENAME] = write_bytes_atomic(out / ONNX_FILENAME, onnx_model)
    files[FIXED_POINT_FILENAME] = fixed.save(out / FIXED_POINT_FILENAME)
    files[MODEL_HEADER] = write_text_atomic(out / MODEL_HEADER, model_header(fixed))
    for name in (KERNEL_HEADER, KERNEL_SOURCE):
        files[name] = write_text_atomic(out / name, static_source(name))

    accuracy = evaluate(network, fixed, data)
    accuracy["onnx_parity"] = onnx_check(onnx_model, network, fixed, data)
    accuracy["domain"] = domain
    fixed_dict = fixed.to_dict()
    fixed_summary = {
        "number_format": fixed_dict["number_format"],
        "calibration": fixed.metadata["calibration"],
        "output_scale": fixed.output_scale,
        "input_names": list(fixed.input_names),
        "inputs": fixed.metadata["inputs"],
        "input_low": list(fixed.input_low),
        "input_high": list(fixed.input_high),
        "layers": [
            {"multiplier": layer.multiplier, "shift": layer.shift, **report}
            for layer, report in zip(fixed.layers, fixed.metadata["layers"], strict=True)
        ],
    }
    firmware = firmware_sizes(out) if with_firmware else None
    manifest = build_manifest(
        root=out,
        files=files,
        model_metadata=network.metadata,
        model_sha256=model_sha,
        layer_sizes=list(layer_sizes(network)),
        accuracy=accuracy,
        fixed_point=fixed_summary,
        firmware=firmware,
    )
    files[MANIFEST_FILENAME] = write_json_atomic(out / MANIFEST_FILENAME, manifest)
    return ExportResult(manifest, files)
