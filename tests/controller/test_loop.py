"""The controller tick and the loop: goal seeking, arbitration, the link-independent failsafe faults,
internal errors, and the deadline logic on the simulated clock."""

from __future__ import annotations

import itertools
import math
import time

import pytest

from controller import failsafe, goal
from controller.errors import LinkError
from controller.goal import POLICY_CLEAR_WHILE_BLOCKED, POLICY_MANOEUVRE_WHILE_CLEAR
from controller.link import FaultFlag
from controller.loop import (
    POLICY_INVALID_CLASS,
    Controller,
    ControllerConfig,
    MonotonicClock,
    Percentiles,
    SimulatedClock,
    run_loop,
)
from controller.messages import HeadingReading, Mode, PositionFix, Sonar, SonarReading
from controller.policies import Policy, PolicyInput, TablePolicy, integer_getter
from controller.replay import MemoryLink
from controller.steering import STEERING_TABLE
from controller.trace import Trace

PERIOD = 100_000_000
FAR, NEAR = 80, 10


def readings(ranges=(FAR, FAR, FAR), position=(0.0, 0.0), heading=0.0, skip=()):
    """One tick's worth of readings; ``skip`` leaves sensors out ("left", "position", ...)."""
    out = [SonarReading(s, r) for s, r in zip(Sonar, ranges, strict=True) if s.name.lower() not in skip]
    if "position" not in skip:
        out.append(PositionFix(*position))
    if "heading" not in skip:
        out.append(HeadingReading(heading))
    return out


def make(policy=None, **overrides):
    overrides.setdefault("goal_ne", (10.0, 0.0))
    link = MemoryLink()
    controller = Controller(link, policy or TablePolicy(), ControllerConfig(**overrides))
    return link, controller


def run_ticks(link, controller, per_tick):
    """Inject each entry of ``per_tick`` (a list of readings) and tick once; the commands."""
    commands = []
    for k, batch in enumerate(per_tick):
        link.inject(*batch)
        commands.append(controller.tick(k * PERIOD))
    return commands


class ConstantPolicy(Policy):
    name = "constant"

    def __init__(self, answer):
        self.answer = answer
        self.seen = []

    def decide(self, obs: PolicyInput) -> int:
        self.seen.append(obs)
        return self.answer


class RaisingPolicy(Policy):
    def decide(self, obs: PolicyInput) -> int:
        raise RuntimeError("bug in the policy")


# --- goal seeking and arbitration ------------------------------------------------------------


@pytest.mark.parametrize(("east", "sign"), [(5.0, 1), (-5.0, -1)], ids=["goal-right", "goal-left"])
def test_goal_seeking_on_both_sides_with_the_per_tick_limit(east, sign):
    link, controller = make(goal_ne=(5.0, east), max_steering_step_deg=20.0)
    commands = run_ticks(link, controller, [readings()] * 4)
    assert [c.mode for c in commands] == [Mode.GOAL] * 4
    assert [c.steering_deg for c in commands] == pytest.approx([sign * 20, sign * 40, sign * 45, sign * 45])
    assert all(c.speed_mps == 0.2 and c.class_id == 0 for c in commands)
    assert link.commands == commands


def test_goal_seeking_wraps_around():
    link, controller = make(goal_ne=(-10.0, -1.0), max_steering_step_deg=None)  # almost behind, to the left
    [command] = run_ticks(link, controller, [readings(heading=math.radians(175.0))])
    expected = math.degrees(math.atan2(-1.0, -10.0)) - 175.0 + 360.0  # ≈ 10.7°, not −349°
    assert command.steering_deg == pytest.approx(expected, abs=0.01)  # integer geometry: 0.01° steps
    assert 0 < command.steering_deg < 20


@pytest.mark.parametrize("row", STEERING_TABLE[1:], ids=lambda r: r.name)
def test_every_blocked_pattern_is_the_tables_manoeuvre(row):
    link, controller = make()
    ranges = tuple(NEAR if blocked else FAR for blocked in row.blocked)
    [command] = run_ticks(link, controller, [readings(ranges)])
    assert (command.mode, command.class_id, command.steering_deg) == (
        Mode.AVOID,
        row.class_id,
        row.steering_deg,
    )
    assert command.speed_mps == (0.2 if row.steering_deg == 0 else 0.0)  # turns on the spot, the corridor drives on


def test_the_policy_picks_the_manoeuvre_when_blocked():
    policy = ConstantPolicy(6)
    link, controller = make(policy)
    [command] = run_ticks(link, controller, [readings((FAR, NEAR, FAR))])
    assert (command.class_id, command.steering_deg) == (6, -90.0)


def test_policy_clear_while_blocked_falls_back_to_the_table_and_is_counted():
    link, controller = make(ConstantPolicy(0))
    [command] = run_ticks(link, controller, [readings((NEAR, FAR, FAR))])
    assert (command.mode, command.class_id, command.steering_deg) == (Mode.AVOID, 4, 45.0)
    assert controller.decision_counts[POLICY_CLEAR_WHILE_BLOCKED] == 1


def test_policy_manoeuvre_while_clear_is_overruled_by_goal_seeking():
    link, controller = make(ConstantPolicy(7))
    [command] = run_ticks(link, controller, [readings()])
    assert command.mode is Mode.GOAL
    assert controller.decision_counts[POLICY_MANOEUVRE_WHILE_CLEAR] == 1


def test_without_arbitration_the_policys_class_is_executed_as_it_is():
    """The ablation switch: "clear" while blocked steers to the goal, a manoeuvre while clear is made; no counts."""
    link, controller = make(ConstantPolicy(0), arbitrate=False)
    [command] = run_ticks(link, controller, [readings((NEAR, FAR, FAR))])
    assert (command.mode, command.class_id, command.speed_mps) == (Mode.GOAL, 0, 0.2)
    link, controller = make(ConstantPolicy(7), arbitrate=False)
    [command] = run_ticks(link, controller, [readings()])
    assert (command.mode, command.class_id, command.steering_deg) == (Mode.AVOID, 7, 180.0)
    assert not controller.overrides


def test_invalid_policy_class_uses_the_table():
    link, controller = make(ConstantPolicy(9))
    [command] = run_ticks(link, controller, [readings((FAR, NEAR, FAR))])
    assert command.class_id == 1
    assert controller.decision_counts[POLICY_INVALID_CLASS] == 1


def test_policy_sees_bearing_and_distance_relative_to_heading():
    policy = ConstantPolicy(0)
    link, controller = make(policy, goal_ne=(3.0, 4.0))
    run_ticks(link, controller, [readings(heading=math.radians(90.0))])
    obs = policy.seen[0]
    assert obs.ranges_cm == (FAR, FAR, FAR)
    assert obs.goal_distance_m == pytest.approx(5.0)
    assert math.degrees(obs.goal_bearing_rad) == pytest.approx(math.degrees(math.atan2(4.0, 3.0)) - 90.0, abs=0.01)


def test_policy_sees_the_integer_geometry_the_c_step_converts():
    """The fixed policy converts the integer geometry, not its float copy (a tie survives only there)."""
    policy = ConstantPolicy(0)
    link, controller = make(policy, goal_ne=(3.0, 4.0))
    run_ticks(link, controller, [readings(heading=math.radians(90.0))])
    obs = policy.seen[0]
    assert obs.goal_distance_mm == 5000
    assert obs.goal_bearing_units / goal.ANGLE_PER_RAD == obs.goal_bearing_rad
    bearing_mrad = integer_getter("goal_bearing_rad", 1000, -4000, 4000)
    tie = obs._replace(goal_bearing_rad=5005 / goal.ANGLE_PER_RAD, goal_bearing_units=5005)  # float: 500.49999999999994
    assert bearing_mrad(tie) == 501 and bearing_mrad(tie._replace(goal_bearing_units=None)) == 500


def test_arrival_stops_and_latches():
    link, controller = make(goal_ne=(1.0, 0.0), arrival_radius_m=0.3)
    commands = run_ticks(
        link,
        controller,
        [readings(position=(0.5, 0.0)), readings(position=(0.75, 0.0)), readings(position=(0.6, 0.0))],
    )
    assert [c.mode for c in commands] == [Mode.GOAL, Mode.ARRIVED, Mode.ARRIVED]
    assert commands[1].speed_mps == 0.0 and commands[1].is_stop


def test_arrival_wins_over_a_blocked_sonar_but_not_over_the_failsafe():
    link, controller = make(goal_ne=(0.0, 0.0))
    commands = run_ticks(link, controller, [readings((NEAR, NEAR, NEAR)), readings(heading=math.nan)])
    assert [c.mode for c in commands] == [Mode.ARRIVED, Mode.STOP]


def test_sonar_only_controller_drives_straight_without_position():
    link, controller = make(require_position=False, require_heading=False)
    commands = run_ticks(link, controller, [readings(skip=("position", "heading"))] * 2)
    assert [(c.mode, c.steering_deg) for c in commands] == [(Mode.GOAL, 0.0)] * 2


# --- the failsafe, faults that need no particular link ---------------------------------------


def assert_stops_within_3_then_resumes(commands, fault_start, resume_at):
    modes = [c.mode for c in commands]
    assert Mode.STOP in modes[fault_start : fault_start + 3], modes
    first_stop = modes.index(Mode.STOP, fault_start)
    assert all(m is Mode.STOP for m in modes[first_stop:resume_at]), modes
    assert modes[resume_at] is not Mode.STOP, modes
    assert all(c.is_stop for c in commands if c.mode is Mode.STOP)


@pytest.mark.parametrize("silent", ["left", "front", "right"])
def test_one_sonar_silent(silent):
    link, controller = make()
    script = [readings()] * 3 + [readings(skip=(silent,))] * 5 + [readings()]
    commands = run_ticks(link, controller, script)
    assert_stops_within_3_then_resumes(commands, fault_start=3, resume_at=8)
    assert [c.mode for c in commands[3:5]] == [Mode.GOAL, Mode.GOAL]  # ages 1 and 2 are still fresh
    assert controller.failsafe_counts[f"sonar_stale:{silent}"] == 3
    assert controller.failsafe_counts["sonar_stale"] == 3


def test_all_sonars_silent():
    link, controller = make()
    script = [readings()] * 2 + [readings(skip=("left", "front", "right"))] * 4 + [readings()]
    commands = run_ticks(link, controller, script)
    assert_stops_within_3_then_resumes(commands, fault_start=2, resume_at=6)
    assert controller.failsafe_counts["sonar_stale"] == 2  # two ticks stopped (three sonars each)
    for name in ("left", "front", "right"):
        assert controller.failsafe_counts[f"sonar_stale:{name}"] == 2


def test_position_silent():
    link, controller = make()
    script = [readings()] * 2 + [readings(skip=("position",))] * 4 + [readings()]
    commands = run_ticks(link, controller, script)
    assert_stops_within_3_then_resumes(commands, fault_start=2, resume_at=6)
    assert controller.failsafe_counts[failsafe.POSITION_STALE] == 2


def test_heading_silent():
    link, controller = make()
    script = [readings()] * 2 + [readings(skip=("heading",))] * 4 + [readings()]
    commands = run_ticks(link, controller, script)
    assert_stops_within_3_then_resumes(commands, fault_start=2, resume_at=6)
    assert controller.failsafe_counts[failsafe.HEADING_STALE] == 2


def test_out_of_range_0xffff_stops_at_once_and_resumes_on_the_next_good_range():
    link, controller = make()
    script = [readings()] * 2 + [readings((FAR, 0xFFFF, FAR))] * 2 + [readings()]
    commands = run_ticks(link, controller, script)
    assert [c.mode for c in commands] == [Mode.GOAL, Mode.GOAL, Mode.STOP, Mode.STOP, Mode.GOAL]
    assert controller.failsafe_counts["implausible_range"] == 2
    assert controller.failsafe_counts["implausible_range:front"] == 2


def test_nothing_ever_received_is_missing_and_the_first_good_tick_drives():
    link, controller = make()
    commands = run_ticks(link, controller, [[], [], readings()])
    assert [c.mode for c in commands] == [Mode.STOP, Mode.STOP, Mode.GOAL]
    assert controller.failsafe_counts["sonar_missing"] == 2  # two ticks
    assert controller.failsafe_counts[failsafe.POSITION_MISSING] == 2
    assert controller.failsafe.resumes == 1


def test_goal_steering_restarts_from_zero_after_a_stop():
    link, controller = make(goal_ne=(0.0, 10.0), max_steering_step_deg=30.0)
    script = [readings(), readings(), readings(heading=math.nan), readings()]
    commands = run_ticks(link, controller, script)
    assert [c.steering_deg for c in commands] == [30.0, 60.0, 0.0, 30.0]


def test_transport_failures_are_counted_and_stop_the_robot():
    link, controller = make()
    run_ticks(link, controller, [readings()])
    link.fail_receive = True
    commands = [controller.tick(k * PERIOD) for k in range(1, 5)]
    assert commands[2].mode is Mode.STOP  # the third tick without data
    assert link.rejected["link_error"] == 4
    link.fail_send = True
    controller.tick(5 * PERIOD)
    assert link.rejected["send_error"] == 1


# --- nothing raises out of a tick -----------------------------------------------------------


def test_a_raising_policy_becomes_stop_and_is_counted():
    link, controller = make(RaisingPolicy())
    commands = run_ticks(link, controller, [readings(), readings()])
    assert [c.mode for c in commands] == [Mode.STOP, Mode.STOP]
    assert controller.failsafe_counts[failsafe.INTERNAL_ERROR] == 2
    assert "bug in the policy" in (controller.last_error or "")
    assert len(link.commands) == 2  # the STOP was still sent


class BrokenLink(MemoryLink):
    """A backend with a bug: poll and send raise what they should have counted."""

    def poll(self):
        raise RuntimeError("codec bug")

    def send_command(self, command):
        raise LinkError("not counted by a buggy backend")


def test_a_raising_link_does_not_escape_the_tick():
    link = BrokenLink()
    controller = Controller(link, TablePolicy(), ControllerConfig(goal_ne=(1.0, 1.0)))
    command = controller.tick(0)
    assert command.mode is Mode.STOP
    assert controller.failsafe_counts[failsafe.INTERNAL_ERROR] == 2  # poll, then send
    assert controller.shutdown(PERIOD) is False


# --- shutdown and trace ----------------------------------------------------------------------


def test_shutdown_sends_stop_and_closes_the_trace(tmp_path):
    path = tmp_path / "trace.jsonl"
    link = MemoryLink()
    controller = Controller(link, TablePolicy(), ControllerConfig(goal_ne=(5.0, 0.0)), Trace(path))
    link.inject(*readings())
    controller.tick(0)
    assert controller.shutdown(PERIOD) is True
    assert link.commands[-1].mode is Mode.STOP and link.commands[-1].is_stop
    lines = path.read_text().splitlines()
    assert len(lines) == 1 + 2  # the header, the tick, the final STOP
    assert '"reason": "shutdown"' in lines[-1]
    assert controller.trace is not None and controller.trace.closed


# --- config ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        {"goal_ne": (math.nan, 0.0)},
        {"goal_ne": (0.0, 0.0), "period_ns": 0},
        {"goal_ne": (0.0, 0.0), "stale_ticks": 0},
        {"goal_ne": (0.0, 0.0), "threshold_cm": -1.0},
        {"goal_ne": (0.0, 0.0), "forward_speed_mps": math.inf},
        {"goal_ne": (0.0, 0.0), "long_loop_factor": 0.5},
        {"goal_ne": (0.0, 0.0), "max_steering_step_deg": -5.0},
    ],
)
def test_bad_config_raises_value_error(kwargs):
    with pytest.raises(ValueError):
        ControllerConfig(**kwargs)


# --- the loop on the simulated clock ----------------------------------------------------------


class SlowPolicy(Policy):
    """Makes chosen ticks take simulated time, as a slow computation would."""

    def __init__(self, clock, delays):
        self.clock, self.delays, self.calls = clock, delays, 0

    def decide(self, obs: PolicyInput) -> int:
        delay = self.delays.get(self.calls, 0)
        self.calls += 1
        if delay:
            self.clock.advance(delay)
        return 0


class SensorFeed(MemoryLink):
    """A memory link whose far side sends a full set of readings before every poll, noting the time."""

    def __init__(self, clock):
        super().__init__()
        self.clock, self.poll_times = clock, []

    def _receive_raw(self):
        self.poll_times.append(self.clock.now_ns())
        self.inject(*readings())
        return super()._receive_raw()


def tick_starts(delays, ticks, start_ns=1_000):
    """Run ``ticks`` ticks with the given simulated delays; the stats and the tick start times in ms."""
    clock = SimulatedClock(start_ns)
    link = SensorFeed(clock)
    controller = Controller(link, SlowPolicy(clock, delays), ControllerConfig(goal_ne=(50.0, 0.0)))
    stats = run_loop(controller, clock, max_ticks=ticks)
    assert all(c.mode is Mode.GOAL for c in link.commands)
    return stats, [(t - start_ns) // 1_000_000 for t in link.poll_times]


def test_ticks_start_on_absolute_deadlines():
    stats, starts = tick_starts({}, 5)
    assert starts == [0, 100, 200, 300, 400]
    assert (stats.ticks, stats.long_loops, stats.overruns, stats.skipped_deadlines) == (5, 0, 0, 0)
    assert stats.period_error_ns == Percentiles(0, 0, 0)
    assert stats.lateness_ns == Percentiles(0, 0, 0)


def test_a_long_loop_is_counted_and_the_loop_goes_on_at_the_next_future_deadline():
    stats, starts = tick_starts({3: 150_000_000}, 6)
    assert starts == [0, 100, 200, 300, 500, 600]  # 400 skipped: no catch-up burst
    assert (stats.long_loops, stats.overruns, stats.skipped_deadlines) == (1, 1, 1)
    assert stats.period_error_ns.max == 100_000_000


def test_a_small_overrun_runs_the_next_tick_late_and_keeps_the_grid():
    stats, starts = tick_starts({2: 110_000_000}, 5)
    assert starts == [0, 100, 200, 310, 400]
    assert (stats.long_loops, stats.overruns, stats.skipped_deadlines) == (0, 1, 0)
    assert stats.lateness_ns.max == 10_000_000


def test_a_long_stall_never_bursts():
    stats, starts = tick_starts({1: 1_050_000_000}, 4)
    assert starts == [0, 100, 1200, 1300]
    assert (stats.long_loops, stats.skipped_deadlines) == (1, 10)
    assert all(b - a >= 100 for a, b in itertools.pairwise(starts))


def test_should_stop_and_the_on_advance_hook():
    advances = []
    clock = SimulatedClock(0, on_advance=advances.append)
    _, controller = make()
    stats = run_loop(controller, clock, should_stop=lambda: controller.tick_count >= 3)
    assert stats.ticks == 3
    assert advances == [100_000_000, 200_000_000]


def test_run_loop_on_the_monotonic_clock_keeps_absolute_deadlines():
    clock = MonotonicClock()
    link, controller = make(period_ns=10_000_000)
    for _ in range(3):
        link.inject(*readings())
    started = time.monotonic_ns()
    stats = run_loop(controller, clock, max_ticks=5)
    elapsed = time.monotonic_ns() - started
    assert stats.ticks == 5
    assert 40_000_000 <= elapsed < 400_000_000
    assert stats.compute_ns.max > 0


def test_percentiles_nearest_rank():
    assert Percentiles.of(list(range(1, 101))) == Percentiles(50, 99, 100)
    assert Percentiles.of([7]) == Percentiles(7, 7, 7)
    assert Percentiles.of([]) == Percentiles(0, 0, 0)


# --- the status frame ------------------------------------------------------------------------


def test_status_frame_says_why_the_controller_stopped():
    link, controller = make()
    run_ticks(link, controller, [[], readings(), readings(heading=math.nan), readings()])
    statuses = link.statuses
    assert [s.tick for s in statuses] == [0, 1, 2, 3]
    assert [s.mode for s in statuses] == [Mode.STOP, Mode.GOAL, Mode.STOP, Mode.GOAL]
    assert statuses[0].faults == FaultFlag.SONAR | FaultFlag.POSITION | FaultFlag.HEADING
    assert statuses[1].faults == FaultFlag.NONE
    assert statuses[2].faults == FaultFlag.HEADING


def test_status_frame_flags_rejected_frames_long_loops_and_internal_errors():
    link, controller = make(RaisingPolicy(), status_every_ticks=2)
    link.rejected["checksum"] += 3  # as a codec would count them
    controller.long_loops = 1
    run_ticks(link, controller, [readings(), readings(), readings()])
    assert [s.tick for s in link.statuses] == [0, 2]
    first, second = link.statuses
    assert first.faults == FaultFlag.FRAME | FaultFlag.LONG_LOOP | FaultFlag.INTERNAL
    assert (first.rejected_frames, first.long_loops) == (3, 1)
    assert second.faults == FaultFlag.INTERNAL


class NumpyPolicy(Policy):
    def decide(self, obs: PolicyInput) -> int:
        import numpy as np

        return np.int64(1)  # type: ignore[return-value]


class NonePolicy(Policy):
    def decide(self, obs: PolicyInput) -> int:
        return None  # type: ignore[return-value]


def test_policy_answers_of_the_wrong_type(tmp_path):
    link = MemoryLink()
    trace = Trace(tmp_path / "t.jsonl", flush_every=1, max_buffered=1)
    controller = Controller(link, NumpyPolicy(), ControllerConfig(goal_ne=(5.0, 0.0)), trace)
    link.inject(*readings((FAR, NEAR, FAR)))
    assert controller.tick(0).class_id == 1
    controller.policy = NonePolicy()
    link.inject(*readings((FAR, NEAR, FAR)))
    assert controller.tick(PERIOD).mode is Mode.STOP
    assert controller.failsafe_counts[failsafe.INTERNAL_ERROR] == 1
    controller.shutdown(2 * PERIOD)
    assert trace.errors == 0 and len((tmp_path / "t.jsonl").read_text().splitlines()) == 1 + 3
