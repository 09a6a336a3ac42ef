"""Shared fixtures: hand-made rooms with known geometry."""

from __future__ import annotations

import numpy as np
import pytest

from sim_stub import PlantConfig, Scenario, SonarConfig
from sim_stub.geometry import Boxes

QUIET_SONAR = SonarConfig(noise_cm=0.0, noise_frac=0.0, dropout_prob=0.0)
"""Noise-free sonars without dropouts, for exact geometry checks."""
QUIET = PlantConfig(sonar=QUIET_SONAR)


def empty_room(start=(2.0, 2.0), goal=(8.0, 8.0), heading=0.0, obstacles=None, movers=None) -> Scenario:
    """A 10 m × 10 m room with optional obstacle boxes and movers."""
    return Scenario.from_layout(
        (10.0, 10.0),
        obstacles if obstacles is not None else Boxes.empty(),
        start,
        goal,
        start_heading=heading,
        mover_starts=None if movers is None else np.asarray(movers, dtype=float),
    )


@pytest.fixture
def room() -> Scenario:
    return empty_room()
