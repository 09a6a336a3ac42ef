"""The 100 ms control loop: one tick = poll → sensor state → failsafe → decide → send → status → trace.

:class:`Controller` is the firmware model of one tick. Its compute time (``last_compute_ns``) covers
poll + decode + decide + encode + send of the command; the status frame (every ``status_every_ticks``)
and the trace record come after it, and trace flushing happens between ticks
(:meth:`Controller.housekeeping`). :meth:`Controller.tick` never raises: an unexpected exception inside
it is caught (the one documented catch-all of the controller), counted as ``"internal_error"``, and the
tick commands STOP.

:func:`run_loop` drives it on an injected :class:`Clock` with absolute deadlines ``t0 + k·period``
(never ``sleep(period)``, which drifts); overruns and long loops are counted, and missed deadlines are
skipped, never run in a burst to catch up.
"""

from __future__ import annotations

import math
import time
from array import array
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Final, NamedTuple, Protocol

from controller import failsafe
from controller.execute import (
    DEFAULT_CENTRING_CDEG_PER_CM,
    DEFAULT_CENTRING_MAX_CDEG,
    DEFAULT_CENTRING_RANGE_CM,
    DEFAULT_SPEED_MPS,
    DEFAULT_STEERING_STEP_DEG,
    DEFAULT_TURN_SPEED_MPS,
    Execution,
    execute_class,
)
from controller.failsafe import Failsafe
from controller.goal import (
    ANGLE_PER_RAD,
    MM_PER_M,
    GoalSeeker,
    arbitrate,
    goal_geometry,
    heading_units,
    table_class,
)
from controller.link import ControllerStatus, FaultFlag, Link
from controller.messages import Mode, SteeringCommand
from controller.policies import Policy, PolicyInput
from controller.sensor_state import DEFAULT_MAX_RANGE_CM, SensorLimits, SensorState
from controller.steering import DEFAULT_THRESHOLD_CM, NUM_CLASSES, STEERING_TABLE
from controller.trace import Trace, TraceRecord

POLICY_INVALID_CLASS: Final = "policy_invalid_class"
"""The policy answered something outside 0..7; the table's class was used instead."""

_perf_ns = time.perf_counter_ns
_CLASS_NAMES: Final = tuple(row.name for row in STEERING_TABLE)


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller is tuned by. Raises ``ValueError`` when a value is out of range."""

    goal_ne: tuple[float, float]
    """The goal (north, east), metres, local frame."""
    period_ns: int = 100_000_000
    """Tick period (paper: 100 ms)."""
    stale_ticks: int = 3
    """A reading this many ticks old is stale (see ``controller.sensor_state``)."""
    threshold_cm: float = DEFAULT_THRESHOLD_CM
    """A sonar strictly below this is blocked (paper: 20 cm)."""
    arrival_radius_m: float = 0.25
    """E_th: arrived (stop on purpose) when the goal is closer than this. Kept below the plant's goal radius
    (``sim_stub.DEFAULT_GOAL_RADIUS_M``, 0.3 m, where the bench and the evaluation count a trial as reached)
    by more than the position noise, so the controller never stops short of the circle the world counts."""
    forward_speed_mps: float = DEFAULT_SPEED_MPS
    """Forward speed while goal seeking."""
    avoid_speed_mps: float | None = None
    """Forward speed of a manoeuvre that drives straight on (the corridor class); None = ``forward_speed_mps``."""
    turn_speed_mps: float = DEFAULT_TURN_SPEED_MPS
    """Forward speed of a manoeuvre that turns (steering ≠ 0°): 0 turns on the spot (``controller.execute``)."""
    max_steering_step_deg: float | None = DEFAULT_STEERING_STEP_DEG
    """Largest change of the goal-seeking steering command per tick; None = unlimited."""
    centring_cdeg_per_cm: int = DEFAULT_CENTRING_CDEG_PER_CM
    """Corridor class: steer toward the wider side by this many centidegrees per cm of (right − left);
    0 drives straight on (``controller.execute``)."""
    centring_range_cm: int = DEFAULT_CENTRING_RANGE_CM
    """Corridor class: a range counts for centring up to this many cm."""
    centring_max_cdeg: int = DEFAULT_CENTRING_MAX_CDEG
    """Corridor class: the centring command's limit either way, centidegrees."""
    arbitrate: bool = True
    """Arbitrate the policy's class against the table (``controller.goal.arbitrate``). False executes the
    policy's class as it is (an ablation: no table fallback, no goal seeking forced while clear)."""
    min_range_cm: int = 0
    max_range_cm: int = DEFAULT_MAX_RANGE_CM
    """Plausible sonar ranges (0xFFFF is always invalid)."""
    sonar_floor_cm: int | None = None
    """The sonars' floor: a plausible range at or below it is taken as 0 cm, "this near or nearer", so
    blocked (``controller.sensor_state``). None: the link's (``Link.sonar_floor_cm``: the MaxBotix model's
    on ``serial:maxbotix``, 0 on every other link); 0: an ideal sensor, which changes nothing."""
    workspace_ne_m: tuple[float, float, float, float] = (-1000.0, 1000.0, -1000.0, 1000.0)
    """(north_min, north_max, east_min, east_max) of plausible positions."""
    max_speed_mps: float = 2.0
    """Fastest the robot can really move (bounds plausible position jumps)."""
    position_jump_margin_m: float = 0.1
    require_position: bool = True
    require_heading: bool = True
    """Stop without a usable fix / heading; False makes a sonar-only controller (goal steering 0°)."""
    long_loop_factor: float = 1.2
    """A tick ending later than this many periods after its deadline is a long loop."""
    status_every_ticks: int = 1
    """Send the controller status (``Link.send_status``) every this many ticks; 0 = never."""

    def __post_init__(self) -> None:
        if len(self.goal_ne) != 2 or not all(math.isfinite(v) for v in self.goal_ne):
            raise ValueError(f"goal must be two finite numbers (north, east), got {self.goal_ne}")
        if self.period_ns <= 0:
            raise ValueError(f"period must be positive, got {self.period_ns} ns")
        if not (math.isfinite(self.threshold_cm) and self.threshold_cm > 0):
            raise ValueError(f"threshold must be finite and positive, got {self.threshold_cm}")
        if not (math.isfinite(self.long_loop_factor) and self.long_loop_factor >= 1.0):
            raise ValueError(f"long_loop_factor must be at least 1, got {self.long_loop_factor}")
        if self.status_every_ticks < 0:
            raise ValueError(f"status_every_ticks must not be negative, got {self.status_every_ticks}")
        self.sensor_limits()  # validates the sensor part
        self.execution()  # the speeds and the steering step
        GoalSeeker(self.goal_ne, self.arrival_radius_m)  # validates the goal part

    def execution(self) -> Execution:
        """How the controller executes a class (``controller.execute``)."""
        return Execution(
            self.forward_speed_mps,
            self.avoid_speed_mps,
            self.turn_speed_mps,
            self.max_steering_step_deg,
            self.centring_cdeg_per_cm,
            self.centring_range_cm,
            self.centring_max_cdeg,
        )

    def for_link(self, link: Link[Any]) -> ControllerConfig:
        """This config with its sonar floor decided: its own, or when None the link's."""
        if self.sonar_floor_cm is not None:
            return self
        return replace(self, sonar_floor_cm=link.sonar_floor_cm)

    def sensor_limits(self) -> SensorLimits:
        return SensorLimits(
            stale_ticks=self.stale_ticks,
            min_range_cm=self.min_range_cm,
            max_range_cm=self.max_range_cm,
            sonar_floor_cm=self.sonar_floor_cm or 0,
            workspace_ne_m=self.workspace_ne_m,
            max_speed_mps=self.max_speed_mps,
            position_jump_margin_m=self.position_jump_margin_m,
            period_s=self.period_ns / 1e9,
            require_position=self.require_position,
            require_heading=self.require_heading,
        )


class Controller:
    """The firmware model of one tick. Owns neither the link nor the clock; owns the trace it is given."""

    def __init__(self, link: Link[Any], policy: Policy, config: ControllerConfig, trace: Trace | None = None) -> None:
        self.link = link
        self.policy = policy
        self.config = config = config.for_link(link)
        """The config, its sonar floor decided (:meth:`ControllerConfig.for_link`)."""
        self.trace = trace
        if trace is not None and trace.wants_frames:  # an MCAP trace keeps the raw frames of each tick
            link.raw_tap = trace.record_frame
        self.state = SensorState(config.sensor_limits())
        self.failsafe = Failsafe()
        self.seeker = GoalSeeker(config.goal_ne, config.arrival_radius_m)
        self.overrides: Counter[str] = Counter()
        """Arbitration overrides and invalid policy answers, by kind (see ``controller.goal``)."""
        self.mode_ticks = [0] * len(Mode)
        """Ticks per mode, indexed by ``Mode``."""
        self.tick_count = 0
        """Ticks run so far; the index of the next tick."""
        self.last_command: SteeringCommand | None = None
        self.last_compute_ns = 0
        """poll + decide + send of the latest tick, ``perf_counter_ns``."""
        self.last_error: str | None = None
        """``repr`` of the latest internal error."""
        self.last_reason = ""
        self.last_distance_m = math.nan
        """E on the latest tick (nan when unknown)."""
        self.long_loops = 0
        """Long loops so far (``run_loop`` counts them here; reported in the status frame)."""
        self._reasons: tuple[str, ...] = ()
        self._internal_tick = -1
        self._status_every = config.status_every_ticks
        self._status_rejected = 0
        self._status_long_loops = 0
        self._pose_required = config.require_position and config.require_heading
        """When both are required, the failsafe already guarantees a usable pose."""
        self._threshold = config.threshold_cm
        self._execution = config.execution()
        self._arbitrate = config.arbitrate
        self._previous_cdeg = 0
        self._policy_class = -1
        self._bearing = math.nan

    @property
    def decision_counts(self) -> Counter[str]:
        """Ticks by mode name plus the :attr:`overrides` (a fresh Counter)."""
        counts = Counter({mode.name: self.mode_ticks[mode] for mode in Mode if self.mode_ticks[mode]})
        counts.update(self.overrides)
        return counts

    @property
    def failsafe_counts(self) -> Counter[str]:
        """Ticks stopped by the failsafe, by reason (see ``controller.failsafe``)."""
        return self.failsafe.counts

    def set_goal(self, goal_ne: tuple[float, float]) -> None:
        """A new goal (clears the arrival latch). Raises ``ValueError`` for a non-finite goal."""
        self.seeker.set_goal(goal_ne)

    # --- one tick ----------------------------------------------------------------------------

    def tick(self, now_ns: int) -> SteeringCommand:
        """Run one tick at clock time ``now_ns`` and return the command sent. Never raises."""
        started = _perf_ns()
        k = self.tick_count
        try:
            command = self._step(k)
        except Exception as error:  # the documented catch-all: the tick degrades to STOP
            command = self._internal_error(k, error)
        try:
            sent = self.link.send_command(command)
        except Exception as error:  # same catch-all, for a link that raised what it should have counted
            self._note_internal(k, error)
            sent = False
        self.last_compute_ns = compute_ns = _perf_ns() - started
        if self._status_every and k % self._status_every == 0:
            self._send_status(k, command)
        self._finish(k, now_ns, command, sent, compute_ns)
        return command

    def _step(self, k: int) -> SteeringCommand:
        state = self.state
        state.update(self.link.poll(), k)
        reasons = self._reasons = state.evaluate(k)
        if self.failsafe.assess(reasons):
            self.last_reason = ",".join(reasons)
            self._policy_class, self.last_distance_m, self._bearing = -1, math.nan, math.nan
            return self._command(k, Mode.STOP, 0, 0, 0)
        geometry = self._goal_geometry(k)
        distance, bearing = (math.nan, math.nan) if geometry is None else geometry
        self.last_distance_m, self._bearing = distance / MM_PER_M, bearing / ANGLE_PER_RAD
        if self.seeker.check_arrival(None if geometry is None else geometry[0]):  # unknown never arrives
            self.last_reason, self._policy_class = "arrived", -1
            return self._command(k, Mode.ARRIVED, 0, 0, 0)
        ranges = state.ranges_cm()
        if geometry is None:
            obs = PolicyInput(ranges, 0.0, 0.0, 0, 0)
        else:  # the integer geometry too: the fixed policy converts it exactly, as the C step
            obs = PolicyInput(ranges, self._bearing, self.last_distance_m, geometry[1], geometry[0])
        chosen = self._policy_class = int(self.policy.decide(obs))  # a numpy int would not serialise
        table = table_class(ranges[0], ranges[1], ranges[2], self._threshold)
        if not 0 <= chosen < NUM_CLASSES:
            self.overrides[POLICY_INVALID_CLASS] += 1
            chosen = table
        class_id = chosen
        if self._arbitrate:
            class_id, override = arbitrate(table, chosen)
            if override is not None:
                self.overrides[override] += 1
        bearing_units = 0 if geometry is None else geometry[1]
        steering, speed = execute_class(class_id, bearing_units, self._previous_cdeg, ranges, self._execution)
        self.last_reason = _CLASS_NAMES[class_id] if class_id else "goal"
        return self._command(k, Mode.AVOID if class_id else Mode.GOAL, class_id, steering, speed)

    def _goal_geometry(self, k: int) -> tuple[int, int] | None:
        """(E mm, relative bearing in 1e-4 rad) by the integer geometry; None when position or heading is unusable."""
        state = self.state
        position, heading = state.position_mm, state.heading_rad
        if position is None or heading is None or not math.isfinite(heading):
            return None
        if not self._pose_required and not (state.position_usable(k) and state.heading_usable(k)):
            return None
        return goal_geometry(position[0], position[1], heading_units(heading), self.seeker.goal_mm)

    def _command(self, k: int, mode: Mode, class_id: int, steering_cdeg: int, speed_mmps: int) -> SteeringCommand:
        self._previous_cdeg = steering_cdeg
        self.mode_ticks[mode] += 1
        return SteeringCommand(k, mode, class_id, steering_cdeg / 100, speed_mmps / MM_PER_M)

    def _internal_error(self, k: int, error: Exception) -> SteeringCommand:
        """An exception while deciding: counted, and the tick commands STOP."""
        self._internal_tick = k
        self.failsafe.note(failsafe.INTERNAL_ERROR)
        self.last_error = repr(error)
        self.last_reason = failsafe.INTERNAL_ERROR
        self._policy_class = -1
        return self._command(k, Mode.STOP, 0, 0, 0)

    def _note_internal(self, k: int, error: Exception) -> None:
        """An exception after deciding (sending): counted; the next tick tries again."""
        self._internal_tick = k
        self.failsafe.counts[failsafe.INTERNAL_ERROR] += 1
        self.last_error = repr(error)

    def _send_status(self, k: int, command: SteeringCommand) -> None:
        """The status frame: mode, why stopped, and whether frames were rejected or loops ran long."""
        try:
            rejected = sum(self.link.rejected.values())
            faults = _faults(self._reasons) if command.mode is Mode.STOP else FaultFlag.NONE
            if rejected > self._status_rejected:
                faults |= FaultFlag.FRAME
            if self.long_loops > self._status_long_loops:
                faults |= FaultFlag.LONG_LOOP
            if self._internal_tick == k:
                faults |= FaultFlag.INTERNAL
            self._status_rejected, self._status_long_loops = rejected, self.long_loops
            self.link.send_status(ControllerStatus(k, command.mode, faults, rejected, self.long_loops))
        except Exception as error:  # same catch-all as tick(): a status must never stop the loop
            self._note_internal(k, error)

    def _finish(self, k: int, now_ns: int, command: SteeringCommand, sent: bool, compute_ns: int) -> None:
        self.tick_count = k + 1
        self.last_command = command
        trace = self.trace
        if trace is None:
            return
        state = self.state
        raw = state.raw_ranges_cm()
        ages = state.ages(k)
        position = state.position
        north, east = (None, None) if position is None else position
        trace.record(
            TraceRecord(
                tick=k,
                t_ns=now_ns,
                left_cm=raw[0],
                front_cm=raw[1],
                right_cm=raw[2],
                north_m=north,
                east_m=east,
                heading_rad=state.heading_rad,
                age_left=ages[0],
                age_front=ages[1],
                age_right=ages[2],
                age_position=ages[3],
                age_heading=ages[4],
                policy_class=self._policy_class,
                class_id=command.class_id,
                mode=int(command.mode),
                reason=self.last_reason,
                distance_m=self.last_distance_m,
                bearing_rad=self._bearing,
                steering_deg=command.steering_deg,
                speed_mps=command.speed_mps,
                sent=sent,
                compute_ns=compute_ns,
            )
        )

    # --- around the ticks ----------------------------------------------------------------

    def housekeeping(self) -> None:
        """Work that must not sit inside a tick's timing: flush the trace when due."""
        if self.trace is not None:
            self.trace.flush_if_due()

    def shutdown(self, now_ns: int) -> bool:
        """Send a final STOP (reason ``"shutdown"``), trace it, flush and close the trace.

        Returns whether the link took the command. Never raises.
        """
        k = self.tick_count
        self.last_reason, self._policy_class, self._reasons = "shutdown", -1, ()
        self.last_distance_m = self._bearing = math.nan
        command = self._command(k, Mode.STOP, 0, 0, 0)
        try:
            sent = self.link.send_command(command)
        except Exception as error:  # same catch-all as tick(): shutting down must finish
            self._note_internal(k, error)
            sent = False
        self._send_status(k, command)
        self._finish(k, now_ns, command, sent, 0)
        if self.trace is not None:
            self.trace.close()
        return sent


def _faults(reasons: tuple[str, ...]) -> FaultFlag:
    """The status frame's fault bits for the failsafe reasons of a tick."""
    faults = FaultFlag.NONE
    for reason in reasons:
        if reason.startswith(("sonar_", "implausible_range")):
            faults |= FaultFlag.SONAR
        elif "position" in reason:
            faults |= FaultFlag.POSITION
        elif "heading" in reason:
            faults |= FaultFlag.HEADING
    return faults


# --- clocks ----------------------------------------------------------------------------------


class Clock(Protocol):
    """Monotonic nanoseconds and sleeping to an absolute deadline."""

    def now_ns(self) -> int: ...

    def sleep_until(self, deadline_ns: int) -> None: ...


class MonotonicClock:
    """Real time: ``time.monotonic_ns`` and sleeping to absolute deadlines."""

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> None:
        """Sleep until ``deadline_ns``; returns at once when it has passed."""
        while (remaining := deadline_ns - time.monotonic_ns()) > 0:
            time.sleep(remaining / 1e9)


class SimulatedClock:
    """Time that moves only when someone sleeps: deterministic, instant.

    ``on_advance(now_ns)`` is called after every advance, so a lockstep bench
    can step its plant while the controller "sleeps".
    """

    def __init__(self, start_ns: int = 0, on_advance: Callable[[int], None] | None = None) -> None:
        self._now = start_ns
        self.on_advance = on_advance

    def now_ns(self) -> int:
        return self._now

    def sleep_until(self, deadline_ns: int) -> None:
        if deadline_ns > self._now:
            self._now = deadline_ns
            if self.on_advance is not None:
                self.on_advance(deadline_ns)

    def advance(self, delta_ns: int) -> None:
        """Let ``delta_ns`` pass (for a test that makes a tick take time)."""
        self.sleep_until(self._now + delta_ns)


# --- the loop --------------------------------------------------------------------------------


class Percentiles(NamedTuple):
    """Nearest-rank p50, p99 and the maximum, in nanoseconds (0 for no samples)."""

    p50: int
    p99: int
    max: int

    @classmethod
    def of(cls, samples: array[int] | list[int]) -> Percentiles:
        if not samples:
            return cls(0, 0, 0)
        ordered = sorted(samples)
        n = len(ordered)
        return cls(ordered[max(0, math.ceil(0.5 * n) - 1)], ordered[max(0, math.ceil(0.99 * n) - 1)], ordered[-1])


@dataclass(frozen=True)
class LoopStats:
    """What :func:`run_loop` measured."""

    ticks: int
    long_loops: int
    """Ticks that ended more than ``long_loop_factor × period`` after their deadline."""
    overruns: int
    """Ticks that ended after the next deadline (long loops included)."""
    skipped_deadlines: int
    """Deadlines passed over after long loops (never run as a burst)."""
    period_error_ns: Percentiles
    """|interval between consecutive tick starts − period|."""
    lateness_ns: Percentiles
    """Tick start − its deadline."""
    compute_ns: Percentiles
    """poll + decide + send per tick (``perf_counter_ns``)."""

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in ("ticks", "long_loops", "overruns", "skipped_deadlines"):
            out[name] = getattr(self, name)
        for name in ("period_error_ns", "lateness_ns", "compute_ns"):
            out[name] = getattr(self, name)._asdict()
        return out

    def format(self) -> str:
        """A few human lines (µs)."""

        def us(p: Percentiles) -> str:
            return f"p50 {p.p50 / 1e3:.1f} µs, p99 {p.p99 / 1e3:.1f} µs, max {p.max / 1e3:.1f} µs"

        return (
            f"ticks {self.ticks}, long loops {self.long_loops}, overruns {self.overruns}, "
            f"skipped deadlines {self.skipped_deadlines}\n"
            f"period error: {us(self.period_error_ns)}\n"
            f"lateness:     {us(self.lateness_ns)}\n"
            f"compute:      {us(self.compute_ns)}"
        )


def _never() -> bool:
    return False


def run_loop(
    controller: Controller,
    clock: Clock,
    max_ticks: int | None = None,
    should_stop: Callable[[], bool] = _never,
    after_tick: Callable[[Controller, SteeringCommand], None] | None = None,
) -> LoopStats:
    """Tick ``controller`` on absolute deadlines of ``clock`` until ``max_ticks`` or ``should_stop()``.

    * a tick whose work ends after the next deadline is an *overrun*; the next tick then starts at
      once (late);
    * a tick that ends more than ``long_loop_factor × period`` (1.2) after its own deadline is a
      *long loop*: counted, and the loop goes on at the next deadline still in the future — the
      missed deadlines are skipped (counted), never run in a burst to catch up.

    ``should_stop`` is checked before sleeping and again on waking;
    ``after_tick`` runs after each tick, outside its compute time (status
    lines). Returns the statistics; does not send the final STOP
    (:meth:`Controller.shutdown` does).
    """
    period = controller.config.period_ns
    long_limit = int(period * controller.config.long_loop_factor)
    deadline = clock.now_ns()
    ticks = long_loops = overruns = skipped = 0
    period_errors, lateness, compute = array("q"), array("q"), array("q")
    previous_start: int | None = None
    while (max_ticks is None or ticks < max_ticks) and not should_stop():
        clock.sleep_until(deadline)
        if should_stop():
            break
        start = clock.now_ns()
        command = controller.tick(start)
        ticks += 1
        compute.append(controller.last_compute_ns)
        lateness.append(start - deadline)
        if previous_start is not None:
            period_errors.append(abs(start - previous_start - period))
        previous_start = start
        controller.housekeeping()
        if after_tick is not None:
            after_tick(controller, command)
        elapsed = clock.now_ns() - deadline
        next_deadline = deadline + period
        if elapsed > period:
            overruns += 1
            if elapsed > long_limit:
                long_loops += 1
                controller.long_loops += 1
                steps = elapsed // period + 1  # the first grid deadline still in the future
                skipped += steps - 1
                next_deadline = deadline + steps * period
        deadline = next_deadline
    return LoopStats(
        ticks,
        long_loops,
        overruns,
        skipped,
        Percentiles.of(period_errors),
        Percentiles.of(lateness),
        Percentiles.of(compute),
    )
