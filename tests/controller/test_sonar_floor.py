"""The sonar floor: a MaxBotix sonar reports anything nearer than its floor as the floor, so a reading at or below
the floor means "this near or nearer" and is taken as 0 cm (blocked). The rule in the sensor state, the config's
floor taken from the link, each model's floor on the MaxBotix link, and the robot driven through real ptys: a
front obstacle at 10 cm, read as the XL (20 cm) or the HRLV (30 cm) reads it, makes the controller avoid."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.codecs import serial_codec
from controller.links import open_link, pty_pair
from controller.links.serial_link import SONAR_PORTS, SerialLink
from controller.loop import Controller, ControllerConfig
from controller.messages import RANGE_MAX_CM, HeadingReading, Mode, PositionFix, Sonar, SonarReading
from controller.policies import TablePolicy
from controller.replay import MemoryLink
from controller.sensor_state import SensorLimits, SensorState
from controller.steering import STEERING_TABLE, classify
from tests.controller.test_links_serial import wait_readable

FLOORS = {"xl": 20, "lv": 15, "hrlv": 30}
"""The datasheets' floors in whole cm: XL-MaxSonar 20 cm, LV-MaxSonar 6 in, HRLV-MaxSonar 300 mm."""
GOAL_AHEAD = (5.0, 0.0)
"""North of a robot at the origin heading north: with nothing blocked it steers to the goal, straight on."""


def readings(ranges, position=(0.0, 0.0), heading=0.0):
    return [
        *(SonarReading(s, r) for s, r in zip(Sonar, ranges, strict=True)),
        PositionFix(*position),
        HeadingReading(heading),
    ]


# --- the rule ----------------------------------------------------------------------------------------


def test_a_reading_at_or_below_the_floor_is_zero_and_blocked():
    state = SensorState(SensorLimits(sonar_floor_cm=20))
    state.update(readings((20, 19, 21)), tick=0)
    assert state.evaluate(0) == ()
    assert state.ranges_cm() == (0, 0, 21)
    assert state.raw_ranges_cm() == (20, 19, 21), "the trace keeps what the sensor said"
    assert STEERING_TABLE[classify(state.ranges_cm())].blocked == (True, True, False)


def test_an_implausible_reading_stays_implausible_under_the_floor():
    state = SensorState(SensorLimits(sonar_floor_cm=30, min_range_cm=5))
    state.update(readings((3, RANGE_MAX_CM, 30)), tick=0)
    assert set(state.evaluate(0)) == {"implausible_range:left", "implausible_range:front"}


@given(st.lists(st.integers(0, 800), min_size=3, max_size=3), st.integers(0, 100))
def test_the_floor_maps_exactly_the_readings_at_or_below_it(ranges, floor):
    state = SensorState(SensorLimits(sonar_floor_cm=floor))
    state.update(readings(ranges), tick=0)
    if state.evaluate(0) == ():
        assert state.ranges_cm() == tuple(0 if r <= floor else r for r in ranges)


@given(st.lists(st.integers(0, 765), min_size=3, max_size=3))
def test_floor_zero_changes_nothing(ranges):
    ideal, default = SensorState(SensorLimits(sonar_floor_cm=0)), SensorState()
    for state in (ideal, default):
        state.update(readings(ranges), tick=0)
    assert ideal.ranges_cm() == default.ranges_cm() == tuple(ranges)


@pytest.mark.parametrize("floor", [-1, 765, 1000, 2.5, True])
def test_a_floor_outside_the_plausible_ranges_is_refused(floor):
    with pytest.raises(ValueError, match="sonar_floor_cm"):
        SensorLimits(sonar_floor_cm=floor)
    with pytest.raises(ValueError, match="sonar_floor_cm"):
        ControllerConfig(goal_ne=GOAL_AHEAD, sonar_floor_cm=floor)


def test_the_config_takes_the_links_floor_unless_it_has_its_own():
    link = MemoryLink()
    link.sonar_floor_cm = 30
    assert ControllerConfig(goal_ne=GOAL_AHEAD).for_link(link).sonar_floor_cm == 30
    assert ControllerConfig(goal_ne=GOAL_AHEAD, sonar_floor_cm=0).for_link(link).sonar_floor_cm == 0
    assert Controller(link, TablePolicy(), ControllerConfig(goal_ne=GOAL_AHEAD)).config.sonar_floor_cm == 30
    assert Controller(MemoryLink(), TablePolicy(), ControllerConfig(goal_ne=GOAL_AHEAD)).config.sonar_floor_cm == 0


def tick_once(ranges, floor):
    link = MemoryLink()
    controller = Controller(link, TablePolicy(), ControllerConfig(goal_ne=GOAL_AHEAD, sonar_floor_cm=floor))
    link.inject(*readings(ranges))
    return controller.tick(0)


@pytest.mark.parametrize("floor", [20, 30])
def test_the_controller_avoids_a_reading_at_the_floor(floor):
    assert tick_once((100, floor, 100), 0).mode is Mode.GOAL  # the defect: at the floor, nothing is blocked
    command = tick_once((100, floor, 100), floor)
    assert (command.mode, command.class_id) == (Mode.AVOID, 1)
    assert tick_once((100, floor + 1, 100), floor).mode is Mode.GOAL


# --- the MaxBotix link -------------------------------------------------------------------------------


@pytest.mark.parametrize(("model", "floor"), FLOORS.items())
def test_each_model_carries_its_datasheet_floor(model, floor):
    spec = serial_codec.MAXBOTIX_MODELS[model]
    assert spec.floor_cm == floor
    assert serial_codec.parse_maxbotix(serial_codec.encode_maxbotix(5, model=model), model) == floor


def test_the_links_floor_is_the_models_unless_the_url_says_otherwise():
    masters, paths = zip(*(pty_pair() for _ in range(5)), strict=True)
    ports = "left={}&front={}&right={}&cmd={}".format(*paths[:4])
    try:
        for model, floor in FLOORS.items():
            with open_link(f"serial:maxbotix?model={model}&{ports}") as link:
                assert link.sonar_floor_cm == floor
        with open_link(f"serial:maxbotix?{ports}") as link:
            assert link.sonar_floor_cm == 20  # the default model is the XL
        with open_link(f"serial:maxbotix?model=hrlv&floor=0&{ports}") as link:
            assert link.sonar_floor_cm == 0
        with open_link(f"serial:maxbotix?model=xl&{ports}", floor=25) as link:
            assert link.sonar_floor_cm == 25
        with open_link(f"serial:{paths[4]}") as link:
            assert link.sonar_floor_cm == 0  # binary frames: whole cm of any sensor
        with pytest.raises(ValueError, match="floor"):
            open_link(f"serial:maxbotix?floor=765&{ports}")
        with pytest.raises(ValueError, match="floor"):
            open_link(f"serial:maxbotix?floor=-1&{ports}")
        with pytest.raises(ValueError, match="floor"):
            open_link(f"serial:{paths[4]}?floor=20")
    finally:
        for master in masters:
            master.close()


class MaxbotixWire:
    """Four ptys: the robot end as ``model`` sends (its floor simulated, or the ideal sensor), the controller
    on the slaves through ``serial:maxbotix`` (``query`` added to its URL)."""

    def __init__(self, model: str, simulate_floor: bool, query: str = "") -> None:
        self.masters, paths = zip(*(pty_pair() for _ in range(4)), strict=True)
        names = (*SONAR_PORTS, "cmd")
        self.robot = SerialLink(dict(zip(names, self.masters, strict=True)), "maxbotix", "robot", model=model,
                                simulate_floor=simulate_floor)  # fmt: skip
        url = "serial:maxbotix?model={}&left={}&front={}&right={}&cmd={}".format(model, *paths) + query
        self.link = open_link(url)
        self.sent: dict[str, int] = dict.fromkeys(names, 0)

    def send(self, ranges) -> None:
        written = {name: 0 for name in self.sent}
        for name, sonar in SONAR_PORTS.items():
            written[name] = len(serial_codec.encode_maxbotix(ranges[int(sonar)], model=self.robot.model))
        written["cmd"] = 18  # a POSE frame
        assert self.robot.send_readings(readings(ranges))
        for name, size in written.items():
            wait_readable(self.link.ports[name], size)

    def close(self) -> None:
        self.link.close()
        self.robot.close()


@pytest.mark.parametrize("model", ["xl", "hrlv", "lv"])
def test_a_front_obstacle_at_10_cm_read_at_the_floor_is_avoided(model):
    """A real XL says 20 cm and a real HRLV 30 cm for an obstacle at 10 cm: the controller must still avoid."""
    wire = MaxbotixWire(model, simulate_floor=True)
    try:
        controller = Controller(wire.link, TablePolicy(), ControllerConfig(goal_ne=GOAL_AHEAD))
        assert controller.config.sonar_floor_cm == FLOORS[model]
        wire.send((100, 10, 100))
        command = controller.tick(0)
        assert controller.state.raw_ranges_cm()[1] == FLOORS[model], "the sensor said its floor"
        assert (command.mode, command.class_id) == (Mode.AVOID, 1)
        wire.send((100, 100, 100))
        assert controller.tick(100_000_000).mode is Mode.GOAL
    finally:
        wire.close()


@pytest.mark.parametrize("model", ["xl", "hrlv"])
def test_without_the_floor_the_same_reading_drives_into_the_obstacle(model):
    """The defect the floor fixes, shown: the URL's floor=0 (an ideal sensor) on a real XL or HRLV."""
    wire = MaxbotixWire(model, simulate_floor=True, query="&floor=0")
    try:
        controller = Controller(wire.link, TablePolicy(), ControllerConfig(goal_ne=GOAL_AHEAD))
        wire.send((100, 10, 100))
        assert controller.tick(0).mode is Mode.GOAL
    finally:
        wire.close()


def test_the_ideal_sensor_on_the_bench_sends_10_cm_as_10():
    wire = MaxbotixWire("xl", simulate_floor=False, query="&floor=0")
    try:
        controller = Controller(wire.link, TablePolicy(), ControllerConfig(goal_ne=GOAL_AHEAD))
        wire.send((100, 10, 100))
        command = controller.tick(0)
        assert controller.state.raw_ranges_cm()[1] == 10
        assert (command.mode, command.class_id) == (Mode.AVOID, 1)
    finally:
        wire.close()


# --- the command line --------------------------------------------------------------------------------


def test_the_flag_overrides_the_links_floor_and_its_absence_leaves_it_to_the_link():
    from controller.cli import build_parser, config_from_args

    base = ["--link", "serial:maxbotix?model=hrlv&left=a&front=b&right=c&cmd=d", "--goal", "5,0"]
    assert config_from_args(build_parser().parse_args(base)).sonar_floor_cm is None
    assert config_from_args(build_parser().parse_args([*base, "--sonar-floor-cm", "0"])).sonar_floor_cm == 0
    assert config_from_args(build_parser().parse_args([*base, "--sonar-floor-cm", "25"])).sonar_floor_cm == 25
    with pytest.raises(ValueError, match="sonar_floor_cm"):
        config_from_args(build_parser().parse_args([*base, "--sonar-floor-cm", "800", "--max-range-cm", "765"]))


def test_python_m_controller_with_a_floor_avoids_a_reading_at_it(tmp_path):
    """The real command on a replayed stream in which the front sonar says 20 cm: blocked only with the floor."""
    import json
    import subprocess
    import sys

    from controller.replay import ReplayTick, write_recording
    from tests.controller.test_cli import ROOT, env

    ticks = [ReplayTick(k, tuple(readings((80, 20 if k == 2 else 90, 80), (0.01 * k, 0.0)))) for k in range(6)]
    recording = write_recording(tmp_path / "input.jsonl", ticks)
    modes = {}
    for floor in ("0", "20"):
        trace = tmp_path / f"trace-{floor}.jsonl"
        result = subprocess.run(
            [sys.executable, "-m", "controller", "--link", f"replay:{recording}", "--goal", "5,0", "--policy",
             "table", "--ticks", "5", "--period-ms", "20", "--status-s", "0", "--trace", str(trace),
             "--deterministic-trace", "--sonar-floor-cm", floor],
            capture_output=True, text=True, timeout=60, cwd=ROOT, env=env(),
        )  # fmt: skip
        assert result.returncode == 0, result.stderr
        _, *records = [json.loads(line) for line in trace.read_text().splitlines()]
        modes[floor] = [r["decision"]["mode"] for r in records]
    assert modes["0"] == ["GOAL"] * 5 + ["STOP"]
    assert modes["20"] == ["GOAL", "GOAL", "AVOID", "GOAL", "GOAL", "STOP"]


# --- the C step's configuration ----------------------------------------------------------------------


def test_the_c_step_config_carries_the_floor():
    from controller.firmware import integer_config

    assert integer_config(ControllerConfig(goal_ne=GOAL_AHEAD)).sonar_floor_cm == 0
    assert integer_config(ControllerConfig(goal_ne=GOAL_AHEAD, sonar_floor_cm=30)).sonar_floor_cm == 30
