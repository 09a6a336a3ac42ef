"""``manifest.json`` as export builds it: every artefact with role and sha256, seed and config, accuracies, sizes.

The format (and its reader) is :class:`controller.artifacts.Manifest`; this module only fills it in
from what the export produced. Built from plain values only (no time, no host paths outside the
artefact folder), so the same inputs give the same bytes.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from controller.artifacts import (
    MANIFEST_ARTEFACTS,
    MANIFEST_FILENAME,
    MANIFEST_FORMAT,
    ROLES,
    ArtefactEntry,
    Manifest,
    ModelInfo,
    sha256_file,
)

__all__ = [
    "MANIFEST_ARTEFACTS",
    "MANIFEST_FILENAME",
    "MANIFEST_FORMAT",
    "ROLES",
    "build_manifest",
    "sha256_file",
]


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
    """The manifest as a JSON-ready dict; ``files`` maps a file name of :data:`ROLES` to a file."""
    manifest = Manifest(
        artefacts=tuple(ArtefactEntry.of(path, root, ROLES[key]) for key, path in files.items()),
        model=ModelInfo(model_sha256, model_metadata.get("kind"), tuple(layer_sizes)),
        training={"seed": model_metadata.get("seed"), "config": model_metadata.get("config")},
        accuracy=accuracy,
        fixed_point=fixed_point,
        firmware=firmware,
    )
    return manifest.to_dict()
