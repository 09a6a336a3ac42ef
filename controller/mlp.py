"""A dense ReLU network (float64, numpy): the float policy and the format models are stored in.

The network owns its input conditioning: each input is clamped to the range it
was trained on, then mapped linearly to [-1, 1]. Hidden layers use ReLU; the
last layer is linear (logits or Q-values). Weights are stored ``[out][in]``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controller.artifacts import MODEL_FILENAME as MODEL_FILENAME
from controller.errors import ModelError
from controller.files import canonical_json, load_model_json, write_text_atomic

MODEL_FORMAT: Final = "pqlf-mlp/1"

FloatArray = NDArray[np.float64]


@dataclass
class DenseLayer:
    """One affine layer: ``y = weight @ x + bias`` with ``weight`` of shape (out, in)."""

    weight: FloatArray
    bias: FloatArray

    def __post_init__(self) -> None:
        self.weight = np.asarray(self.weight, dtype=np.float64)
        self.bias = np.asarray(self.bias, dtype=np.float64)
        if self.weight.ndim != 2 or self.bias.shape != (self.weight.shape[0],):
            raise ModelError(f"layer shapes disagree: weight {self.weight.shape}, bias {self.bias.shape}")
        if not (np.all(np.isfinite(self.weight)) and np.all(np.isfinite(self.bias))):
            raise ModelError("layer parameters must be finite")

    @property
    def n_in(self) -> int:
        return int(self.weight.shape[1])

    @property
    def n_out(self) -> int:
        return int(self.weight.shape[0])


@dataclass
class DenseReluNetwork:
    """Clamp → scale to [-1, 1] → (affine → ReLU)* → affine."""

    input_low: FloatArray
    input_high: FloatArray
    layers: list[DenseLayer]
    input_names: list[str] = field(default_factory=list)
    output_names: list[str] = field(default_factory=list)
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.input_low = np.asarray(self.input_low, dtype=np.float64)
        self.input_high = np.asarray(self.input_high, dtype=np.float64)
        if not self.layers:
            raise ModelError("a network needs at least one layer")
        n_in = self.layers[0].n_in
        if self.input_low.shape != (n_in,) or self.input_high.shape != (n_in,):
            raise ModelError(f"input range must have {n_in} entries")
        if not np.all(self.input_high > self.input_low):
            raise ModelError("every input range needs high > low")
        for before, after in zip(self.layers, self.layers[1:], strict=False):
            if before.n_out != after.n_in:
                raise ModelError(f"layer sizes do not chain: {before.n_out} → {after.n_in}")
        if not self.input_names:
            self.input_names = [f"x{i}" for i in range(n_in)]
        if not self.output_names:
            self.output_names = [f"y{i}" for i in range(self.n_outputs)]
        if len(self.input_names) != n_in or len(self.output_names) != self.n_outputs:
            raise ModelError("input or output names do not match the layer sizes")

    @property
    def n_inputs(self) -> int:
        return self.layers[0].n_in

    @property
    def n_outputs(self) -> int:
        return self.layers[-1].n_out

    @property
    def input_center(self) -> FloatArray:
        return (self.input_high + self.input_low) / 2.0

    @property
    def input_half_range(self) -> FloatArray:
        return (self.input_high - self.input_low) / 2.0

    def condition(self, inputs: ArrayLike) -> FloatArray:
        """Clamp to the trained range and scale to [-1, 1]; shape (..., n_inputs)."""
        x = np.asarray(inputs, dtype=np.float64)
        if x.shape[-1:] != (self.n_inputs,):
            raise ValueError(f"expected inputs of shape (..., {self.n_inputs}), got {x.shape}")
        clamped = np.clip(x, self.input_low, self.input_high)
        result: FloatArray = (clamped - self.input_center) / self.input_half_range
        return result

    def forward_conditioned(self, u: FloatArray) -> FloatArray:
        """Outputs for already conditioned inputs."""
        h = u
        for layer in self.layers[:-1]:
            h = np.maximum(h @ layer.weight.T + layer.bias, 0.0)
        last = self.layers[-1]
        out: FloatArray = h @ last.weight.T + last.bias
        return out

    def forward(self, inputs: ArrayLike) -> FloatArray:
        """Raw outputs (logits or Q-values) for inputs of shape (..., n_inputs)."""
        return self.forward_conditioned(self.condition(inputs))

    def predict(self, inputs: ArrayLike) -> NDArray[np.int64]:
        """Argmax of the outputs (the lowest index wins a tie, as in the C kernel)."""
        result: NDArray[np.int64] = np.argmax(self.forward(inputs), axis=-1).astype(np.int64)
        return result

    # --- storage -----------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": MODEL_FORMAT,
            "input_names": list(self.input_names),
            "input_low": self.input_low.tolist(),
            "input_high": self.input_high.tolist(),
            "output_names": list(self.output_names),
            "layers": [{"weight": layer.weight.tolist(), "bias": layer.bias.tolist()} for layer in self.layers],
            "metadata": self.metadata,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DenseReluNetwork:
        if data.get("format") != MODEL_FORMAT:
            raise ModelError(f"not a {MODEL_FORMAT} model (format={data.get('format')!r})")
        try:
            layers = [DenseLayer(np.array(entry["weight"]), np.array(entry["bias"])) for entry in data["layers"]]
            return cls(
                input_low=np.array(data["input_low"]),
                input_high=np.array(data["input_high"]),
                layers=layers,
                input_names=list(data.get("input_names", [])),
                output_names=list(data.get("output_names", [])),
                metadata=dict(data.get("metadata", {})),
            )
        except (KeyError, TypeError, ValueError) as error:
            if isinstance(error, ModelError):
                raise
            raise ModelError(f"malformed model: {error}") from error

    def to_json(self) -> str:
        return canonical_json(self.to_dict())

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the model as canonical JSON (byte-identical for identical weights), atomically."""
        return write_text_atomic(path, self.to_json())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> DenseReluNetwork:
        """Read a model file, or ``model.json`` inside a folder; raises :class:`ModelError`."""
        return load_model_json(path, MODEL_FILENAME, "model", cls.from_dict)


def layer_sizes(network: DenseReluNetwork) -> Sequence[int]:
    """(n_inputs, hidden…, n_outputs)."""
    return [network.n_inputs, *(layer.n_out for layer in network.layers)]
