"""Sensor models: three sonars, a position source and a heading sensor.

Sonars (left, front, right) point at heading −90°, 0°, +90° and sit on the body edge. Each beam is a
cone sampled by rays fanning out from the robot centre; the reading is the nearest echo in the cone (the
first echo, as an ultrasonic ranger reports) measured from the body edge, so a wall 20 cm from the body
reads 20 cm whichever sonar faces it. The cones (±30° front, ±60° sides) cover ±150° around the heading
without a gap: the paper's three sensors "covering the semi-circular front". The error model is a
MaxBotix LV-MaxSonar-EZ-class ranger's (:class:`SonarConfig`: 2–400 cm, Gaussian noise, dropouts,
whole cm).

The position source and the heading sensor add optional zero-mean Gaussian noise (off by default: the
paper's GPS is ideal). Each sensor draws from its own generator, so reading one never changes another's
noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_stub.geometry import FloatArray, wrap_angle

SONAR_ANGLES_DEG = (-90.0, 0.0, 90.0)
"""Mount angles of (left, front, right) relative to the heading, degrees clockwise."""


@dataclass(frozen=True)
class SonarConfig:
    """The three sonars' geometry and error model. Ranges in cm.

    Geometry: each sonar sits ``mount_radius_m`` from the centre (by default the collision radius); its
    cone is sampled by ``rays_per_sonar`` rays that fan out from the robot centre, and the mount radius
    is subtracted from the echo. Rays from the three edge points instead would leave a blind strip about
    0.3 m wide at each front shoulder, parallel to the beam edges, that no sonar ever sees (the robot
    would drive into posts there). A wider front cone than ±30° would make obstacles ahead-right read as
    "front", and the table would turn into them.

    Default error model, after a MaxBotix LV-MaxSonar-EZ-class ranger:

    - range 2 cm … 400 cm; nothing in range reads the maximum (as MaxBotix does),
      anything closer than the minimum reads the minimum;
    - Gaussian noise of standard deviation ``noise_cm + noise_frac · range``;
    - each reading independently drops out (``None``) with ``dropout_prob``;
    - output in whole centimetres (``int``).
    """

    half_angle_deg: float = 30.0
    """Front sonar beam half-angle, degrees."""
    side_half_angle_deg: float = 60.0
    """Left / right sonar beam half-angle, degrees (front + sides cover ±150° without a gap)."""
    rays_per_sonar: int = 9
    min_range_cm: int = 2
    max_range_cm: int = 400
    noise_cm: float = 0.5
    """Constant part of the noise standard deviation."""
    noise_frac: float = 0.005
    """Range-proportional part of the noise standard deviation."""
    dropout_prob: float = 0.01
    """Probability that one reading is missing (``None``)."""
    mount_radius_m: float | None = None
    """Distance of each sonar from the robot centre; ``None`` = the robot radius."""

    def __post_init__(self) -> None:
        if not 0 <= self.dropout_prob <= 1:
            raise ValueError(f"dropout probability must be in [0, 1], got {self.dropout_prob}")
        if self.rays_per_sonar < 1 or not (0 <= self.half_angle_deg < 90 and 0 <= self.side_half_angle_deg < 90):
            raise ValueError("need at least one ray and half angles in [0, 90) degrees")
        if not 0 <= self.min_range_cm < self.max_range_cm:
            raise ValueError("need 0 <= min_range_cm < max_range_cm")

    def ray_offsets_rad(self) -> FloatArray:
        """Ray angles relative to the heading (3 · rays,), radians clockwise, sonar-major."""
        halves = (self.side_half_angle_deg, self.half_angle_deg, self.side_half_angle_deg)
        cones = [a + np.linspace(-h, h, self.rays_per_sonar) for a, h in zip(SONAR_ANGLES_DEG, halves, strict=True)]
        return np.radians(np.concatenate(cones))


@dataclass(frozen=True)
class PoseSensorConfig:
    """Noise of the position source and heading sensor (standard deviations)."""

    position_sd_m: float = 0.0
    heading_sd_deg: float = 0.0


def quantise_ranges(
    true_cm: FloatArray, config: SonarConfig, rng: np.random.Generator
) -> tuple[int | None, int | None, int | None]:
    """Noisy whole-cm readings (l, f, r) from true ranges in cm (``inf`` = no echo); ``None`` = dropout."""
    noise = rng.standard_normal(3).tolist()  # Python floats: the same values, faster scalar arithmetic
    drops = rng.random(3).tolist()
    ranges = true_cm.tolist()
    out: list[int | None] = []
    for k in range(3):
        if drops[k] < config.dropout_prob:
            out.append(None)
            continue
        r = ranges[k]
        if r > config.max_range_cm:
            out.append(config.max_range_cm)
            continue
        noisy = r + noise[k] * (config.noise_cm + config.noise_frac * r)
        out.append(min(max(round(noisy), config.min_range_cm), config.max_range_cm))
    return out[0], out[1], out[2]


def noisy_position(
    north: float, east: float, config: PoseSensorConfig, rng: np.random.Generator
) -> tuple[float, float]:
    """The position fix (north, east) in metres."""
    if config.position_sd_m == 0.0:
        return north, east
    dn, de = rng.standard_normal(2) * config.position_sd_m
    return north + float(dn), east + float(de)


def noisy_heading(heading: float, config: PoseSensorConfig, rng: np.random.Generator) -> float:
    """The heading reading, radians clockwise from north in (-π, π] (the controller's convention)."""
    if config.heading_sd_deg == 0.0:
        return heading
    h = heading + float(rng.standard_normal()) * math.radians(config.heading_sd_deg)
    return wrap_angle(h)
