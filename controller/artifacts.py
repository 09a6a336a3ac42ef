"""The artefacts a model leaves behind, owned in one place.

* the **file names** of every artefact, and the role the manifest gives each;
* the **model input names** (the observations a model may take, in raw units);
* the **manifest** (``manifest.json``): a typed :class:`Manifest`, read with :func:`read_manifest`,
  written atomically with :func:`write_manifest`, and the sha256 check of a listed file
  (:meth:`Manifest.verify`) that every policy runs before it trusts what it loads;
* the **dataset CSV** (``dataset.csv``) training leaves beside its model: one writer
  (:func:`format_dataset_csv`) and one reader (:func:`read_dataset_csv`); the format is set
  out above them.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from controller.errors import ModelError
from controller.files import write_json_atomic

# --- file names -------------------------------------------------------------------------------------

MODEL_FILENAME: Final = "model.json"
DATASET_FILENAME: Final = "dataset.csv"
ONNX_FILENAME: Final = "model.onnx"
FIXED_POINT_FILENAME: Final = "fixed_point.json"
MODEL_HEADER: Final = "pqlf_model.h"
KERNEL_HEADER: Final = "pqlf_infer.h"
KERNEL_SOURCE: Final = "pqlf_infer.c"
VECTORS_HEADER: Final = "pqlf_vectors.h"
"""Test vectors compiled into the QEMU image (a build file, not an artefact)."""
MANIFEST_FILENAME: Final = "manifest.json"
PERCEPTRON_DIR: Final = "perceptron"
"""Where a trained perceptron is looked for below an artefacts folder."""

ROLES: Final = {
    MODEL_FILENAME: "float model (input of the export)",
    DATASET_FILENAME: "labelled dataset: calibration (train) and accuracy (test)",
    ONNX_FILENAME: "ONNX model, opset 17, input clamping and scaling inside",
    FIXED_POINT_FILENAME: "fixed-point parameters, read by controller.fixed_point",
    MODEL_HEADER: "C header: model tables, dimensions, formats, class table",
    KERNEL_HEADER: "C kernel API",
    KERNEL_SOURCE: "C kernel: integer-only inference",
}
"""Every artefact the manifest lists, by file name, with its role."""

# --- model input names ------------------------------------------------------------------------------

RANGE_INPUTS: Final = ("left_cm", "front_cm", "right_cm")
"""The perceptron's inputs: the three sonar ranges, whole cm."""
PQLF_INPUTS: Final = (*RANGE_INPUTS, "goal_bearing_rad", "goal_distance_m")
"""The PQLF Q-network's inputs: the ranges, the goal's bearing (rad, clockwise +) and distance (m)."""

# --- the manifest -----------------------------------------------------------------------------------

MANIFEST_FORMAT: Final = "pqlf-manifest/1"
MANIFEST_ARTEFACTS: Final = "artefacts"
"""Key of the artefact list in ``manifest.json``."""


def sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _field(data: Mapping[str, Any], key: str, kind: type, where: str) -> Any:
    value = data.get(key)
    if not isinstance(value, kind) or isinstance(value, bool) != (kind is bool):
        raise ModelError(f"{where}: {key!r} must be a {kind.__name__}, got {value!r}")
    return value


@dataclass(frozen=True)
class ArtefactEntry:
    """One listed file: its path relative to the manifest's folder (POSIX), role, sha256 and size."""

    path: str
    role: str
    sha256: str
    bytes: int

    @classmethod
    def of(cls, file: Path, root: Path, role: str) -> ArtefactEntry:
        """The entry of ``file``: path relative to ``root`` when inside it, else the bare name."""
        try:
            shown = file.resolve().relative_to(root.resolve()).as_posix()
        except ValueError:
            shown = file.name
        return cls(shown, role, sha256_file(file), file.stat().st_size)

    @classmethod
    def from_dict(cls, data: Any, where: str) -> ArtefactEntry:
        """Raises :class:`ModelError` for a missing field, a bad sha256 or a path leaving the folder."""
        if not isinstance(data, dict):
            raise ModelError(f"{where}: not an object")
        path = _field(data, "path", str, where)
        pure = PurePosixPath(path)
        if not path or pure.is_absolute() or ".." in pure.parts:
            raise ModelError(f"{where}: path {path!r} must be relative and inside the manifest's folder")
        digest = _field(data, "sha256", str, where)
        if len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
            raise ModelError(f"{where}: sha256 {digest!r} is not 64 lower-case hex digits")
        return cls(path, _field(data, "role", str, where), digest, _field(data, "bytes", int, where))

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path, "role": self.role, "sha256": self.sha256, "bytes": self.bytes}


@dataclass(frozen=True)
class ModelInfo:
    """The model the artefacts were made from: sha256 of its ``model.json``, kind, layer sizes."""

    sha256: str = ""
    kind: str | None = None
    layer_sizes: tuple[int, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"sha256": self.sha256, "kind": self.kind, "layer_sizes": list(self.layer_sizes)}


@dataclass(frozen=True)
class Manifest:
    """``manifest.json``: every artefact, the model, its training seed and config, accuracy, formats, sizes.

    Plain values only (no time, no host path outside the artefact folder): the same inputs give
    the same bytes. ``accuracy``, ``fixed_point`` and ``firmware`` are reports whose shape their
    writers own; the artefact list is what readers rely on and is checked field by field.
    """

    artefacts: tuple[ArtefactEntry, ...]
    model: ModelInfo = ModelInfo()
    training: Mapping[str, Any] = field(default_factory=dict)
    accuracy: Mapping[str, Any] = field(default_factory=dict)
    fixed_point: Mapping[str, Any] = field(default_factory=dict)
    firmware: Mapping[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dict (artefacts sorted by path)."""
        return {
            "format": MANIFEST_FORMAT,
            "model": self.model.to_dict(),
            "training": dict(self.training),
            MANIFEST_ARTEFACTS: [e.to_dict() for e in sorted(self.artefacts, key=lambda e: e.path)],
            "accuracy": dict(self.accuracy),
            "fixed_point": dict(self.fixed_point),
            "firmware": None if self.firmware is None else dict(self.firmware),
        }

    @classmethod
    def from_dict(cls, data: Any, where: str) -> Manifest:
        """Raises :class:`ModelError` for another format, a missing artefact list or a bad entry."""
        if not isinstance(data, dict):
            raise ModelError(f"{where}: not a JSON object")
        if data.get("format") != MANIFEST_FORMAT:
            raise ModelError(f"{where}: format {data.get('format')!r}, expected {MANIFEST_FORMAT!r}")
        entries = data.get(MANIFEST_ARTEFACTS)
        if not isinstance(entries, list):
            raise ModelError(f"{where}: no {MANIFEST_ARTEFACTS!r} list")
        artefacts = tuple(
            ArtefactEntry.from_dict(e, f"{where}: {MANIFEST_ARTEFACTS}[{i}]") for i, e in enumerate(entries)
        )
        model = _section(data, "model", where)
        info = ModelInfo(str(model.get("sha256") or ""), model.get("kind"), tuple(model.get("layer_sizes") or ()))
        return cls(
            artefacts,
            info,
            _section(data, "training", where),
            _section(data, "accuracy", where),
            _section(data, "fixed_point", where),
            _section(data, "firmware", where) if data.get("firmware") is not None else None,
        )

    def files(self, root: Path) -> list[Path]:
        """The listed files that exist below ``root`` (the manifest's folder)."""
        return [root / e.path for e in self.artefacts if (root / e.path).is_file()]

    def entry_for(self, file: Path, root: Path) -> ArtefactEntry | None:
        """The entry that lists ``file`` (a path below ``root``), or ``None``."""
        target = file.resolve()
        return next((e for e in self.artefacts if (root / e.path).resolve() == target), None)

    def verify(self, file: Path, root: Path) -> None:
        """Refuse ``file`` when it is listed and its sha256 is not the listed one.

        Raises :class:`ModelError` naming the file (an artefact changed or corrupted after export).
        """
        entry = self.entry_for(file, root)
        if entry is None:
            return
        try:
            actual = sha256_file(file)
        except OSError as error:
            raise ModelError(f"cannot read {file} to check its sha256: {error}") from error
        if actual != entry.sha256:
            raise ModelError(
                f"{file}: sha256 {actual[:16]}… differs from {root / MANIFEST_FILENAME} ({entry.sha256[:16]}…); "
                "the file changed after export: re-export it"
            )

    def cortex_sizes(self, cpu: str) -> Mapping[str, Any] | None:
        """``firmware.cortex.<cpu>`` (flash and RAM figures), ``None`` when the export measured none."""
        cortex = (self.firmware or {}).get("cortex") or {}
        sizes = cortex.get(cpu)
        return sizes if isinstance(sizes, dict) else None


def _section(data: Mapping[str, Any], key: str, where: str) -> dict[str, Any]:
    value = data.get(key) or {}
    if not isinstance(value, dict):
        raise ModelError(f"{where}: {key!r} must be an object")
    return value


def manifest_path(folder: Path) -> Path:
    """``manifest.json`` of an artefacts folder (or of the folder holding a given file)."""
    return (folder if folder.is_dir() else folder.parent) / MANIFEST_FILENAME


def read_manifest(folder: Path) -> Manifest | None:
    """The manifest of ``folder`` (see :func:`manifest_path`); ``None`` when there is none.

    Raises :class:`ModelError` when it exists but cannot be read or is malformed: a manifest
    that cannot vouch for the artefacts is refused, never ignored.
    """
    path = manifest_path(folder)
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ModelError(f"cannot read manifest {path}: {error}") from error
    return Manifest.from_dict(data, str(path))


def write_manifest(folder: Path, manifest: Manifest) -> Path:
    """Write ``folder/manifest.json`` atomically, as canonical JSON; returns its path."""
    return write_json_atomic(folder / MANIFEST_FILENAME, manifest.to_dict())


def verify_artefact(file: Path, folder: Path) -> Path:
    """``file`` after checking it against the manifest of ``folder`` (when there is one); raises :class:`ModelError`."""
    manifest = read_manifest(folder)
    if manifest is not None:
        manifest.verify(file, manifest_path(folder).parent)
    return file


# --- the dataset CSV --------------------------------------------------------------------------------
#
# Format of ``dataset.csv`` (UTF-8, LF, one header line):
#
#     split,<input name 1>,…,<input name n>,label
#     train,12,55,3,4
#     test,80,7,91,1
#
# ``split`` is ``train`` or ``test`` (rows in dataset order); inputs are numbers in the model's input
# units (whole numbers without a decimal point); ``label`` is the class id. Export calibrates on the
# ``train`` rows and measures accuracy on the ``test`` rows.

FloatRows = NDArray[np.float64]
Labels = NDArray[np.int64]


@dataclass(frozen=True)
class LabelledSplit:
    """Train and test inputs (float, raw units) and labels."""

    x_train: FloatRows
    y_train: Labels
    x_test: FloatRows
    y_test: Labels

    @property
    def x_all(self) -> FloatRows:
        return np.concatenate([self.x_train, self.x_test])


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else repr(float(value))


def format_dataset_csv(
    input_names: Sequence[str], x_train: FloatRows, y_train: Labels, x_test: FloatRows, y_test: Labels
) -> str:
    """The CSV text of a split (whole numbers are written without a decimal point)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["split", *input_names, "label"])
    for split, xs, ys in (("train", x_train, y_train), ("test", x_test, y_test)):
        for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
            writer.writerow([split, *(_number(v) for v in x), int(y)])
    return out.getvalue()


def read_dataset_csv(path: Path, input_names: Sequence[str]) -> LabelledSplit:
    """Read ``dataset.csv``; raises :class:`ModelError` when it is missing or does not fit the model."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ModelError(f"cannot read dataset {path}: {error}") from error
    rows = list(csv.reader(io.StringIO(text)))
    expected = ["split", *input_names, "label"]
    if not rows or rows[0] != expected:
        raise ModelError(f"{path}: header must be {','.join(expected)}")
    parts: dict[str, tuple[list[list[float]], list[int]]] = {"train": ([], []), "test": ([], [])}
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(expected) or row[0] not in parts:
            raise ModelError(f"{path}:{number}: expected {len(expected)} fields starting with train or test")
        try:
            parts[row[0]][0].append([float(v) for v in row[1:-1]])
            parts[row[0]][1].append(int(row[-1]))
        except ValueError as error:
            raise ModelError(f"{path}:{number}: {error}") from error
    (x_train, y_train), (x_test, y_test) = (_arrays(parts[name], len(input_names)) for name in ("train", "test"))
    if len(y_test) == 0:
        raise ModelError(f"{path}: no test rows")
    return LabelledSplit(x_train, y_train, x_test, y_test)


def _arrays(part: tuple[list[list[float]], list[int]], n_inputs: int) -> tuple[FloatRows, Labels]:
    xs, ys = part
    return np.array(xs, dtype=np.float64).reshape(-1, n_inputs), np.array(ys, dtype=np.int64)
