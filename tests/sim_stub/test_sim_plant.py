"""The plant: kinematics, sonar geometry and error model, collisions, movers, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_stub import Plant, PlantConfig, PoseSensorConfig, Scenario, SonarConfig
from sim_stub.geometry import Boxes, disc_hits_boxes

from .conftest import QUIET, QUIET_SONAR, empty_room

R = 0.23


def _cruise(plant: Plant, ticks: int, steering: float = 0.0, speed: float = 0.2) -> None:
    for _ in range(ticks):
        plant.step(0.1, steering, speed)


# --- kinematics ---------------------------------------------------------------------------------


@pytest.mark.parametrize(("heading", "axis"), [(0.0, 0), (math.pi / 2, 1), (-math.pi / 2, 1)])
def test_heading_is_clockwise_from_north(heading, axis):
    plant = Plant(empty_room(start=(5.0, 5.0), heading=heading), QUIET)
    _cruise(plant, 20)
    moved = plant.position - np.array([5.0, 5.0])
    assert abs(moved[1 - axis]) < 1e-9
    assert math.isclose(abs(moved[axis]), 0.02 * 18 + 0.005 + 0.015)  # 0.2 m/s after a 0.2 s ramp
    assert math.copysign(1, moved[axis]) == (math.copysign(1, math.sin(heading)) if axis else 1)


def test_speed_and_distance():
    plant = Plant(empty_room(start=(5.0, 5.0)), QUIET)
    _cruise(plant, 50)
    assert math.isclose(plant.speed, 0.2)
    assert math.isclose(plant.distance_m, 0.98)
    assert plant.trajectory.shape == (51, 5)


def test_ninety_degrees_take_a_second_and_are_clockwise():
    plant = Plant(empty_room(start=(5.0, 5.0)), QUIET)
    plant.step(0.1, 90.0, 0.2)
    assert math.isclose(plant.heading, math.radians(9.0))
    for _ in range(9):
        plant.step(0.1)  # no new command: the turn goes on
    assert math.isclose(plant.heading, math.pi / 2)
    plant.step(0.1)
    assert math.isclose(plant.heading, math.pi / 2)  # and stops there
    assert plant.position[1] > 5.0  # turning right from north drifts east


def test_a_new_command_replaces_the_remaining_turn_and_180_keeps_its_sign():
    plant = Plant(empty_room(start=(5.0, 5.0)), QUIET)
    plant.step(0.1, 180.0, 0.0)
    plant.step(0.1, 0.0, 0.0)
    assert math.isclose(plant.heading, math.radians(9.0))
    plant.step(0.1, -180.0, 0.0)
    assert math.isclose(plant.heading, 0.0, abs_tol=1e-12)


def test_speed_zero_turns_on_the_spot():
    plant = Plant(empty_room(start=(5.0, 5.0)), QUIET)
    _cruise(plant, 5, steering=-45.0, speed=0.0)
    np.testing.assert_array_equal(plant.position, [5.0, 5.0])
    assert math.isclose(plant.heading, -math.radians(45.0))


def test_bad_commands():
    plant = Plant(empty_room(), QUIET)
    with pytest.raises(ValueError):
        plant.step(0.1, math.nan, 0.2)
    with pytest.raises(ValueError):
        plant.step(0.1, 10.0, None)
    with pytest.raises(ValueError):
        plant.step(0.0)


# --- sonars ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("gap_m", [0.05, 0.2, 0.73, 2.5])
@pytest.mark.parametrize(("heading", "sonar"), [(0.0, 1), (math.pi / 2, 0), (-math.pi / 2, 2)])
def test_a_wall_at_a_known_distance_reads_that_distance(gap_m, heading, sonar):
    """The north wall (north = 10 m) is ``gap_m`` from the body; the sonar facing it reads ``gap_m`` in cm."""
    plant = Plant(empty_room(start=(10.0 - R - gap_m, 5.0), goal=(2.0, 5.0), heading=heading), QUIET)
    assert plant.read_sonars()[sonar] == round(gap_m * 100)
    assert math.isclose(plant.true_ranges_cm()[sonar], gap_m * 100)


def test_a_box_ahead_and_nothing_in_range():
    box = Boxes(np.array([[6.0, 4.5]]), np.array([[6.5, 5.5]]))
    plant = Plant(empty_room(start=(5.0, 5.0), goal=(2.0, 2.0), obstacles=box), QUIET)
    left, front, right = plant.read_sonars()
    assert front == round((1.0 - R) * 100)
    assert left == right == QUIET_SONAR.max_range_cm  # walls are 5 m away: no echo within 4 m


def test_a_post_off_the_axis_is_seen_inside_the_cone_only():
    """A post 15° right of the heading is in the front cone (±30°) only; at 50°, in the right cone only."""
    for angle, sonar in ((15.0, 1), (50.0, 2)):
        at = np.array([5.0, 5.0]) + 1.0 * np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
        plant = Plant(empty_room(start=(5.0, 5.0), obstacles=Boxes.from_centres(at, np.array([0.08, 0.08]))), QUIET)
        ranges = plant.true_ranges_cm()
        assert 60 < ranges[sonar] < 80
        assert all(ranges[k] > 300 for k in range(3) if k != sonar)


def test_min_range_clamp_and_integer_output():
    plant = Plant(empty_room(start=(10.0 - R - 0.005, 5.0), goal=(2.0, 5.0)), QUIET)
    readings = plant.read_sonars()
    assert readings[1] == QUIET_SONAR.min_range_cm
    assert all(isinstance(r, int) for r in readings)


def test_dropouts_happen_at_the_configured_rate():
    config = PlantConfig(sonar=SonarConfig(dropout_prob=0.1))
    plant = Plant(empty_room(), config, seed=5)
    readings = np.array([[r is None for r in plant.read_sonars()] for _ in range(4000)])
    rate = readings.mean()
    assert abs(rate - 0.1) < 4 * math.sqrt(0.1 * 0.9 / readings.size)
    assert Plant(empty_room(), QUIET).read_sonars().count(None) == 0


def test_noise_is_mild_and_centred():
    plant = Plant(empty_room(start=(10.0 - R - 1.0, 5.0), goal=(2.0, 5.0)), PlantConfig(), seed=1)
    fronts = np.array([r for r in (plant.read_sonars()[1] for _ in range(2000)) if r is not None])
    assert abs(fronts.mean() - 100.0) < 0.3
    assert 0.5 < fronts.std() < 2.0


def test_pose_sensors_are_exact_by_default_and_noisy_on_request():
    sc = empty_room(start=(3.0, 4.0), heading=1.0)
    assert Plant(sc).read_position() == (3.0, 4.0)
    assert Plant(sc).read_heading() == 1.0
    noisy = Plant(sc, PlantConfig(pose=PoseSensorConfig(position_sd_m=0.05, heading_sd_deg=2.0)))
    fixes = np.array([noisy.read_position() for _ in range(1000)])
    assert np.allclose(fixes.mean(axis=0), [3.0, 4.0], atol=0.01)
    assert np.allclose(fixes.std(axis=0), 0.05, atol=0.01)
    headings = np.array([noisy.read_heading() for _ in range(1000)])
    assert math.isclose(np.degrees(headings.std()), 2.0, rel_tol=0.15)


# --- collisions -----------------------------------------------------------------------------------


def test_driving_into_a_wall_is_one_static_collision_and_no_penetration():
    plant = Plant(empty_room(start=(9.0, 5.0), goal=(2.0, 5.0)), QUIET)
    _cruise(plant, 100)
    assert plant.collisions_static == 1 and plant.collisions_dynamic == 0
    assert plant.collided and plant.contact_static
    assert plant.contact_ticks > 50
    assert not disc_hits_boxes(plant.position, R, plant.scenario.boxes)
    assert 10.0 - R - 0.021 < plant.position[0] <= 10.0 - R
    _cruise(plant, 30, steering=180.0)  # turn away and leave: the contact ends, no new collision
    assert not plant.contact_static and plant.collisions_static == 1


def test_driving_into_a_mover_is_a_dynamic_collision():
    plant = Plant(empty_room(start=(5.0, 5.0), goal=(5.0, 9.0), movers=[(5.9, 5.0)]), QUIET)
    plant.movers.speed_mps = 0.0  # a standing obstacle
    _cruise(plant, 60)
    assert plant.collisions_dynamic == 1 and plant.collisions_static == 0


def test_movers_wait_for_a_standing_robot_and_stay_in_free_space():
    sc = Scenario.generate("regular", 150, 3)
    plant = Plant(sc, QUIET)
    for _ in range(1500):
        plant.step(0.1, 0.0, 0.0)
        for centre in plant.movers.positions:
            assert not disc_hits_boxes(centre, sc.config.mover_radius_m, sc.boxes)
    assert plant.collisions == 0
    assert np.linalg.norm(plant.movers.positions - sc.mover_starts, axis=1).min() > 0.0  # they did move


# --- determinism ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("map_type", "n"), [("free", 50), ("random", 150)])
def test_two_plants_from_one_seed_agree_tick_for_tick(map_type, n):
    config = PlantConfig(pose=PoseSensorConfig(position_sd_m=0.02, heading_sd_deg=1.0))
    a, b = (Plant(Scenario.generate(map_type, n, 11), config) for _ in range(2))
    rng = np.random.default_rng(0)
    for _ in range(600):
        steering, speed = float(rng.uniform(-180, 180)), float(rng.choice([0.0, 0.2]))
        assert a.read_sonars() == b.read_sonars()
        assert a.read_position() == b.read_position()
        assert a.read_heading() == b.read_heading()
        assert a.step(0.1, steering, speed) == b.step(0.1, steering, speed)
        np.testing.assert_array_equal(a.movers.positions, b.movers.positions)
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    assert a.collisions_static == b.collisions_static and a.collisions_dynamic == b.collisions_dynamic


def test_sensor_seed_changes_noise_not_the_world():
    sc = Scenario.generate("free", 50, 2)
    a, b = Plant(sc, seed=1), Plant(sc, seed=2)
    readings_a, readings_b = [], []
    for _ in range(200):
        readings_a.append(a.read_sonars())
        readings_b.append(b.read_sonars())
        a.step(0.1, 0.0, 0.0)
        b.step(0.1, 0.0, 0.0)
    assert readings_a != readings_b
    np.testing.assert_array_equal(a.movers.positions, b.movers.positions)
