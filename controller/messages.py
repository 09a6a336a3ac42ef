"""What crosses the controller's boundary: sensor readings in, steering commands out.

Units at the boundary (``docs/ARCHITECTURE.md``, "Runtime contracts"): ranges in whole cm (uint16), positions in
metres in a local North-East frame, heading in radians clockwise from north,
steering in degrees clockwise-positive, speed in m/s. Every link decodes its
frames into these values and encodes commands from them; nothing else in the
controller knows about bytes.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Final

RANGE_MAX_CM: Final = 0xFFFF
"""Largest value a uint16 range can carry: every link's "no echo / invalid" marker (the one definition)."""

SONAR_MAX_CM: Final = 765
"""An XL-MaxSonar's largest reading, which it reports when it sees nothing: a plausible "far away"
(the sensor state's default maximum, MaxBotix ASCII's clamp, MAVLink's ``max_distance``)."""


class Sonar(enum.IntEnum):
    """Sonar index, the order of every (left, front, right) triple in the project."""

    LEFT = 0
    FRONT = 1
    RIGHT = 2


@dataclass(frozen=True, slots=True)
class SonarReading:
    """One range from one sonar, as received (not yet checked for plausibility)."""

    sonar: Sonar
    range_cm: int


@dataclass(frozen=True, slots=True)
class PositionFix:
    """Robot position in the local North-East frame (metres)."""

    north_m: float
    east_m: float


@dataclass(frozen=True, slots=True)
class HeadingReading:
    """Robot heading, radians clockwise from north."""

    heading_rad: float


Reading = SonarReading | PositionFix | HeadingReading


class Mode(enum.IntEnum):
    """What the controller is doing; sent with every command and in the status frame."""

    STOP = 0
    """Failsafe or not started: wheels stopped."""
    AVOID = 1
    """A sonar is blocked: the policy's manoeuvre."""
    GOAL = 2
    """The way is clear: steering to the goal."""
    ARRIVED = 3
    """Within the arrival radius of the goal: stopped on purpose."""


@dataclass(frozen=True, slots=True)
class SteeringCommand:
    """One command per tick."""

    tick: int
    mode: Mode
    class_id: int
    """The steering table's class (0 when goal seeking or stopped)."""
    steering_deg: float
    """Clockwise-positive steering angle, degrees, in [-180, 180]."""
    speed_mps: float
    """Forward speed; 0 on STOP and ARRIVED."""

    @property
    def is_stop(self) -> bool:
        return self.speed_mps == 0.0
