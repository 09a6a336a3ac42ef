"""The C controller step ≡ the Python Controller: byte-identical frames out for the same frames in."""

from __future__ import annotations

import ctypes
import random
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller import goal
from controller.codecs import can_codec
from controller.firmware import FLAG_ERROR, FLAG_EXTENDED, FLAG_REMOTE, REJECT_REASONS, FirmwareStep, Frame
from controller.loop import ControllerConfig
from controller.policies import PolicyInput, TablePolicy, integer_getter, make_policy
from export.controller_sil import build_library
from hil.firmware.oracle import (
    PythonStep,
    compare,
    crafted,
    frames_difference,
    random_config,
    replay_recording,
    run_oracle,
    traffic,
)
from hil.lockstep import run_lockstep
from hil.trial import TrialSpec, controller_config
from hil.wire.faults import FaultConfig
from tests.firmware.conftest import sanitizer_env
from training.rl_common import CONFIGURATIONS

ALL_FAULTS = (
    "drop=0.05,delay=0.05/2,corrupt=0.05,duplicate=0.05,stuck=0.01/4,burst=0.01/3,disconnect=0.005/5,"
    "foreign=@30+10/2,garbage=@50+10,reorder=@70+6,reboot=@90+6"
)
SENSOR_NAMES = can_codec.SENSOR_FRAMES


def test_seeded_faulty_traffic_is_byte_identical(library: Path) -> None:
    result = run_oracle(30_000, seed=1, library=library)
    assert result.differing_bytes == 0, result.first_difference
    assert result.ticks == 30_000 and result.frames > 30_000
    can_reasons = REJECT_REASONS[: REJECT_REASONS.index("garbage")]  # the serial protocol's come after
    assert set(result.rejected) == set(can_reasons)  # every check of the CAN step was exercised


def test_every_mode_occurs_in_the_traffic() -> None:
    rng = random.Random(5)
    modes: set[int] = set()
    for _ in range(12):  # seeded configurations until every mode has occurred
        config = random_config(rng)
        model = PythonStep(config)
        for tick, frames in enumerate(traffic(rng, config, 1500)):
            modes.add(model.step(frames, tick)[0][1][0])
        if modes == {0, 1, 2, 3}:
            break
    assert modes == {0, 1, 2, 3}  # STOP, AVOID, GOAL, ARRIVED


def test_the_oracle_notices_a_different_controller(library: Path) -> None:
    """A C step with another threshold decides otherwise: the comparison is a real check."""
    rng = random.Random(2)
    config = random_config(rng)
    model, firmware = PythonStep(config), FirmwareStep(library, replace(config, threshold_cm=60.0))
    differing = sum(
        frames_difference(model.step(f, k), firmware.step(f, k)) for k, f in enumerate(traffic(rng, config, 500))
    )
    assert differing > 0


@pytest.mark.parametrize(("model_floor", "step_floor"), [(30, 0), (20, 21), (0, 20)])
def test_the_oracle_notices_a_different_sonar_floor(library: Path, model_floor: int, step_floor: int) -> None:
    """A floor off by one cm between the model and the step shows in the frames: the floor is compared too."""
    rng = random.Random(4)
    config = replace(random_config(rng), sonar_floor_cm=model_floor, require_position=True, require_heading=True)
    model, firmware = PythonStep(config), FirmwareStep(library, replace(config, sonar_floor_cm=step_floor))
    differing = sum(
        frames_difference(model.step(f, k), firmware.step(f, k)) for k, f in enumerate(traffic(rng, config, 2000))
    )
    assert differing > 0


def test_the_random_configurations_vary_the_sonar_floor() -> None:
    rng = random.Random(0)
    floors = {random_config(rng).sonar_floor_cm for _ in range(60)}
    assert {0, 15, 20, 30} <= floors


# --- hypothesis: any frames, any order, any length --------------------------------------------


def _sensor_frame() -> st.SearchStrategy[Frame]:
    alive = st.integers(0, 255)
    sonar = st.builds(
        lambda left, front, right, a: crafted(
            "SONAR_RANGES", {"Left": left, "Front": front, "Right": right, "AliveCounter": a}
        ),
        *[st.sampled_from((0, 5, 19, 20, 21, 29, 30, 31, 300, 765, 766, 0xFFFF)) | st.integers(0, 0xFFFF)] * 3,
        alive,
    )
    position = st.builds(
        lambda n, e, a: crafted("POSITION", {"North": n, "East": e, "AliveCounter": a}),
        st.integers(-(1 << 23), (1 << 23) - 1) | st.integers(-2000, 12000),
        st.integers(-(1 << 23), (1 << 23) - 1) | st.integers(-2000, 12000),
        alive,
    )
    heading = st.builds(
        lambda h, a: crafted("HEADING", {"Heading": h, "AliveCounter": a}),
        st.integers(-32768, 32767) | st.integers(-31416, 31416),
        alive,
    )
    return sonar | position | heading


_GARBAGE = st.builds(
    Frame,
    st.sampled_from((0x100, 0x110, 0x111, 0x200, 0x210, 0x7FF, 0x1FFFFFFF)) | st.integers(0, 0x7FF),
    st.binary(max_size=12),
    st.sampled_from((0, 0, 0, FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR, 7)),
)
_TICKS = st.lists(st.lists(_sensor_frame() | _GARBAGE, max_size=6), min_size=1, max_size=40)
_CONFIGS = st.sampled_from(
    [
        ControllerConfig(goal_ne=(5.0, 5.0), workspace_ne_m=(-1.0, 11.0, -1.0, 11.0), arrival_radius_m=2.0),
        ControllerConfig(goal_ne=(-3.0, 8000.0), stale_ticks=1, require_heading=False, status_every_ticks=2),
        ControllerConfig(goal_ne=(0.0, 0.0), require_position=False, arbitrate=False, max_steering_step_deg=None),
        ControllerConfig(goal_ne=(5.0, 5.0), workspace_ne_m=(-1.0, 11.0, -1.0, 11.0), sonar_floor_cm=20),
        ControllerConfig(goal_ne=(-3.0, 8000.0), min_range_cm=5, sonar_floor_cm=30, status_every_ticks=2),
    ]
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(config=_CONFIGS, ticks=_TICKS)
def test_any_frame_sequence_is_byte_identical(
    library: Path, config: ControllerConfig, ticks: list[list[Frame]]
) -> None:
    result = compare(ticks, config, library)
    assert result.differing_bytes == 0, result.first_difference


@settings(max_examples=150, deadline=None)
@given(ticks=st.lists(st.lists(_GARBAGE, max_size=6), min_size=1, max_size=30))
def test_frames_that_fail_their_checks_never_move_the_robot(library: Path, ticks: list[list[Frame]]) -> None:
    config = ControllerConfig(goal_ne=(5.0, 5.0))
    firmware = FirmwareStep(library, config)
    for tick, frames in enumerate(ticks):
        command = firmware.step([f for f in frames if not _valid(f)], tick)[0]
        assert command[1][0] == 0 and command[1][4:6] == b"\x00\x00"  # STOP, speed 0


def _valid(frame: Frame) -> bool:
    """A frame that passes the id, DLC and CRC checks (the rare garbage that does is left out)."""
    spec = {can_codec.frame_id(n): can_codec.frame(n) for n in SENSOR_NAMES}.get(frame.arbitration_id)
    if spec is None or frame.flags or len(frame.data) != 8:
        return False
    return frame.data[7] == spec.checksum(frame.data)


# --- recorded bench traffic -------------------------------------------------------------------


@pytest.mark.parametrize(("world", "obstacles"), CONFIGURATIONS)
def test_recorded_bench_traffic_of_the_nine_configurations(
    library: Path, tmp_path: Path, world: str, obstacles: int
) -> None:
    spec = TrialSpec(world, obstacles, 4, "can", step_limit=150, record_path=tmp_path / "run.blf")
    run_lockstep(spec, TablePolicy())
    ticks, differing = replay_recording(tmp_path / "run.blf", controller_config(spec.scenario()), library)
    assert ticks > 20 and differing == 0


def test_recorded_bench_traffic_with_every_fault_kind(library: Path, tmp_path: Path) -> None:
    spec = TrialSpec("free", 50, 3, "can", step_limit=200, record_path=tmp_path / "faulty.blf",
                     faults=FaultConfig.parse(ALL_FAULTS, 3), stop_at_goal=False)  # fmt: skip
    run = run_lockstep(spec, TablePolicy())
    assert run["controller"]["link_rejected"] and run["controller"]["stop_events"] > 0
    ticks, differing = replay_recording(tmp_path / "faulty.blf", controller_config(spec.scenario()), library)
    assert ticks == 200 and differing == 0


# --- sanitizers -------------------------------------------------------------------------------


@pytest.mark.parametrize("link", ["can", "serial"])
def test_the_step_is_clean_under_asan_and_ubsan(link: str) -> None:
    """The oracle's traffic (garbage, truncation, overlong frames, split streams) through an ASan/UBSan build."""
    command = [sys.executable, "-m", "hil.firmware.oracle", "--ticks", "3000", "--sanitize", "--link", link]
    done = subprocess.run(command, capture_output=True, text=True, env=sanitizer_env(), timeout=300, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "0 differing bytes" in done.stdout and "runtime error" not in done.stderr


# --- the fixed-point kernel inside the step ---------------------------------------------------


def test_the_step_with_the_perceptron_kernel_is_byte_identical(kernel_export: Path, tmp_path: Path) -> None:
    """pqlf_classify_cm called from the step ≡ FixedPointPolicy in the Controller (arbitration included)."""
    kernel_library = build_library(tmp_path / "kernel", kernel_artifacts=kernel_export)
    policy = make_policy("fixed", kernel_export)
    rng = random.Random(11)
    for _ in range(4):
        config = replace(random_config(rng), arbitrate=rng.random() < 0.5)
        result = compare(traffic(rng, config, 2500), config, kernel_library, policy)
        assert result.differing_bytes == 0, result.first_difference


def test_the_step_with_the_pqlf_kernel_is_byte_identical(pqlf_kernel_export: Path, tmp_path: Path) -> None:
    """pqlf_classify_goal called from the step, on the integer geometry ≡ FixedPointPolicy in the Controller."""
    kernel_library = build_library(tmp_path / "kernel", kernel_artifacts=pqlf_kernel_export)
    policy = make_policy("fixed", pqlf_kernel_export)
    assert policy.model.n_inputs == 5
    rng = random.Random(12)
    for _ in range(4):
        config = replace(random_config(rng), arbitrate=rng.random() < 0.5)
        result = compare(traffic(rng, config, 2500), config, kernel_library, policy)
        assert result.differing_bytes == 0, result.first_difference


def test_the_goal_inputs_are_the_fixed_policys_on_every_bearing_and_distance(library: Path) -> None:
    """pqlf_i_goal_inputs ≡ the fixed policy's conversion of the integer geometry, exhaustively:
    every bearing in (−π, π] (1e-4 rad) and every distance up to 40 m (mm), the ties included."""
    c_inputs = ctypes.CDLL(str(library)).pqlf_i_goal_inputs
    mrad, cm = ctypes.c_int32(), ctypes.c_int32()
    wide = -(2**31), 2**31 - 1
    bearing = integer_getter("goal_bearing_rad", 1000, *wide)
    distance = integer_getter("goal_distance_m", 100, *wide)
    for units in range(-goal.PI_UNITS + 1, goal.PI_UNITS + 1):
        c_inputs(1, units, 0, ctypes.byref(mrad), ctypes.byref(cm))
        assert mrad.value == bearing(PolicyInput((0, 0, 0), 0.0, 0.0, units, 0)), units
    for mm in range(0, 40_001):
        c_inputs(1, 0, mm, ctypes.byref(mrad), ctypes.byref(cm))
        assert cm.value == distance(PolicyInput((0, 0, 0), 0.0, 0.0, 0, mm)), mm
    c_inputs(0, 15, 15, ctypes.byref(mrad), ctypes.byref(cm))
    assert (mrad.value, cm.value) == (0, 0)  # unknown geometry: what the controller passes, (0, 0)
