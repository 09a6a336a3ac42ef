"""The fixed-point integer reference: exactly what the exported C kernel (``pqlf_infer.c``) computes.

A :class:`FixedPointModel` is read from ``fixed_point.json`` (written by ``python -m export``);
this module imports nothing from ``export`` or ``training``. The arithmetic, identical to the C code
step by step, is set out at :class:`FixedPointModel`: inputs clamped to the trained integer box,
int16 weights and int32 accumulators proven not to overflow, per-unit requantisation to int16
activations, and the raw output accumulators, whose argmax is the class.

:meth:`FixedPointModel.infer_reference` is that arithmetic as plain loops, the specification.
:meth:`FixedPointModel.infer` runs the same integer operations through a straight-line Python
function generated from the model at load (constants inlined, zero weights dropped, and a unit whose
ReLU output is 0 skipped in the next layer's sums, which changes no result), several times faster:
the decision is what a 100 ms controller tick spends. The tests hold the two equal on every input they draw.
"""

from __future__ import annotations

import math
import operator
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from controller.artifacts import FIXED_POINT_FILENAME as FIXED_POINT_FILENAME
from controller.artifacts import PQLF_INPUTS, RANGE_INPUTS
from controller.errors import ModelError
from controller.files import canonical_json, load_model_json, write_text_atomic
from controller.units import integer_names

GOAL_INPUTS: Final = integer_names(PQLF_INPUTS)
"""The PQLF Q-network's inputs in integer units: what ``pqlf_classify_goal`` takes."""

FIXED_POINT_FORMAT: Final = "pqlf-fixed/2"
"""/2: one multiplier and shift per hidden unit (/1 had one per layer)."""

WEIGHT_MIN: Final = -32768
WEIGHT_MAX: Final = 32767
"""Weights are int16."""
ACT_MAX: Final = 32767
"""Hidden activations are int16 after ReLU: 0..ACT_MAX."""
ACT_CALIBRATED: Final = 16384
"""The calibrated activation maximum maps here: 2x headroom before saturation."""
ACC_LIMIT: Final = 2**31 - 1
"""Accumulators and biases are int32."""
ROUNDING: Final = "half-up"
"""Requantisation rounding: floor(x + 1/2), ties toward +infinity, for negative values too."""


def requantize(acc: int, multiplier: int, shift: int) -> int:
    """``floor(acc · multiplier / 2**shift + 1/2)`` clamped to ``[0, ACT_MAX]`` (ReLU + saturation)."""
    value = (acc * multiplier + (1 << (shift - 1))) >> shift
    return 0 if value < 0 else (ACT_MAX if value > ACT_MAX else value)


def argmax(values: Sequence[int]) -> int:
    """Index of the largest value; the lowest index wins a tie."""
    best = 0
    for index in range(1, len(values)):
        if values[index] > values[best]:
            best = index
    return best


@dataclass(frozen=True)
class FixedLayer:
    """One integer dense layer. ``multiplier``/``shift`` (one per output unit) are ``None`` on the output layer."""

    weight: tuple[tuple[int, ...], ...]
    """int16, ``[out][in]``."""
    bias: tuple[int, ...]
    """int32, in the accumulator's scale."""
    multiplier: tuple[int, ...] | None
    shift: tuple[int, ...] | None

    @property
    def n_in(self) -> int:
        return len(self.weight[0])

    @property
    def n_out(self) -> int:
        return len(self.weight)

    def acc_bound(self, input_bound: Sequence[int]) -> int:
        """Worst case ``|acc|`` (and of every partial sum) over every input with ``|x[i]| <= input_bound[i]``."""
        return max(
            abs(b) + sum(abs(w) * a for w, a in zip(row, input_bound, strict=True))
            for row, b in zip(self.weight, self.bias, strict=True)
        )

    def activation_max(self, low: Sequence[int], high: Sequence[int]) -> list[int]:
        """Each unit's largest activation over every input in ``[low[i], high[i]]`` (exact for this layer:
        the accumulator's maximum, requantised; requantisation is monotone)."""
        if self.multiplier is None or self.shift is None:
            raise ValueError("the output layer has no activations")
        return [
            requantize(b + sum(w * (hi if w > 0 else lo) for w, lo, hi in zip(row, low, high, strict=True)), m, s)
            for row, b, m, s in zip(self.weight, self.bias, self.multiplier, self.shift, strict=True)
        ]


@dataclass(frozen=True)
class FixedPointModel:
    """The integer network. The arithmetic, step by step, identical to the C code:

    1. **Inputs** are integers in the model's input units (the perceptron: whole cm, uint16 from
       the sonar, 0 and 65535 included). Each is clamped to ``[input_low, input_high]`` (integers,
       the trained range) before anything else, so unseen ranges saturate and never overflow.
       The float model's scaling to [-1, 1] is folded into the first layer at export time.
    2. **Layers**: ``acc = bias[o] + Σ_i weight[o][i] · x[i]`` in int32. Weights are int16,
       biases int32, weights are stored ``[out][in]``. The export proves that ``|acc|`` (every partial
       sum too) stays below 2**31 for *every* input inside the clamp box (:meth:`FixedLayer.acc_bound`
       over :meth:`FixedPointModel.input_bounds`: a hidden unit's bound is the largest activation it
       can reach, not ``ACT_MAX``), and :meth:`FixedPointModel.from_dict` checks the proof again, so
       the C int32 sum never overflows.
    3. **Requantisation** (hidden layers), per output unit ``o`` (per channel, as CMSIS-NN):
       ``y = floor((acc · multiplier[o] + 2**(shift[o]-1)) / 2**shift[o])`` with a 64-bit product —
       rounding mode *round half up* (ties toward +∞). Then ReLU and saturation in one clamp to
       ``[0, ACT_MAX]``: hidden activations are int16. Each unit has its own weight scale, so a
       unit with small weights keeps its resolution beside one with large weights.
    4. **Output layer**: no requantisation; the raw int32 accumulators are the outputs (real value
       = ``output · output_scale``). :meth:`FixedPointModel.predict` is their argmax, lowest index
       winning a tie (as ``numpy.argmax`` and ``pqlf_argmax``).
    """

    input_low: tuple[int, ...]
    input_high: tuple[int, ...]
    layers: tuple[FixedLayer, ...]
    output_scale: float
    """Real value of one output unit (for Q-values; the argmax does not need it)."""
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    model_sha256: str = ""
    """sha256 of the float ``model.json`` this was quantised from."""
    metadata: dict[str, Any] = field(default_factory=dict)
    _hidden: tuple[tuple[tuple[tuple[int, ...], ...], tuple[int, ...], tuple[tuple[int, int, int], ...]], ...] = field(
        init=False, repr=False, compare=False
    )
    _box: tuple[tuple[int, int], ...] = field(init=False, repr=False, compare=False)
    _kernel: Callable[..., list[int]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._validate()
        hidden = [
            (
                layer.weight,
                layer.bias,
                tuple((m, s, 1 << (s - 1)) for m, s in zip(layer.multiplier, layer.shift, strict=True)),
            )
            for layer in self.layers[:-1]
            if layer.multiplier is not None and layer.shift is not None
        ]
        object.__setattr__(self, "_hidden", tuple(hidden))
        object.__setattr__(self, "_box", tuple(zip(self.input_low, self.input_high, strict=True)))
        object.__setattr__(self, "_kernel", compile_kernel(self))

    # --- validation: the C kernel relies on every one of these ------------------------------------

    def _validate(self) -> None:
        if not self.layers:
            raise ModelError("a fixed-point model needs at least one layer")
        n_in = self.layers[0].n_in
        if len(self.input_low) != n_in or len(self.input_high) != n_in:
            raise ModelError(f"input range must have {n_in} entries")
        for low, high in zip(self.input_low, self.input_high, strict=True):
            if not -ACC_LIMIT <= low <= high <= ACC_LIMIT:
                raise ModelError(f"input range [{low}, {high}] is empty or outside int32")
        for index, layer in enumerate(self.layers):
            self._validate_layer(index, layer, n_in if index == 0 else self.layers[index - 1].n_out)
        for index, (layer, bound) in enumerate(zip(self.layers, self.input_bounds(), strict=True)):
            worst = layer.acc_bound(bound)
            if worst > ACC_LIMIT:
                raise ModelError(f"layer {index}: worst-case accumulator {worst} overflows int32")
        if self.input_names and len(self.input_names) != n_in:
            raise ModelError("input names do not match the input count")
        if self.output_names and len(self.output_names) != self.n_outputs:
            raise ModelError("output names do not match the output count")

    def _validate_layer(self, index: int, layer: FixedLayer, n_in: int) -> None:
        if not layer.weight or any(len(row) != n_in for row in layer.weight):
            raise ModelError(f"layer {index}: weight must be [out][{n_in}]")
        if len(layer.bias) != layer.n_out:
            raise ModelError(f"layer {index}: bias must have {layer.n_out} entries")
        if any(not WEIGHT_MIN <= w <= WEIGHT_MAX for row in layer.weight for w in row):
            raise ModelError(f"layer {index}: weight outside int16")
        if any(not -ACC_LIMIT - 1 <= b <= ACC_LIMIT for b in layer.bias):
            raise ModelError(f"layer {index}: bias outside int32")
        last = index == len(self.layers) - 1
        if last and (layer.multiplier is not None or layer.shift is not None):
            raise ModelError("the output layer has no requantisation")
        if not last:
            if layer.multiplier is None or layer.shift is None:
                raise ModelError(f"layer {index}: hidden layers need a multiplier and a shift")
            if len(layer.multiplier) != layer.n_out or len(layer.shift) != layer.n_out:
                raise ModelError(f"layer {index}: one multiplier and one shift per output unit ({layer.n_out})")
            if any(not 0 <= m <= ACC_LIMIT for m in layer.multiplier) or any(not 1 <= s <= 62 for s in layer.shift):
                raise ModelError(f"layer {index}: multipliers must be in [0, 2**31), shifts in [1, 62]")

    def input_bounds(self) -> list[list[int]]:
        """Per layer, the largest ``|x[i]|`` of each of its inputs over the clamp box: the inputs' own bound
        for layer 0, each hidden unit's :meth:`FixedLayer.activation_max` after it (activations are ≥ 0)."""
        low, high = list(self.input_low), list(self.input_high)
        bounds = []
        for layer in self.layers:
            bounds.append([max(abs(lo), abs(hi)) for lo, hi in zip(low, high, strict=True)])
            if layer.multiplier is not None:
                high = layer.activation_max(low, high)
                low = [0] * layer.n_out
        return bounds

    # --- shape ------------------------------------------------------------------------------------

    @property
    def n_inputs(self) -> int:
        return self.layers[0].n_in

    @property
    def n_outputs(self) -> int:
        return self.layers[-1].n_out

    @property
    def classifies_ranges(self) -> bool:
        """The perceptron's form: the three sonar ranges (named so, or unnamed); ``pqlf_classify_cm``."""
        return self.n_inputs == len(RANGE_INPUTS) and tuple(self.input_names) in (RANGE_INPUTS, ())

    @property
    def has_goal_inputs(self) -> bool:
        """The PQLF Q-network's form: ranges, goal bearing and distance in integer units; ``pqlf_classify_goal``."""
        return tuple(self.input_names) == GOAL_INPUTS

    # --- inference ---------------------------------------------------------------------------------

    def _checked_inputs(self, inputs: Sequence[int]) -> list[int]:
        """The inputs as ints; raises ``ValueError`` for the wrong count, a bool or a non-integer."""
        if len(inputs) != len(self._box):
            raise ValueError(f"expected {self.n_inputs} inputs, got {len(inputs)}")
        values = []
        for value in inputs:
            if type(value) is not int:
                if isinstance(value, bool):
                    raise ValueError("inputs must be integers, not bool")
                try:
                    value = operator.index(value)
                except TypeError as error:
                    raise ValueError(f"inputs must be integers, got {value!r}") from error
            values.append(value)
        return values

    def infer(self, inputs: Sequence[int]) -> list[int]:
        """Raw output-layer integers for one input vector (integers in the model's input units).

        Raises ``ValueError`` for the wrong count or a non-integer input (floats are refused:
        the firmware sees integers). Equal to :meth:`infer_reference`, faster.
        """
        return self._kernel(*self._checked_inputs(inputs))

    def infer_reference(self, inputs: Sequence[int]) -> list[int]:
        """:meth:`infer` as the class docstring spells it out: clamp, then layer by layer."""
        x = [
            low if v < low else (high if v > high else v)
            for v, (low, high) in zip(self._checked_inputs(inputs), self._box, strict=True)
        ]
        mul = operator.mul
        for weight, bias, requant in self._hidden:
            h = []
            for row, b, (multiplier, shift, half) in zip(weight, bias, requant, strict=True):
                q = ((b + sum(map(mul, row, x))) * multiplier + half) >> shift
                h.append(0 if q < 0 else (ACT_MAX if q > ACT_MAX else q))
            x = h
        last = self.layers[-1]
        return [b + sum(map(mul, row, x)) for row, b in zip(last.weight, last.bias, strict=True)]

    def predict(self, inputs: Sequence[int]) -> int:
        """Argmax of :meth:`infer` (the class id for a classifier); lowest index wins a tie."""
        outputs = self._kernel(*self._checked_inputs(inputs))
        return outputs.index(max(outputs))  # the first of equal maxima

    def classify_cm(self, left: int, front: int, right: int) -> int:
        """The class id for three sonar ranges in whole cm (the perceptron's entry point)."""
        if self.n_inputs != 3:
            raise ValueError(f"classify_cm needs a three-input model, this one has {self.n_inputs}")
        return self.predict((left, front, right))

    # --- storage ----------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FIXED_POINT_FORMAT,
            "model_sha256": self.model_sha256,
            "input_names": list(self.input_names),
            "input_low": list(self.input_low),
            "input_high": list(self.input_high),
            "output_names": list(self.output_names),
            "output_scale": self.output_scale,
            "number_format": {
                "inputs": "int32 in the model's input units, clamped to [input_low, input_high]",
                "weights": "int16 [out][in]",
                "bias": "int32",
                "accumulator": "int32 (worst case proven below 2**31)",
                "hidden_activations": f"int16 0..{ACT_MAX} (ReLU + saturation)",
                "requantisation": "per output unit o: floor((acc * multiplier[o] + 2**(shift[o]-1)) / 2**shift[o]), "
                "64-bit product",
                "rounding": ROUNDING,
                "outputs": "int32 raw accumulators; real value = output * output_scale",
            },
            "layers": [
                {
                    "weight": [list(row) for row in layer.weight],
                    "bias": list(layer.bias),
                    "multiplier": None if layer.multiplier is None else list(layer.multiplier),
                    "shift": None if layer.shift is None else list(layer.shift),
                }
                for layer in self.layers
            ],
            "metadata": self.metadata,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FixedPointModel:
        """Build and validate; raises :class:`ModelError` for a malformed or unsafe model."""
        if data.get("format") != FIXED_POINT_FORMAT:
            raise ModelError(f"not a {FIXED_POINT_FORMAT} model (format={data.get('format')!r})")
        try:
            layers = tuple(
                FixedLayer(
                    weight=tuple(tuple(_int(w) for w in row) for row in entry["weight"]),
                    bias=tuple(_int(b) for b in entry["bias"]),
                    multiplier=_ints_or_none(entry.get("multiplier")),
                    shift=_ints_or_none(entry.get("shift")),
                )
                for entry in data["layers"]
            )
            scale = float(data["output_scale"])
            if not math.isfinite(scale) or scale <= 0:
                raise ModelError(f"output scale must be finite and positive, got {scale}")
            return cls(
                input_low=tuple(_int(v) for v in data["input_low"]),
                input_high=tuple(_int(v) for v in data["input_high"]),
                layers=layers,
                output_scale=scale,
                input_names=tuple(data.get("input_names", ())),
                output_names=tuple(data.get("output_names", ())),
                model_sha256=str(data.get("model_sha256", "")),
                metadata=dict(data.get("metadata", {})),
            )
        except (KeyError, TypeError, IndexError) as error:
            raise ModelError(f"malformed fixed-point model: {error!r}") from error

    def to_json(self) -> str:
        return canonical_json(self.to_dict())

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write canonical JSON atomically (same model, same bytes)."""
        return write_text_atomic(path, self.to_json())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> FixedPointModel:
        """Read ``fixed_point.json`` (or that file inside a folder); raises :class:`ModelError`."""
        return load_model_json(path, FIXED_POINT_FILENAME, "fixed-point model", cls.from_dict)


# --- the generated kernel ------------------------------------------------------------------------


def _weighted_sum(bias: int, row: Sequence[int], names: Sequence[str]) -> str:
    terms = [f"{w} * {name}" for w, name in zip(row, names, strict=True) if w]
    return " + ".join([str(bias), *terms])


def _clamped(target: str) -> str:
    return f"{target} = 0 if q < 0 else (q if q < {ACT_MAX} else {ACT_MAX})"


def kernel_source(model: FixedPointModel) -> str:
    """Python source of ``kernel(x0, ..., xn) -> outputs`` computing :meth:`FixedPointModel.infer_reference`.

    Hidden layers are written out unit by unit (``q`` = the requantised accumulator). The last
    hidden layer feeds the output accumulators directly, and only when its unit is positive:
    a ReLU zero adds nothing to any sum, so skipping it is exact.
    """
    names = [f"x{i}" for i in range(model.n_inputs)]
    lines = [f"def kernel({', '.join(names)}):"]
    for name, (low, high) in zip(names, model._box, strict=True):
        lines.append(f"    {name} = {low} if {name} < {low} else ({high} if {name} > {high} else {name})")
    *hidden, last = model.layers
    outputs = [f"o{k}" for k in range(last.n_out)]
    lines += [f"    {o} = {b}" for o, b in zip(outputs, last.bias, strict=True)]
    for depth, layer in enumerate(hidden):
        assert layer.multiplier is not None and layer.shift is not None
        feeds_output = depth == len(hidden) - 1
        units = [f"h{depth}_{j}" for j in range(layer.n_out)]
        for j, (row, bias, m, s) in enumerate(
            zip(layer.weight, layer.bias, layer.multiplier, layer.shift, strict=True)
        ):
            lines.append(f"    q = (({_weighted_sum(bias, row, names)}) * {m} + {1 << (s - 1)}) >> {s}")
            if not feeds_output:
                lines.append(f"    {_clamped(units[j])}")
                continue
            lines += ["    if q > 0:", f"        if q > {ACT_MAX}:", f"            q = {ACT_MAX}"]
            adds = [f"        {o} += {w} * q" for o, w in zip(outputs, (r[j] for r in last.weight), strict=True) if w]
            lines += adds or ["        pass"]
        names = units
    if not hidden:
        lines += [f"    {o} += {_weighted_sum(0, row, names)}" for o, row in zip(outputs, last.weight, strict=True)]
    lines.append(f"    return [{', '.join(outputs)}]")
    return "\n".join(lines) + "\n"


def compile_kernel(model: FixedPointModel) -> Callable[..., list[int]]:
    """The function :func:`kernel_source` describes, compiled (the source is built from integers only)."""
    namespace: dict[str, Any] = {}
    exec(compile(kernel_source(model), "<pqlf fixed-point kernel>", "exec"), namespace)
    kernel: Callable[..., list[int]] = namespace["kernel"]
    return kernel


def _ints_or_none(values: Any) -> tuple[int, ...] | None:
    """A JSON list of integers, or ``None`` (the output layer's requantisation)."""
    if values is None:
        return None
    if not isinstance(values, list):
        raise ModelError(f"expected a list of integers (one per output unit), got {values!r}")
    return tuple(_int(v) for v in values)


def _int(value: Any) -> int:
    """A JSON integer (bool and float refused)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ModelError(f"expected an integer, got {value!r}")
    return value
