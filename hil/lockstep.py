"""Lockstep: one simulated clock for the plant and the controller, as fast as the machine goes.

The controller runs its own :func:`~controller.loop.run_loop` on a :class:`~controller.loop.SimulatedClock`.
Each time the clock advances to the next deadline, its hook runs the robot side: the last command drives the
plant for one period, the plant's sensors are sampled and sent, and the CAN tap (if recording) writes what
crossed the wire. The bench never calls the controller's decisions: it only moves frames and the plant.
Tick k sees the sensors sampled at k·100 ms; its command drives the plant until (k+1)·100 ms (one tick of
latency, as on the robot).

:func:`drive_controller` is the same tick order without a bus, for the paper's evaluation: the plant's
readings go into a :class:`~controller.replay.MemoryLink` as they are (a sonar dropout is a reading not
sent), the controller ticks, and its command drives the plant: thousands of ticks per second.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.goal import table_class
from controller.loop import Controller, ControllerConfig, SimulatedClock, run_loop
from controller.messages import (
    RANGE_MAX_CM,
    HeadingReading,
    Mode,
    PositionFix,
    Reading,
    Sonar,
    SonarReading,
    SteeringCommand,
)
from controller.policies import Policy
from controller.replay import MemoryLink
from controller.steering import NUM_CLASSES
from hil.firmware.step import make_controller
from hil.plant_trace import PlantTrace
from hil.recording import CanTap
from hil.trial import (
    TrialSpec,
    controller_config,
    controller_report,
    fault_outcomes,
    loop_record,
    new_trace,
    plant_record,
    save_trace,
)
from hil.wire.ends import open_pair
from hil.wire.faults import FaultInjector, FaultyLink
from hil.wire.plant_end import RobotSide
from sim_stub.maps import Scenario
from sim_stub.plant import DEFAULT_GOAL_RADIUS_M, TICK_S, Plant, PlantConfig

_SENSOR_STAMP_S = 1e-6
"""Sensor frames of tick k are stamped k·period + 1 µs + i µs (see :mod:`hil.recording`)."""


def _never() -> bool:
    return False


class Observer:
    """The controller's own record of each tick, read after the tick (never inside it)."""

    def __init__(self) -> None:
        self.modes: list[int] = []
        self.compute_ns = array("q")
        self.commands: list[tuple[int, int, float, float]] = []

    def __call__(self, controller: Controller, command: SteeringCommand) -> None:
        self.modes.append(int(command.mode))
        self.compute_ns.append(controller.last_compute_ns)
        self.commands.append((int(command.mode), command.class_id, command.steering_deg, command.speed_mps))


def run_lockstep(spec: TrialSpec, policy: Policy) -> dict[str, Any]:
    """Run one trial in lockstep; returns its record (see :mod:`hil.metrics`)."""
    plant = spec.make_plant()
    config = controller_config(plant.scenario, spec.sonar)
    period_s = config.period_ns / 1e9
    command_stamp_s = period_s / 2
    injector = FaultInjector(spec.faults)
    trace, trace_buffer = new_trace(deterministic=True, path=spec.trace_path)
    plant_trace = None if trace.mcap is None else PlantTrace(trace.mcap, plant)
    with open_pair(spec.link, spec.link_key()) as pair:
        tap = None
        if spec.record_path is not None:
            if spec.link != "can":
                raise ValueError("--record needs the CAN link (python-can's logger)")
            tap = CanTap(pair.controller_url.split(":", 2)[2], spec.record_path)
        robot = RobotSide(plant, FaultyLink(pair.robot, injector), pair)
        controller = make_controller(spec.firmware, pair.controller, policy, config, trace, spec.model_dir)
        observer = Observer()

        def advance(now_ns: int) -> None:
            t_s = now_ns / 1e9
            if tap is not None:
                tap.drain(t_s - period_s + command_stamp_s)
            robot.actuate()
            robot.sense()
            if plant_trace is not None:
                plant_trace.record(now_ns)
            if tap is not None:
                tap.drain(t_s + _SENSOR_STAMP_S)

        clock = SimulatedClock(0, advance)
        try:
            robot.sense()
            if plant_trace is not None:
                plant_trace.record(0)
            if tap is not None:
                tap.drain(_SENSOR_STAMP_S)
            stop = plant.at_goal if spec.stop_at_goal else _never
            stats = run_loop(controller, clock, spec.step_limit, should_stop=stop, after_tick=observer)
            if plant_trace is not None:
                plant_trace.write_path(clock.now_ns())
            controller.shutdown(clock.now_ns())
            if tap is not None:
                tap.drain(clock.now_ns() / 1e9 + command_stamp_s)
        finally:
            record_file = tap.close() if tap is not None else None
            trace.close()
        robot_report = {
            "commands_received": robot.commands_received,
            "watchdog_stops": robot.watchdog_stops,
            "link_rejected": dict(sorted(robot.link.rejected.items())),
        }
        ctrl = controller_report(controller)
    record = plant_record(spec, plant)
    record.update(loop_record(stats, observer.compute_ns))
    record.update(
        mode="lockstep",
        controller=ctrl,
        robot=robot_report,
        faults={**injector.report(), "outcomes": fault_outcomes(injector.windows, observer.modes, stats.ticks)},
        trace=save_trace(trace_buffer, spec.trace_path),
        record=None if record_file is None else str(record_file),
    )
    record["_commands"] = observer.commands
    record["_compute_ns"] = list(observer.compute_ns)
    record["_trajectory"] = plant.trajectory
    record["_movers"] = plant.mover_trajectory
    record["_truth"] = injector.truth  # what the plant really sent: hil.fault_matrix checks the trace against it
    return record


# --- in one process, without a bus ------------------------------------------------------------


@dataclass
class ControllerRun:
    """What :func:`drive_controller` returns: the plant, the controller and what it sent."""

    plant: Plant
    controller: Controller
    commands: list[SteeringCommand] = field(default_factory=list)
    compute_ns: int = 0
    """Sum of the controller's own tick compute time (poll + decide + send)."""
    class_pairs: NDArray[np.int64] = field(default_factory=lambda: np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64))
    """Deciding ticks per (table class, executed class)."""
    readings: list[list[Reading]] | None = None
    """Each tick's readings, when asked for (to replay the trial into another controller)."""


def memory_readings(plant: Plant) -> list[Reading]:
    """One sample of the plant's sensors as readings, unquantised; a dropout goes as "no measurement" (0xFFFF),
    as the bench's robot sends it (``hil.wire.plant_end``) and a sensor node would: the controller stops for it."""
    ranges = zip(Sonar, plant.read_sonars(), strict=True)
    readings: list[Reading] = [SonarReading(sonar, RANGE_MAX_CM if value is None else int(value))
                               for sonar, value in ranges]  # fmt: skip
    north, east = plant.read_position()
    readings += (PositionFix(north, east), HeadingReading(plant.read_heading()))
    return readings


def drive_controller(
    scenario: Scenario,
    policy: Policy,
    config: ControllerConfig,
    max_ticks: int,
    keep_readings: bool = False,
    plant_config: PlantConfig | None = None,
) -> ControllerRun:
    """Tick a :class:`Controller` on ``scenario``'s plant (``plant_config``, default the plant's own) until the
    goal, a collision or ``max_ticks``."""
    plant = Plant(scenario, plant_config)
    link = MemoryLink(command_encoder=_no_frame)
    run = ControllerRun(plant, Controller(link, policy, config), readings=[] if keep_readings else None)
    controller, pairs, threshold = run.controller, run.class_pairs, config.threshold_cm
    deciding = (Mode.AVOID, Mode.GOAL)
    while plant.ticks < max_ticks and not plant.at_goal(DEFAULT_GOAL_RADIUS_M) and not plant.collided:
        readings = memory_readings(plant)
        if run.readings is not None:
            run.readings.append(readings)
        link.inject(*readings)
        command = controller.tick(plant.ticks * config.period_ns)
        run.compute_ns += controller.last_compute_ns
        run.commands.append(command)
        if command.mode in deciding:
            left, front, right = controller.state.ranges_cm()
            pairs[table_class(left, front, right, threshold), command.class_id] += 1
        plant.step(TICK_S, command.steering_deg, command.speed_mps)
        link.commands.clear()  # kept in ``run.commands``
    return run


def _no_frame(command: SteeringCommand) -> bytes:
    """The in-memory link keeps the command objects; no frame bytes are needed."""
    return b""
