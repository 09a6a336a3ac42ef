"""The fixed-point integer reference: rounding, saturation, clamping, tie-break, validation, the generated kernel."""

from __future__ import annotations

import json
from fractions import Fraction
from math import floor

import pytest
from hypothesis import given, reject, settings
from hypothesis import strategies as st

from controller.errors import ModelError
from controller.fixed_point import (
    ACT_MAX,
    FIXED_POINT_FILENAME,
    FixedLayer,
    FixedPointModel,
    argmax,
    requantize,
)


def small_model(**overrides):
    fields = {
        "input_low": (0, 0),
        "input_high": (100, 50),
        "layers": (
            # per unit: ×0.5, ×0.5 (round half up), ×0.25
            FixedLayer(((2, -3), (1, 1), (-4, 0)), (5, -7, 400), (1 << 30, 1 << 30, 1 << 30), (31, 31, 32)),
            FixedLayer(((1, 0, 2), (0, 3, -1)), (0, -2), None, None),
        ),
        "output_scale": 0.5,
        "input_names": ("a", "b"),
        "output_names": ("u", "v"),
    }
    fields.update(overrides)
    return FixedPointModel(**fields)


@given(st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**31 - 1), st.integers(1, 62))
def test_requantize_is_round_half_up_then_relu_and_saturation(acc, multiplier, shift):
    exact = Fraction(acc * multiplier, 2**shift)
    expected = min(max(floor(exact + Fraction(1, 2)), 0), ACT_MAX)
    assert requantize(acc, multiplier, shift) == expected


def test_rounding_ties_go_up_for_negative_values_too():
    half = 1 << 30  # multiplier 0.5 with shift 31
    assert requantize(3, half, 31) == 2  # 1.5 -> 2
    assert requantize(1, half, 31) == 1  # 0.5 -> 1
    assert requantize(2**31 - 1, 2**31 - 1, 1) == ACT_MAX
    assert requantize(-1, half, 31) == 0  # -0.5 -> 0 (then ReLU)


def test_infer_by_hand():
    model = small_model()
    # x = (10, 4): acc0 = 5 + 20 - 12 = 13 -> 6.5 -> 7; acc1 = -7 + 14 = 7 -> 3.5 -> 4;
    # acc2 = 400 - 40 = 360 -> 90 (its own scale)
    assert model.infer([10, 4]) == [7 + 2 * 90, 3 * 4 - 90 - 2]
    assert model.predict([10, 4]) == 0


def test_inputs_are_clamped_to_the_trained_range():
    model = small_model()
    assert model.infer([-5, 70]) == model.infer([0, 50])
    assert model.infer([65535, 65535]) == model.infer([100, 50])
    assert model.infer([10**12, -(10**12)]) == model.infer([100, 0])


def test_argmax_lowest_index_wins_a_tie():
    assert argmax([3, 7, 7, 1]) == 1
    assert argmax([-5, -5]) == 0
    tie = small_model(layers=(FixedLayer(((0, 0), (0, 0)), (4, 4), None, None),))
    assert tie.predict([1, 1]) == 0


def test_bad_inputs_are_refused():
    model = small_model()
    with pytest.raises(ValueError):
        model.infer([1])
    with pytest.raises(ValueError, match="integers"):
        model.infer([1.5, 2])
    with pytest.raises(ValueError):
        model.infer([True, 2])
    with pytest.raises(ValueError):
        model.classify_cm(1, 2, 3)  # two-input model


def test_round_trip_and_load_from_a_folder(tmp_path):
    model = small_model()
    model.save(tmp_path / FIXED_POINT_FILENAME)
    loaded = FixedPointModel.load(tmp_path)
    assert loaded == model
    assert loaded.infer([33, 21]) == model.infer([33, 21])
    assert (tmp_path / FIXED_POINT_FILENAME).read_text() == model.to_json()


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d.update(format="other"), "not a pqlf-fixed"),
        (lambda d: d["layers"][0]["weight"][0].__setitem__(0, 40000), "int16"),
        (lambda d: d["layers"][0]["weight"][0].__setitem__(0, 1.5), "integer"),
        (lambda d: d["layers"][0].update(multiplier=None), "multiplier"),
        (lambda d: d["layers"][1].update(shift=[3, 3]), "no requantisation"),
        (lambda d: d["layers"][0].update(shift=[31, 31]), "one multiplier and one shift per output unit"),
        (lambda d: d["layers"][0].update(shift=31), "one per output unit"),
        (lambda d: d.update(input_high=[100, 10**9]), "overflows int32"),
        (lambda d: d.update(input_low=[5, 0], input_high=[4, 50]), "empty"),
        (lambda d: d["layers"][1]["bias"].append(1), "bias"),
        (lambda d: d.pop("layers"), "malformed"),
    ],
)
def test_malformed_or_unsafe_models_are_refused(tmp_path, mutate, message):
    data = small_model().to_dict()
    mutate(data)
    (tmp_path / "f.json").write_text(json.dumps(data))
    with pytest.raises(ModelError, match=message):
        FixedPointModel.load(tmp_path / "f.json")


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(ModelError, match="no fixed-point model"):
        FixedPointModel.load(tmp_path)
    (tmp_path / FIXED_POINT_FILENAME).write_text("{")
    with pytest.raises(ModelError, match="not JSON"):
        FixedPointModel.load(tmp_path)


@st.composite
def random_models(draw):
    """Any valid shape: 1–5 inputs, 0–2 hidden layers (zero rows and saturation included)."""
    n_in = draw(st.integers(1, 5))
    low = tuple(draw(st.lists(st.integers(-300, 300), min_size=n_in, max_size=n_in)))
    high = tuple(lo + draw(st.integers(0, 400)) for lo in low)
    widths = draw(st.lists(st.integers(1, 6), min_size=0, max_size=2))
    weight = st.integers(-2000, 2000) | st.just(0) | st.sampled_from((-32768, 32767))
    layers, n = [], n_in
    for width in widths:
        rows = tuple(tuple(draw(weight) for _ in range(n)) for _ in range(width))
        bias = tuple(draw(st.integers(-(10**6), 10**6)) for _ in range(width))
        multipliers = tuple(draw(st.integers(0, 2**31 - 1)) for _ in range(width))
        layers.append(FixedLayer(rows, bias, multipliers, tuple(draw(st.integers(1, 62)) for _ in range(width))))
        n = width
    n_out = draw(st.integers(1, 8))
    rows = tuple(tuple(draw(weight) for _ in range(n)) for _ in range(n_out))
    layers.append(FixedLayer(rows, tuple(draw(st.integers(-(10**6), 10**6)) for _ in range(n_out)), None, None))
    try:
        return FixedPointModel(low, high, tuple(layers), 1.0)
    except ModelError:  # the int32 proof refuses it, as the export would
        reject()


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_generated_kernel_equals_the_reference_loops(data):
    model = data.draw(random_models())
    for _ in range(5):
        inputs = data.draw(st.lists(st.integers(-1000, 1000), min_size=model.n_inputs, max_size=model.n_inputs))
        assert model.infer(inputs) == model.infer_reference(inputs)
        reference = model.infer_reference(inputs)
        assert model.predict(inputs) == argmax(reference)


def test_generated_kernel_is_deterministic_source():
    from controller.fixed_point import kernel_source

    model = small_model()
    assert kernel_source(model) == kernel_source(FixedPointModel.from_dict(model.to_dict()))
    assert "import" not in kernel_source(model)
