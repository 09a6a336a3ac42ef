"""Any dense ReLU network goes through the same path: more inputs, two hidden layers, or none."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from controller.mlp import DenseLayer, DenseReluNetwork
from export.build import build_host_runner, prepare_sources, run_host
from export.pipeline import export_model


def random_network(sizes, low, high, seed):
    rng = np.random.default_rng(seed)
    layers = [
        DenseLayer(rng.normal(0, 1.5, (n_out, n_in)), rng.normal(0, 0.5, n_out))
        for n_in, n_out in itertools.pairwise(sizes)
    ]
    return DenseReluNetwork(
        np.array(low, float), np.array(high, float), layers, metadata={"kind": "test", "seed": seed}
    )


CASES = {
    "q_network_5_12_10_8": ([5, 12, 10, 8], [0, 0, 0, -180, 0], [400, 400, 400, 180, 5000]),
    "single_layer_3_8": ([3, 8], [0, 0, 0], [100, 100, 100]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_c_matches_reference_for_other_shapes(case, tmp_path):
    sizes, low, high = CASES[case]
    network = random_network(sizes, low, high, seed=len(case))
    model_dir = tmp_path / "model"
    model_dir.mkdir()
    network.save(model_dir / "model.json")
    result = export_model(model_dir, tmp_path / "artifacts", with_firmware=False)
    assert result.manifest["accuracy"]["onnx_parity"]["max_rel_diff"] <= 1e-5
    from controller.fixed_point import FixedPointModel

    fixed = FixedPointModel.load(tmp_path / "artifacts")
    src = prepare_sources(tmp_path / "artifacts", tmp_path / "src")
    runner = build_host_runner(src, tmp_path / "bin")
    rng = np.random.default_rng(1)
    extremes = [[-(2**31)] * len(low), [2**31 - 1] * len(low), list(low), list(high)]
    inside = rng.integers(np.array(low) - 10, np.array(high) + 10, size=(500, len(low))).tolist()
    vectors = extremes + inside
    host = run_host(runner, vectors, raw=True)
    assert [row[1:] for row in host] == [fixed.infer(v) for v in vectors]
    # Fixed point tracks the float network: outputs within 1 % of the output range.
    real = np.array([fixed.infer(v) for v in inside], dtype=np.float64) * fixed.output_scale
    expected = network.forward(np.array(inside, dtype=np.float64))
    assert np.max(np.abs(real - expected)) <= 0.01 * np.ptp(expected)
