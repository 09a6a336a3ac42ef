"""``manifest.json``: every artefact with role and sha256, training seed and config, accuracies, sizes.

Built from plain values only (no time, no host paths outside the artefact folder), so the same
inputs give the same bytes.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Final

from controller.policies import MANIFEST_ARTEFACTS, MANIFEST_FILENAME

MANIFEST_FORMAT: Final = "pqlf-manifest/1"
__all__ = [
    "MANIFEST_ARTEFACTS",
    "MANIFEST_FILENAME",
    "MANIFEST_FORMAT",
    "ROLES",
    "artefact_entry",
    "build_manifest",
    "sha256_file",
]

ROLES: Final = {
    "model.json": "float model (input of the export)",
    "dataset.csv": "labelled dataset: calibration (train) and accuracy (test)",
    "model.onnx": "ONNX model, opset 17, input clamping and scaling inside",
    "fixed_point.json": "fixed-point parameters, read by controller.fixed_point",
    "pqlf_model.h": "C header: model tables, dimensions, formats, class table",
    "pqlf_infer.h": "C kernel API",
    "pqlf_infer.c": "C kernel: integer-only inference",
}


def sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def artefact_entry(path: Path, root: Path, role: str) -> dict[str, Any]:
    """Path relative to ``root`` when inside it (else the bare name), role, sha256 and size."""
    try:
        shown = path.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        shown = path.name
    return {"path": shown, "role": role, "sha256": sha256_file(path), "bytes": path.stat().st_size}


def build_manifest(
    *,
    root: Path,
    files: Mapping[str, Path],
    model_metadata: Mapping[str, Any],
    model_sha256: str,
    layer_sizes: list[int],
    accuracy: Mapping[str, Any],
    fixed_point: Mapping[str, Any],
    firmware: Mapping[str, Any] | None,
) -> dict[str, Any]:
    """The manifest as a JSON-ready dict; ``files`` maps a role key of :data:`ROLES` to a file."""
    artefacts = [artefact_entry(path, root, ROLES[key]) for key, path in files.items()]
    return {
        "format": MANIFEST_FORMAT,
        "model": {
            "sha256": model_sha256,
            "kind": model_metadata.get("kind"),
            "layer_sizes": layer_sizes,
        },
        "training": {
            "seed": model_metadata.get("seed"),
            "config": model_metadata.get("config"),
        },
        MANIFEST_ARTEFACTS: sorted(artefacts, key=lambda entry: str(entry["path"])),  # the controller reads it
        "accuracy": dict(accuracy),
        "fixed_point": dict(fixed_point),
        "firmware": None if firmware is None else dict(firmware),
    }
