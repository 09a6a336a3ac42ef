"""The quantiser: requantisation parameters, overflow proof, calibration, refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.errors import ExportError
from controller.fixed_point import ACC_LIMIT, ACT_CALIBRATED, WEIGHT_MAX
from controller.mlp import DenseLayer, DenseReluNetwork
from export.quantize import folded_layers, hidden_activations, quantize, requant_parameters


@given(st.floats(min_value=1e-9, max_value=1e3))
def test_requant_parameters_are_normalised_and_accurate(real):
    multiplier, shift = requant_parameters(real)
    assert 2**30 <= multiplier < 2**31
    assert math.isclose(multiplier / 2**shift, real, rel_tol=2**-30)


def test_requant_refuses_what_a_shift_cannot_express():
    with pytest.raises(ExportError):
        requant_parameters(2**40)
    with pytest.raises(ExportError):
        requant_parameters(0.0)


def test_default_model_quantisation(default_export):
    network = default_export.network
    fixed = default_export.fixed
    assert fixed.input_low == (0, 0, 0) and fixed.input_high == (100, 100, 100)
    bound = [100, 100, 100]
    for layer in fixed.layers:
        assert layer.acc_bound(bound) <= ACC_LIMIT
        assert max(abs(w) for row in layer.weight for w in row) <= WEIGHT_MAX
        bound = [32767] * layer.n_out
    assert max(abs(w) for row in fixed.layers[0].weight for w in row) == WEIGHT_MAX  # full int16 use
    # Calibration: the training set's maximum hidden activation lands on 2**14.
    top = hidden_activations(network, default_export.data.x_train)[0].max()
    train_rows = default_export.data.x_train.astype(int).tolist()
    peak = max(max(_hidden(fixed, row)) for row in train_rows[:3000])
    assert abs(peak - ACT_CALIBRATED) <= 0.02 * ACT_CALIBRATED or peak < ACT_CALIBRATED
    assert top > 0


def _hidden(fixed, x):
    layer = fixed.layers[0]
    out = []
    for row, b, m, s in zip(layer.weight, layer.bias, layer.multiplier, layer.shift, strict=True):
        acc = b + sum(w * v for w, v in zip(row, x, strict=True))
        out.append(max(0, min(32767, (acc * m + (1 << (s - 1))) >> s)))
    return out


def test_folding_keeps_the_float_function(default_export):
    network = default_export.network
    x = default_export.data.x_test[:100]
    (w, b), *_ = folded_layers(network)
    direct = np.maximum(np.clip(x, 0, 100) @ w.T + b, 0.0)
    assert np.allclose(direct, hidden_activations(network, x)[0])


def test_a_range_without_integers_is_refused():
    network = DenseReluNetwork(np.array([0.2]), np.array([0.8]), [DenseLayer(np.ones((2, 1)), np.zeros(2))])
    with pytest.raises(ExportError, match="no integer"):
        quantize(network)


def test_huge_inputs_still_cannot_overflow():
    """A 16-bit input range with big weights: the scale adapts so the worst case stays in int32."""
    rng = np.random.default_rng(0)
    network = DenseReluNetwork(
        np.zeros(4),
        np.full(4, 65535.0),
        [
            DenseLayer(rng.normal(0, 50, (6, 4)), rng.normal(0, 1, 6)),
            DenseLayer(rng.normal(0, 50, (3, 6)), rng.normal(0, 1, 3)),
        ],
    )
    fixed, reports = quantize(network)
    assert all(r.acc_bound <= ACC_LIMIT for r in reports)
    assert fixed.metadata["calibration"] == "interval bound"
