"""Policy backends behind one interface agree with the table on clear cases.

The float model is trained here (a few epochs); the fixed-point and ONNX
artefacts are made from it with ``export`` — those tests skip only when the
modules that make or run them are absent.
"""

from __future__ import annotations

import importlib.util
import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.errors import ModelError
from controller.mlp import DenseLayer, DenseReluNetwork
from controller.policies import (
    PQLF_INPUTS,
    FixedPointPolicy,
    FloatMlpPolicy,
    OnnxPolicy,
    PolicyInput,
    TablePolicy,
    make_policy,
)
from controller.steering import NUM_CLASSES, STEERING_TABLE, classify

CLEAR_VALUES = (0, 5, 10, 30, 50, 80, 99, 400, 765)
"""Ranges at least 10 cm from the threshold, including ones training never saw (clamped)."""
CLEAR_CASES = list(itertools.product(CLEAR_VALUES, repeat=3))

HAVE_FIXED = importlib.util.find_spec("controller.fixed_point") is not None
HAVE_QUANTIZE = importlib.util.find_spec("export.quantize") is not None
HAVE_ONNX_EXPORT = importlib.util.find_spec("export.onnx_export") is not None


def obs(ranges, bearing=0.0, distance=1.0):
    return PolicyInput(tuple(ranges), bearing, distance)


@pytest.fixture(scope="module")
def trained():
    from training.perceptron import PerceptronConfig, train

    return train(PerceptronConfig(max_epochs=40, patience=0), seed=0)


@pytest.fixture(scope="module")
def artefacts(trained, tmp_path_factory):
    """A model folder laid out like build/artifacts: perceptron/model.json, fixed_point.json, model.onnx."""
    folder = tmp_path_factory.mktemp("artifacts")
    trained.network.save(folder / "perceptron" / "model.json")
    if HAVE_FIXED and HAVE_QUANTIZE:
        from export.quantize import quantize

        fixed, _ = quantize(trained.network, trained.dataset.x_train)
        fixed.save(folder / "fixed_point.json")
    if HAVE_ONNX_EXPORT:
        from export.onnx_export import onnx_bytes

        (folder / "model.onnx").write_bytes(onnx_bytes(trained.network))
    return folder


def assert_agrees_on_clear_cases(policy):
    disagreements = [r for r in CLEAR_CASES if policy.decide(obs(r)) != classify(r)]
    assert disagreements == []


def test_table_policy_is_the_table():
    policy = TablePolicy()
    for row in STEERING_TABLE:
        ranges = tuple(10 if blocked else 80 for blocked in row.blocked)
        assert policy.decide(obs(ranges)) == row.class_id
    assert_agrees_on_clear_cases(policy)


@given(st.tuples(*[st.integers(0, 0xFFFF)] * 3))
def test_table_policy_matches_classify_everywhere(ranges):
    assert TablePolicy().decide(obs(ranges)) == classify(ranges)


def test_table_policy_threshold_is_configurable():
    assert TablePolicy(threshold_cm=50.0).decide(obs((40, 80, 80))) == 4
    with pytest.raises(ValueError):
        TablePolicy(threshold_cm=0.0)


def test_float_mlp_agrees_with_the_table(artefacts):
    policy = make_policy("mlp", artefacts)
    assert isinstance(policy, FloatMlpPolicy)
    assert_agrees_on_clear_cases(policy)


def test_float_mlp_takes_its_inputs_by_name():
    rng = np.random.default_rng(1)
    network = DenseReluNetwork(
        input_low=np.array([0.0, 0.0, 0.0, -math.pi, 0.0]),
        input_high=np.array([100.0, 100.0, 100.0, math.pi, 50.0]),
        layers=[
            DenseLayer(rng.normal(size=(6, 5)), np.zeros(6)),
            DenseLayer(rng.normal(size=(8, 6)), np.zeros(8)),
        ],
        input_names=list(PQLF_INPUTS),
    )
    policy = FloatMlpPolicy(network)
    o = obs((10, 50, 90), bearing=0.4, distance=7.0)
    assert policy.decide(o) == int(network.predict(np.array([10, 50, 90, 0.4, 7.0])))
    network.input_names = ["left_cm", "front_cm", "right_cm", "speed", "goal_distance_m"]
    with pytest.raises(ModelError, match="speed"):
        FloatMlpPolicy(network)


def test_a_model_with_the_wrong_number_of_classes_is_refused():
    network = DenseReluNetwork(
        input_low=np.zeros(3), input_high=np.full(3, 100.0), layers=[DenseLayer(np.ones((4, 3)), np.zeros(4))]
    )
    network.input_names = ["left_cm", "front_cm", "right_cm"]
    with pytest.raises(ModelError, match="outputs"):
        FloatMlpPolicy(network)


@pytest.mark.skipif(not (HAVE_FIXED and HAVE_QUANTIZE), reason="controller.fixed_point or export.quantize absent")
def test_fixed_point_agrees_with_the_table(artefacts):
    policy = make_policy("fixed", artefacts)
    assert isinstance(policy, FixedPointPolicy)
    assert_agrees_on_clear_cases(policy)
    assert policy.decide(obs((0xFFFF, 0xFFFF, 0xFFFF))) == 0  # saturates, no overflow


@pytest.mark.skipif(not (HAVE_FIXED and HAVE_QUANTIZE), reason="controller.fixed_point or export.quantize absent")
def test_fixed_point_is_the_default_policy(artefacts):
    assert isinstance(make_policy(model_dir=artefacts), FixedPointPolicy)


@pytest.mark.skipif(not HAVE_ONNX_EXPORT, reason="export.onnx_export absent")
def test_onnx_agrees_with_the_table_and_the_float_model(artefacts):
    policy = make_policy("onnx", artefacts)
    assert isinstance(policy, OnnxPolicy)
    options = policy.session.get_session_options()
    assert (options.intra_op_num_threads, options.inter_op_num_threads) == (1, 1)
    assert_agrees_on_clear_cases(policy)
    float_policy = make_policy("mlp", artefacts)
    rng = np.random.default_rng(0)
    for ranges in rng.integers(0, 120, size=(300, 3)):
        o = obs(tuple(int(v) for v in ranges))
        assert policy.decide(o) == float_policy.decide(o)


@pytest.mark.skipif(not HAVE_ONNX_EXPORT, reason="export.onnx_export absent")
def test_onnx_policy_takes_a_five_input_model(tmp_path):
    from export.onnx_export import onnx_bytes

    rng = np.random.default_rng(2)
    network = DenseReluNetwork(
        input_low=np.array([0.0, 0.0, 0.0, -math.pi, 0.0]),
        input_high=np.array([100.0, 100.0, 100.0, math.pi, 50.0]),
        layers=[
            DenseLayer(rng.normal(size=(6, 5)), np.zeros(6)),
            DenseLayer(rng.normal(size=(NUM_CLASSES, 6)), np.zeros(NUM_CLASSES)),
        ],
        input_names=list(PQLF_INPUTS),
    )
    (tmp_path / "q.onnx").write_bytes(onnx_bytes(network))
    onnx_policy, float_policy = OnnxPolicy(tmp_path / "q.onnx"), FloatMlpPolicy(network)
    for _ in range(50):
        o = obs(
            tuple(int(v) for v in rng.integers(0, 100, 3)),
            float(rng.uniform(-3, 3)),
            float(rng.uniform(0, 40)),
        )
        assert onnx_policy.decide(o) == float_policy.decide(o)


def test_unknown_policy_and_missing_models(tmp_path):
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("pqlf-magic", tmp_path)
    for name in ("mlp", "fixed", "onnx"):
        with pytest.raises(ModelError):
            make_policy(name, tmp_path)
    (tmp_path / "broken.onnx").write_bytes(b"not onnx")
    with pytest.raises(ModelError):
        make_policy("onnx", tmp_path)
