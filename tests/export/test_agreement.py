"""Evaluated = shipped: the fixed-point PQLF network decides as its float network on uniformly drawn states.

A small *trained* PQLF network (``training.pqlf``'s tuned recipe, three short episodes from a briefly
trained perceptron) goes through ``python -m export``; the manifest's float/fixed agreement on its
uniform sample (``export.pipeline.AGREEMENT_SAMPLES`` states) must reach 99.9 %. With one weight scale
per layer it was ~98.9 % (the prior's units, ~1 per cm, left the learned units a few weight steps).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controller.fixed_point import FixedPointModel
from controller.mlp import DenseReluNetwork
from export.pipeline import AGREEMENT_SAMPLES, export_model
from training import pqlf
from training.perceptron import PerceptronConfig
from training.perceptron import train as train_perceptron

TARGET = 0.999


@pytest.fixture(scope="module")
def trained_q_network() -> DenseReluNetwork:
    perceptron = train_perceptron(replace(PerceptronConfig(), max_epochs=40), seed=0).network
    config = replace(pqlf.PqlfConfig(), episodes=3, max_steps=200, warmup_steps=20, buffer_size=5000)
    state = pqlf.train(config, 0, perceptron)
    assert state.updates > 0 and np.any(state.params[2] != 0.0)  # the learned part has moved
    return pqlf.to_network(state.params, state.prior, config, 0, config.episodes)


def test_fixed_point_pqlf_agrees_with_its_float_network(tmp_path, trained_q_network):
    trained_q_network.save(tmp_path / "pqlf" / "model.json")
    result = export_model(tmp_path / "pqlf", tmp_path / "artefacts")
    sample = result.manifest["accuracy"]["uniform_sample"]
    assert sample["n"] == AGREEMENT_SAMPLES >= 100_000
    assert sample["float_fixed_agreement"] >= TARGET, sample
    assert sample["agreement_beyond_margin"] == 1.0


def test_every_hidden_unit_has_its_own_requantisation(tmp_path, trained_q_network):
    trained_q_network.save(tmp_path / "pqlf" / "model.json")
    export_model(tmp_path / "pqlf", tmp_path / "artefacts")
    fixed = FixedPointModel.load(tmp_path / "artefacts")
    hidden = fixed.layers[0]
    assert hidden.multiplier is not None and len(set(hidden.multiplier)) > 1
    # every unit's weights use its own full int16 range unless the int32 proof or the floor limits it
    row_max = [max(abs(w) for w in row) for row in hidden.weight]
    assert sum(m == 32767 for m in row_max) >= 0.9 * len(row_max)
