"""What the oracles share: the comparison record, seeded configurations, a simulated robot's readings, runs.

:mod:`hil.firmware.oracle` (CAN) and :mod:`hil.firmware.serial_oracle` (binary serial) feed the same
simulated robot's readings to the C step and to the Python controller and count the differing bytes.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from controller.codecs import can_codec
from controller.codecs.common import SensorBatch
from controller.firmware import FLAG_FD, Frame
from controller.loop import ControllerConfig
from controller.messages import HeadingReading, PositionFix
from controller.security import Key


@dataclass
class Comparison:
    """What :func:`compare` found."""

    ticks: int = 0
    frames: int = 0
    differing_bytes: int = 0
    first_difference: str | None = None
    rejected: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, object]:
        return {
            "ticks": self.ticks,
            "frames_out": self.frames,
            "differing_bytes": self.differing_bytes,
            "first_difference": self.first_difference,
            "rejected": self.rejected,
        }


def frames_difference(a: Sequence[tuple[int, bytes]], b: Sequence[tuple[int, bytes]]) -> int:
    """Bytes that differ between two ticks' output frames (a missing or extra frame counts 10)."""
    differing = 10 * abs(len(a) - len(b))
    for (id_a, data_a), (id_b, data_b) in zip(a, b, strict=False):
        differing += 2 * (id_a != id_b) + sum(x != y for x, y in zip(data_a, data_b, strict=True))
    return differing


def random_config(rng: random.Random) -> ControllerConfig:
    """A configuration around the shipped one: goal, room, staleness, flags, speeds and the sonar floor varied."""
    north, east = rng.uniform(2.0, 30.0), rng.uniform(2.0, 30.0)
    return ControllerConfig(
        goal_ne=(rng.uniform(0.0, north), rng.uniform(0.0, east)),
        workspace_ne_m=(-1.0, north + 1.0, -1.0, east + 1.0),
        stale_ticks=rng.choice((1, 2, 3, 3, 3, 5)),
        threshold_cm=rng.choice((20.0, 20.0, 19.5, 35.0)),
        arrival_radius_m=rng.choice((0.25, 0.25, 1.0)),
        max_steering_step_deg=rng.choice((30.0, 30.0, 12.5, None)),
        turn_speed_mps=rng.choice((0.0, 0.0, 0.05)),
        avoid_speed_mps=rng.choice((None, 0.1)),
        centring_cdeg_per_cm=rng.choice((100, 100, 0, 37)),
        centring_range_cm=rng.choice((20, 20, 0, 45)),
        centring_max_cdeg=rng.choice((3000, 3000, 800, 18000)),
        arbitrate=rng.random() < 0.8,
        require_position=rng.random() < 0.85,
        require_heading=rng.random() < 0.85,
        status_every_ticks=rng.choice((1, 1, 1, 0, 3)),
        min_range_cm=rng.choice((0, 0, 5)),
        sonar_floor_cm=rng.choice((0, 0, 0, 15, 20, 30)),
    )


class Robot:
    """A simulated robot's sensor frames: moving pose, ranges around the threshold, its own counters.

    With ``key`` its CAN frames are the secured ones, their freshness values counting from ``first_fv``.
    """

    def __init__(self, rng: random.Random, config: ControllerConfig, key: Key | None = None, first_fv: int = 0) -> None:
        self.rng = rng
        self.encoder = can_codec.CanSensorEncoder(key, first_fv)
        self.goal = config.goal_ne
        self.north, self.east = self.goal[0] + rng.uniform(-3, 3), self.goal[1] + rng.uniform(-3, 3)
        self.heading = rng.uniform(-3.1, 3.1)

    def _range(self) -> int:
        r = self.rng.random()
        if r < 0.7:
            return self.rng.randint(21, 400)
        if r < 0.96:
            return self.rng.randint(0, 40)
        return self.rng.choice((0xFFFF, 765, 766, 1000, 4, 5))

    def batch(self) -> SensorBatch:
        """This cycle's readings: the pose moves, the ranges are drawn anew."""
        rng = self.rng
        jump = rng.choice((-5.0, 5.0)) if rng.random() < 0.01 else 0.0
        self.north += rng.uniform(-0.02, 0.02) + 0.0015 * (self.goal[0] - self.north) + jump
        self.east += rng.uniform(-0.02, 0.02) + 0.0015 * (self.goal[1] - self.east)
        self.heading = (self.heading + rng.uniform(-0.3, 0.3) + 3.14159) % 6.28318 - 3.14159
        ranges = (self._range(), self._range(), self._range())
        return SensorBatch(ranges, PositionFix(self.north, self.east), HeadingReading(self.heading))

    def frames(self) -> list[Frame]:
        """This cycle's CAN frames (a secured one flagged CAN FD, as :func:`~controller.firmware.frame_of` flags it)."""
        return [Frame(i, d, FLAG_FD if len(d) > 8 else 0) for i, d in self.encoder.encode(self.batch())]


def first_fv(rng: random.Random) -> int:
    """Where a run's freshness values start: 0, anywhere, just below a carry into FreshnessHigh, or the wrap."""
    return rng.choice((0, rng.randrange(1 << 32), (1 << 8) - rng.randrange(1, 8), (1 << 24) - rng.randrange(1, 40),
                       (1 << 32) - rng.randrange(1, 40)))  # fmt: skip


RunFn = Callable[[random.Random, ControllerConfig, int, float, Path], "Comparison"]
"""One run of the oracle: (rng, configuration, ticks, fault rate, library) → its comparison."""
