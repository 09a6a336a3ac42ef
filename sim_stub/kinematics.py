"""Differential-drive kinematics of a Pioneer 3-DX sized robot.

Commands are what the controller sends: a steering angle in degrees, clockwise-positive, *relative to
the heading at the moment the command arrives*, and a forward speed in m/s. The plant turns by that
angle at its yaw-rate limit (90°/s by default: a 90° command takes 1 s, 10 ticks) while driving at the
commanded speed, reached within the acceleration limit; a new command replaces the remaining turn, and
speed 0 with a steering angle turns on the spot (:func:`apply_command` says the rest).

Pose: north, east in metres; heading in radians clockwise from north, kept in [-π, π). Motion over a
tick is integrated exactly as a circular arc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim_stub.geometry import wrap_angle
from sim_stub.maps import ROBOT_RADIUS_M


@dataclass(frozen=True)
class RobotConfig:
    """The robot's body and drive limits."""

    radius_m: float = ROBOT_RADIUS_M
    """Collision disc radius (body ≈ 0.45 m long × 0.38 m wide)."""
    max_speed_mps: float = 1.2
    max_yaw_rate_dps: float = 90.0
    """Yaw-rate limit, degrees per second."""
    max_accel_mps2: float = 1.0
    """Forward acceleration / deceleration limit; 0.2 m/s is reached in 0.2 s."""


@dataclass
class RobotState:
    """Mutable pose and drive state."""

    north: float
    east: float
    heading: float
    """Radians clockwise from north, in [-π, π)."""
    speed: float = 0.0
    """Current forward speed, m/s."""
    turn_left_rad: float = 0.0
    """Remaining turn of the last command, radians clockwise."""
    speed_cmd: float = 0.0
    """Last commanded speed, m/s."""


def apply_command(state: RobotState, config: RobotConfig, steering_deg: float, speed_mps: float) -> None:
    """Take a new command; raises ``ValueError`` for a non-finite value.

    - A new command replaces the remaining turn: sent every tick, ``+90`` keeps
      the robot turning right at the rate limit; ``0`` stops the turn.
    - ``+180`` turns clockwise, ``-180`` anticlockwise (the sign is kept).
    - Speed 0 stops the wheels' forward motion; a non-zero steering angle with
      speed 0 turns the robot on the spot (a differential drive can).
    - Speeds are clamped to ``[0, max_speed_mps]`` (no reversing).
    """
    if not (math.isfinite(steering_deg) and math.isfinite(speed_mps)):
        raise ValueError(f"command must be finite, got steering {steering_deg!r}, speed {speed_mps!r}")
    state.turn_left_rad = math.radians(steering_deg)
    state.speed_cmd = min(max(speed_mps, 0.0), config.max_speed_mps)


def advance(state: RobotState, config: RobotConfig, dt_s: float) -> tuple[float, float, float]:
    """The pose (north, east, heading) after ``dt_s`` seconds; updates speed and remaining turn only.

    The caller decides whether the new position is taken (collision check)
    and then stores it in ``state``.
    """
    max_turn = math.radians(config.max_yaw_rate_dps) * dt_s
    turn = min(max(state.turn_left_rad, -max_turn), max_turn)
    state.turn_left_rad -= turn
    dv = config.max_accel_mps2 * dt_s
    v0 = state.speed
    v1 = min(max(state.speed_cmd, v0 - dv), v0 + dv)
    state.speed = v1
    s = 0.5 * (v0 + v1) * dt_s
    h0 = state.heading
    if abs(turn) < 1e-9:
        dn, de = s * math.cos(h0), s * math.sin(h0)
    else:
        r = s / turn
        dn = r * (math.sin(h0 + turn) - math.sin(h0))
        de = -r * (math.cos(h0 + turn) - math.cos(h0))
    return state.north + dn, state.east + de, wrap_angle(h0 + turn)
