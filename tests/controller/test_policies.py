"""Policy backends behind one interface agree with the table on clear cases.

The float model is trained here (a few epochs); the fixed-point and ONNX
artefacts are made from it with ``export``.
"""

from __future__ import annotations

import itertools
import json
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
    from export.onnx_export import onnx_bytes
    from export.quantize import quantize

    fixed, _ = quantize(trained.network, trained.dataset.x_train)
    fixed.save(folder / "fixed_point.json")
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


def test_fixed_point_agrees_with_the_table(artefacts):
    policy = make_policy("fixed", artefacts)
    assert isinstance(policy, FixedPointPolicy)
    assert_agrees_on_clear_cases(policy)
    assert policy.decide(obs((0xFFFF, 0xFFFF, 0xFFFF))) == 0  # saturates, no overflow


def test_fixed_point_is_the_default_policy(artefacts):
    assert isinstance(make_policy(model_dir=artefacts), FixedPointPolicy)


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


# --- the fixed-point policy on the PQLF Q-network's five inputs --------------------------------------


class RecordingModel:
    """A fixed-point model double that records the integers the policy hands it."""

    input_names = ("left_cm", "front_cm", "right_cm", "goal_bearing_mrad", "goal_distance_cm")
    input_low = (0, 0, 0, -3141, 0)
    input_high = (200, 200, 200, 3141, 3000)
    n_inputs = 5
    n_outputs = NUM_CLASSES
    classifies_ranges = False

    def __init__(self):
        self.seen = []

    def classify_cm(self, left, front, right):
        raise AssertionError("a five-input model is not asked through classify_cm")

    def predict(self, inputs):
        self.seen.append(list(inputs))
        return 3


@pytest.mark.parametrize(
    "bearing, distance, expected",
    [
        (0.0625, 0.125, [63, 13]),  # 62.5 mrad and 12.5 cm (exact in binary): ties away from zero
        (-0.0625, 0.125, [-63, 13]),  # a mirrored bearing gives the mirrored integer
        (0.0004, 0.004, [0, 0]),
        (-0.0006, 29.996, [-1, 3000]),
        (math.pi, 1e12, [3141, 3000]),  # clamped to the box
        (-math.inf, math.inf, [-3141, 3000]),
    ],
)
def test_fixed_point_policy_converts_bearing_to_mrad_and_distance_to_cm(bearing, distance, expected):
    model = RecordingModel()
    policy = FixedPointPolicy(model)
    assert policy.decide(obs((12, 250, 0), bearing, distance)) == 3
    assert model.seen == [[12, 200, 0, *expected]]


def test_fixed_point_policy_refuses_inputs_without_an_integer_unit():
    model = RecordingModel()
    model.input_names = (*RecordingModel.input_names[:3], "goal_bearing_rad", "goal_distance_m")
    with pytest.raises(ModelError, match="goal_bearing_rad"):
        FixedPointPolicy(model)
    model.input_names = ()
    with pytest.raises(ModelError, match="names none"):
        FixedPointPolicy(model)
    model = RecordingModel()
    model.n_outputs = 4
    with pytest.raises(ModelError, match="outputs"):
        FixedPointPolicy(model)


def five_input_network(seed: int) -> DenseReluNetwork:
    rng = np.random.default_rng(seed)
    return DenseReluNetwork(
        input_low=np.array([0.0, 0.0, 0.0, -math.pi, 0.0]),
        input_high=np.array([200.0, 200.0, 200.0, math.pi, 30.0]),
        layers=[
            DenseLayer(rng.normal(size=(12, 5)), rng.normal(0, 0.3, 12)),
            DenseLayer(rng.normal(size=(NUM_CLASSES, 12)), np.zeros(NUM_CLASSES)),
        ],
        input_names=list(PQLF_INPUTS),
    )


def test_fixed_point_policy_runs_a_five_input_model_like_the_float_one(tmp_path):
    from export.quantize import quantize

    network = five_input_network(3)
    fixed, _ = quantize(network)
    assert fixed.input_names[3:] == ("goal_bearing_mrad", "goal_distance_cm")
    fixed.save(tmp_path / "fixed_point.json")
    policy, float_policy = make_policy("fixed", tmp_path), FloatMlpPolicy(network)
    rng = np.random.default_rng(4)
    compared = 0
    for _ in range(400):
        o = obs(tuple(int(v) for v in rng.integers(0, 250, 3)), float(rng.uniform(-4, 4)), float(rng.uniform(0, 35)))
        q = np.sort(network.forward(np.array([*o.ranges_cm, o.goal_bearing_rad, o.goal_distance_m])))
        if q[-1] - q[-2] > 0.05 * (q[-1] - q[0]):
            compared += 1
            assert policy.decide(o) == float_policy.decide(o), o
    assert compared >= 300


# --- finding models through the manifest -------------------------------------------------------------


def test_the_manifest_export_writes_is_the_one_the_controller_reads(tmp_path):
    from controller.artifacts import MANIFEST_ARTEFACTS, read_manifest, write_manifest
    from export.manifest import build_manifest

    (tmp_path / "model.onnx").write_bytes(b"x")
    manifest = build_manifest(
        root=tmp_path,
        files={"model.onnx": tmp_path / "model.onnx"},
        model_metadata={"kind": "perceptron", "seed": 3},
        model_sha256="ab" * 32,
        layer_sizes=[3, 8],
        accuracy={},
        fixed_point={},
        firmware=None,
    )
    assert [entry["path"] for entry in manifest[MANIFEST_ARTEFACTS]] == ["model.onnx"]
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    read = read_manifest(tmp_path)
    assert read is not None and read.to_dict() == manifest
    write_manifest(tmp_path / "again", read)
    assert read_manifest(tmp_path / "again") == read


def listing(tmp_path, *names):
    """A valid manifest.json in ``tmp_path`` listing ``names`` (files below it) with their real sha256."""
    from controller.artifacts import ArtefactEntry, Manifest, write_manifest

    write_manifest(tmp_path, Manifest(tuple(ArtefactEntry.of(tmp_path / name, tmp_path, "role") for name in names)))


def test_onnx_and_float_models_are_found_through_the_manifest(tmp_path):
    from controller.policies import find_float_model, find_onnx_model

    for name in ("old.onnx", "pqlf/model.onnx", "pqlf/model.json"):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_text("{}")
    with pytest.raises(ModelError, match="expected one"):
        find_onnx_model(tmp_path)  # two candidates and no manifest
    with pytest.raises(ModelError):
        find_float_model(tmp_path)
    listing(tmp_path, "pqlf/model.json", "pqlf/model.onnx")
    assert find_onnx_model(tmp_path) == tmp_path / "pqlf" / "model.onnx"
    assert find_float_model(tmp_path) == tmp_path / "pqlf" / "model.json"
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["artifacts"] = manifest.pop("artefacts")  # the old misspelt key: refused, not ignored
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ModelError, match=r"manifest\.json: no 'artefacts' list"):
        find_onnx_model(tmp_path)


@pytest.mark.parametrize(
    "entry",
    [
        {"path": "../model.onnx"},
        {"path": "/etc/model.onnx"},
        {"sha256": "not-hex"},
        {"bytes": "12"},
        {"role": None},
    ],
)
def test_a_malformed_manifest_entry_is_refused_naming_the_manifest(tmp_path, entry):
    (tmp_path / "model.onnx").write_bytes(b"x")
    listing(tmp_path, "model.onnx")
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["artefacts"][0].update(entry)
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ModelError, match=r"manifest\.json: artefacts\[0\]"):
        make_policy("onnx", tmp_path)


def test_an_unreadable_manifest_is_refused(tmp_path):
    (tmp_path / "manifest.json").write_bytes(b"\xff\xfe{")
    with pytest.raises(ModelError, match="cannot read manifest"):
        make_policy("mlp", tmp_path)


@pytest.fixture(scope="module")
def exported(trained, tmp_path_factory):
    """What ``python -m export`` writes (no firmware): every artefact listed with its sha256."""
    from export.pipeline import export_model

    root = tmp_path_factory.mktemp("exported")
    trained.network.save(root / "perceptron" / "model.json")
    export_model(root / "perceptron", root, with_firmware=False)
    return root


@pytest.mark.parametrize(
    ("policy", "artefact"),
    [("mlp", "perceptron/model.json"), ("fixed", "fixed_point.json"), ("onnx", "model.onnx")],
)
def test_every_policy_refuses_an_artefact_whose_sha256_is_not_the_listed_one(exported, tmp_path, policy, artefact):
    import shutil

    folder = tmp_path / "artifacts"
    shutil.copytree(exported, folder)
    assert make_policy(policy, folder).decide(obs((80, 80, 80))) == 0  # intact: loads
    manifest = json.loads((folder / "manifest.json").read_text())
    entry = next(e for e in manifest["artefacts"] if e["path"] == artefact)
    entry["sha256"] = "0" * 64  # a manifest whose sha256 is wrong
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ModelError, match=rf"{artefact.split('/')[-1]}: sha256 .* differs from .*manifest\.json"):
        make_policy(policy, folder)
    shutil.copy(exported / "manifest.json", folder / "manifest.json")
    with (folder / artefact).open("ab") as handle:  # the file changed after export (still loadable)
        handle.write(b"\n")
    with pytest.raises(ModelError, match="re-export it"):
        make_policy(policy, folder)
