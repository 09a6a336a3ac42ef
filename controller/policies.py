"""Policy backends behind one interface: observation in, class id (0..7) out.

A policy is pure decision logic: it never touches a port, never sees a stale
or implausible reading (the controller stops before asking), and never decides
the mode — the controller arbitrates (see ``controller.goal``).

Backends (``make_policy`` names): ``table``, the seven-case table itself; ``mlp``, the float model
(``controller.mlp.DenseReluNetwork``, numpy); ``fixed``, the fixed-point integer reference
(``controller.fixed_point``), what the firmware runs, the default; ``onnx``, the exported ONNX graph on
onnxruntime, one thread, sequential.

Model inputs are picked by name from the observation, in raw units: ``left_cm``, ``front_cm``,
``right_cm``, ``goal_bearing_rad``, ``goal_distance_m`` (the perceptron uses the first three; a PQLF
Q-network all five). The fixed-point model names its inputs in integer units instead
(``goal_bearing_mrad``, ``goal_distance_cm``; see ``controller.units``), and its policy converts them.
"""

from __future__ import annotations

import abc
import json
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Final, NamedTuple

import numpy as np

from controller.artifacts import FIXED_POINT_FILENAME, MODEL_FILENAME, PERCEPTRON_DIR, read_manifest, verify_artefact
from controller.artifacts import PQLF_INPUTS as PQLF_INPUTS
from controller.artifacts import RANGE_INPUTS as RANGE_INPUTS
from controller.errors import ModelError
from controller.fixed_point import FixedPointModel
from controller.goal import ANGLE_PER_RAD, MM_PER_M, div_round, table_class
from controller.mlp import DenseReluNetwork
from controller.steering import DEFAULT_THRESHOLD_CM, NUM_CLASSES
from controller.units import from_integer_name, to_integer

DEFAULT_MODEL_DIR: Final = Path("build/artifacts")
POLICY_NAMES: Final = ("table", "mlp", "fixed", "onnx")
DEFAULT_POLICY: Final = "fixed"


class PolicyInput(NamedTuple):
    """What a policy sees on one tick (only good data ever gets here)."""

    ranges_cm: tuple[int, int, int]
    """(left, front, right), whole cm."""
    goal_bearing_rad: float
    """Goal direction relative to the heading, clockwise-positive, (−π, π]; 0 when unknown."""
    goal_distance_m: float
    """E, metres; 0 when unknown."""
    goal_bearing_units: int | None = None
    """The same bearing in the integer geometry's unit (1e-4 rad, ``controller.goal``), when the
    controller computed it; the ``fixed`` policy converts this one, exactly as the C step does."""
    goal_distance_mm: int | None = None
    """The same distance in whole mm from the integer geometry, when the controller computed it."""


INPUT_GETTERS: Final[dict[str, Callable[[PolicyInput], float]]] = {
    "left_cm": lambda obs: obs.ranges_cm[0],
    "front_cm": lambda obs: obs.ranges_cm[1],
    "right_cm": lambda obs: obs.ranges_cm[2],
    "goal_bearing_rad": lambda obs: obs.goal_bearing_rad,
    "goal_distance_m": lambda obs: obs.goal_distance_m,
}
"""Model input name → how to read it from the observation (names: ``controller.artifacts``)."""

EXACT_GETTERS: Final[dict[str, tuple[Callable[[PolicyInput], int | None], int]]] = {
    "goal_bearing_rad": (lambda obs: obs.goal_bearing_units, ANGLE_PER_RAD),
    "goal_distance_m": (lambda obs: obs.goal_distance_mm, MM_PER_M),
}
"""Float input → (its integer-geometry value, that value's steps per SI unit). The float
(``units / 10000``) cannot carry a tie exactly: ``lround(rad * 1000)`` of it rounds 48 of the
62,831 bearings in (−π, π) and 143 of the distances up to 30 m differently from ``div_round``."""


def _getters(names: Sequence[str]) -> tuple[Callable[[PolicyInput], float], ...]:
    unknown = [name for name in names if name not in INPUT_GETTERS]
    if unknown:
        raise ModelError(f"model inputs {unknown} are not known observations (known: {sorted(INPUT_GETTERS)})")
    return tuple(INPUT_GETTERS[name] for name in names)


def _check_outputs(n_outputs: int, what: str) -> None:
    if n_outputs != NUM_CLASSES:
        raise ModelError(f"{what} has {n_outputs} outputs, the table has {NUM_CLASSES} classes")


class Policy(abc.ABC):
    """One decision per tick: the class id 0..7 for an observation."""

    name: str = "policy"

    @abc.abstractmethod
    def decide(self, obs: PolicyInput) -> int:
        """The class id (0..7) for ``obs``; may raise only on a programming error."""


class TablePolicy(Policy):
    """The seven-case table: blocked when strictly below ``threshold_cm``."""

    name = "table"

    def __init__(self, threshold_cm: float = DEFAULT_THRESHOLD_CM) -> None:
        if not (math.isfinite(threshold_cm) and threshold_cm > 0):
            raise ValueError(f"threshold must be finite and positive, got {threshold_cm}")
        self.threshold_cm = threshold_cm

    def decide(self, obs: PolicyInput) -> int:
        left, front, right = obs.ranges_cm
        return table_class(left, front, right, self.threshold_cm)


class FloatMlpPolicy(Policy):
    """The float model on numpy; inputs chosen by the model's ``input_names``."""

    name = "mlp"

    def __init__(self, network: DenseReluNetwork) -> None:
        _check_outputs(network.n_outputs, "the float model")
        self.network = network
        self._getters = _getters(network.input_names)

    def decide(self, obs: PolicyInput) -> int:
        x = np.array([get(obs) for get in self._getters], dtype=np.float64)
        return int(self.network.predict(x))


IntGetter = Callable[[PolicyInput], int]
"""Reads one integer model input from the observation."""


def integer_getter(float_name: str, per_unit: int, low: int, high: int) -> IntGetter:
    """Observation → the input in its integer unit, clamped to ``[low, high]``.

    From the controller's integer geometry when the observation has it (``div_round``, the C
    step's arithmetic), else from the float (``to_integer``: training, tests, recorded floats).
    """
    get = INPUT_GETTERS[float_name]
    if float_name not in EXACT_GETTERS:
        return lambda obs: to_integer(get(obs), per_unit, low, high)
    get_exact, steps_per_unit = EXACT_GETTERS[float_name]

    def getter(obs: PolicyInput) -> int:
        exact = get_exact(obs)
        if exact is None:
            return to_integer(get(obs), per_unit, low, high)
        return min(max(div_round(exact * per_unit, steps_per_unit), low), high)

    return getter


def _integer_getters(model: FixedPointModel) -> tuple[IntGetter, ...]:
    """One converter per fixed-point input: observation → integer unit, clamped to the model's box."""
    getters = []
    for name, low, high in zip(model.input_names, model.input_low, model.input_high, strict=True):
        entry = from_integer_name(name)
        if entry is None:
            raise ModelError(f"fixed-point input {name!r} has no integer unit (see controller.units); re-export it")
        getters.append(integer_getter(entry.float_name, entry.per_unit, low, high))
    return tuple(getters)


class FixedPointPolicy(Policy):
    """The integer reference: exactly what the C kernel computes.

    A model of the three ranges (the perceptron; also one without input names) is asked through
    ``classify_cm``, as the firmware's ``pqlf_classify_cm``. Any other model (the PQLF Q-network)
    takes its inputs by their integer names: bearing and distance become mrad and cm, rounded half
    away from zero and clamped to the model's box — from the controller's integer geometry
    (1e-4 rad, mm) by ``div_round`` when the observation carries it, as the C step does before
    ``pqlf_classify_goal``, else from the floats (``controller.units.to_integer``). Raises
    :class:`ModelError` for a model whose inputs or outputs do not fit.
    """

    name = "fixed"

    def __init__(self, model: FixedPointModel) -> None:
        _check_outputs(model.n_outputs, "the fixed-point model")
        self.model = model
        self._classify = model.classify_cm
        self._predict = model.predict
        ranges_only = model.classifies_ranges
        if not (ranges_only or model.input_names):
            raise ModelError(f"the fixed-point model has {model.n_inputs} inputs and names none of them")
        self._getters: tuple[IntGetter, ...] | None = None if ranges_only else _integer_getters(model)

    def decide(self, obs: PolicyInput) -> int:
        if self._getters is None:
            left, front, right = obs.ranges_cm
            return self._classify(left, front, right)
        return self._predict([get(obs) for get in self._getters])


_ONNX_DTYPES: Final[dict[str, type[np.floating[Any]]]] = {
    "tensor(float)": np.float32,
    "tensor(double)": np.float64,
}


class OnnxPolicy(Policy):
    """The exported ONNX graph on onnxruntime: one thread, sequential, ``[1, n]`` in raw units.

    The input is fed in the graph's own element type (float32 or float64).

    The input order is the model's metadata ``input_names`` (a JSON list or
    comma-separated) when present, otherwise the ranges (3 inputs) or the PQLF
    observation (5 inputs). Raises :class:`ModelError` when the file cannot be
    loaded or its shape does not fit.
    """

    name = "onnx"

    def __init__(self, path: str | os.PathLike[str]) -> None:
        import onnxruntime as ort  # heavy: only when this backend is chosen

        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        try:
            self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as error:  # onnxruntime raises its own untyped errors
            raise ModelError(f"cannot load ONNX model {path}: {error}") from error
        graph_input = self.session.get_inputs()[0]
        self.input_name: str = graph_input.name
        n_inputs = graph_input.shape[-1]
        if not isinstance(n_inputs, int):
            raise ModelError(f"ONNX input {self.input_name} has no fixed width: shape {graph_input.shape}")
        names = self._input_names(n_inputs)
        self._getters = _getters(names)
        output_shape = self.session.get_outputs()[0].shape
        if isinstance(output_shape[-1], int):
            _check_outputs(output_shape[-1], "the ONNX model")
        dtype = _ONNX_DTYPES.get(graph_input.type)
        if dtype is None:
            raise ModelError(f"ONNX input type {graph_input.type} is not float or double")
        self._x = np.zeros((1, n_inputs), dtype=dtype)
        self._feed = {self.input_name: self._x}

    def _input_names(self, n_inputs: int) -> tuple[str, ...]:
        meta: dict[str, str] = dict(self.session.get_modelmeta().custom_metadata_map)
        text = meta.get("input_names")
        if text:
            try:
                parsed: Any = json.loads(text)
            except json.JSONDecodeError:
                parsed = [part.strip() for part in text.split(",")]
            names = tuple(str(name) for name in parsed)
        elif n_inputs in (len(RANGE_INPUTS), len(PQLF_INPUTS)):
            names = RANGE_INPUTS if n_inputs == len(RANGE_INPUTS) else PQLF_INPUTS
        else:
            raise ModelError(f"ONNX model takes {n_inputs} inputs and names none of them")
        if len(names) != n_inputs:
            raise ModelError(f"ONNX metadata names {len(names)} inputs, the graph takes {n_inputs}")
        return names

    def decide(self, obs: PolicyInput) -> int:
        row = self._x[0]
        for index, get in enumerate(self._getters):
            row[index] = get(obs)
        logits = self.session.run(None, self._feed)[0]
        return int(np.argmax(logits[0]))


# --- choosing and loading ----------------------------------------------------------------------


def manifest_artefacts(folder: Path) -> list[Path]:
    """The existing files that ``folder/manifest.json`` lists (empty without a manifest).

    Raises :class:`ModelError` when the manifest exists but is unreadable or malformed.
    """
    manifest = read_manifest(folder) if folder.is_dir() else None
    return [] if manifest is None else manifest.files(folder)


def find_float_model(model_dir: Path) -> Path:
    """``model.json``: given directly, inside ``model_dir`` or ``model_dir/perceptron``, or named by the manifest."""
    for candidate in (model_dir, model_dir / MODEL_FILENAME, model_dir / PERCEPTRON_DIR / MODEL_FILENAME):
        if candidate.is_file():
            return candidate
    listed = [path for path in manifest_artefacts(model_dir) if path.name == MODEL_FILENAME]
    if listed:
        return listed[0]
    raise ModelError(f"no float model ({MODEL_FILENAME}) in {model_dir} or {model_dir / PERCEPTRON_DIR}")


def find_onnx_model(model_dir: Path) -> Path:
    """An ``.onnx`` file: given directly, named by ``manifest.json``, or the only one there."""
    if model_dir.is_file():
        return model_dir
    listed = [path for path in manifest_artefacts(model_dir) if path.suffix == ".onnx"]
    if listed:
        return listed[0]
    found = sorted(model_dir.glob("*.onnx")) + sorted(model_dir.glob("*/*.onnx"))
    if len(found) == 1:
        return found[0]
    raise ModelError(f"expected one .onnx model in {model_dir}, found {[str(p) for p in found]}")


def find_fixed_point_model(model_dir: Path) -> Path:
    for candidate in (model_dir, model_dir / FIXED_POINT_FILENAME):
        if candidate.is_file():
            return candidate
    raise ModelError(f"no fixed-point model ({FIXED_POINT_FILENAME}) in {model_dir}")


def make_policy(
    name: str = DEFAULT_POLICY,
    model_dir: str | os.PathLike[str] = DEFAULT_MODEL_DIR,
    *,
    threshold_cm: float = DEFAULT_THRESHOLD_CM,
) -> Policy:
    """The policy called ``name`` (one of :data:`POLICY_NAMES`), its model read from ``model_dir``.

    ``model_dir`` is the artefacts folder (or a model file). When its folder has a ``manifest.json``
    that lists the model file, the file's sha256 must be the listed one. Raises ``ValueError``
    for an unknown name and :class:`ModelError` when the model is missing, unfit, or not the
    file the manifest lists (the error names the file).
    """
    folder = Path(model_dir)
    if name == "table":
        return TablePolicy(threshold_cm)
    if name == "mlp":
        return FloatMlpPolicy(DenseReluNetwork.load(verify_artefact(find_float_model(folder), folder)))
    if name == "fixed":
        return FixedPointPolicy(FixedPointModel.load(verify_artefact(find_fixed_point_model(folder), folder)))
    if name == "onnx":
        return OnnxPolicy(verify_artefact(find_onnx_model(folder), folder))
    raise ValueError(f"unknown policy {name!r}; choose one of {', '.join(POLICY_NAMES)}")
