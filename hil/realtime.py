"""Real time: the controller's own 100 ms loop on the monotonic clock; the plant runs beside it.

* ``can`` (python-can ``virtual`` lives in one process): the robot side runs in a
  thread of this process.
* ``serial`` (a pty pair) and ``mavlink`` (UDP on 127.0.0.1): the robot side runs in a
  process of its own (``spawn``), which builds its plant from (world, obstacles, seed)
  and opens its end of the wire; only bytes cross between the processes.

The robot side ticks on absolute deadlines half a period after the controller's
(``t0 + 50 ms + k·100 ms``): it applies the command of the controller's latest tick,
steps the plant 100 ms and sends the sensors the controller's next tick will poll.
The controller gets only its link, its policy and the clock.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from collections.abc import Callable
from typing import Any, Final

from controller.link import Link
from controller.links import SerialLink, open_link
from controller.links.serial_link import PtyMaster
from controller.loop import Controller, MonotonicClock, run_loop
from controller.policies import Policy
from hil.lockstep import Observer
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
from hil.wire.ends import LOOPBACK, free_udp_port, open_can_pair
from hil.wire.faults import FaultInjector, FaultWindow, FaultyLink
from hil.wire.plant_end import RobotSide

START_DELAY_NS: Final = 200_000_000
"""From "go" to the controller's first tick: time for both ends to be ready."""
JOIN_TIMEOUT_S: Final = 10.0


def _sleep_until(deadline_ns: int, stop: Callable[[], bool]) -> None:
    while (remaining := deadline_ns - time.monotonic_ns()) > 0 and not stop():
        time.sleep(min(remaining / 1e9, 0.02))


def robot_loop(
    robot: RobotSide, t0_ns: int, period_ns: int, max_ticks: int, stop: Callable[[], bool], at_goal: Callable[[], None]
) -> None:
    """The robot side on absolute deadlines ``t0 + period/2 + k·period``; tick 0 is sent before t0."""
    robot.sense()
    deadline = t0_ns + period_ns // 2
    while not stop() and robot.tick < max_ticks:
        _sleep_until(deadline, stop)
        if stop():
            break
        robot.actuate(expect_command=False)
        if robot.plant.at_goal():
            at_goal()
        robot.sense()
        deadline += period_ns


def _robot_report(robot: RobotSide) -> dict[str, Any]:
    return {
        "commands_received": robot.commands_received,
        "watchdog_stops": robot.watchdog_stops,
        "link_rejected": dict(sorted(robot.link.rejected.items())),
    }


def _controller_run(
    controller: Controller, t0_ns: int, spec: TrialSpec, at_goal: Callable[[], bool]
) -> tuple[Any, Observer]:
    observer = Observer()
    clock = MonotonicClock()
    clock.sleep_until(t0_ns)
    stop = at_goal if spec.stop_at_goal else (lambda: False)
    stats = run_loop(controller, clock, spec.step_limit, should_stop=stop, after_tick=observer)
    controller.shutdown(clock.now_ns())
    return stats, observer


def _finish(
    spec: TrialSpec,
    controller: Controller,
    stats: Any,
    observer: Observer,
    robot: dict[str, Any],
    trace_buffer: Any,
    extra: dict[str, Any],
) -> dict[str, Any]:
    record: dict[str, Any] = dict(extra["plant"])
    record.update(loop_record(stats, observer.compute_ns))
    faults = extra["faults"]
    windows = extra["windows"]
    record.update(
        mode="realtime",
        controller=controller_report(controller),
        robot=robot,
        faults={**faults, "outcomes": fault_outcomes(windows, observer.modes, stats.ticks)},
        trace=save_trace(trace_buffer, spec.trace_path),
        record=extra.get("record"),
    )
    record["_commands"] = observer.commands
    record["_compute_ns"] = list(observer.compute_ns)
    record["_trajectory"] = extra.get("trajectory")
    record["_movers"] = extra.get("movers")
    return record


def run_realtime(spec: TrialSpec, policy: Policy) -> dict[str, Any]:
    """Run one trial in real time (thread for CAN, process for serial and MAVLink)."""
    if spec.link == "can":
        return _run_can(spec, policy)
    if spec.link in ("serial", "mavlink"):
        return _run_process(spec, policy)
    raise ValueError(f"unknown link {spec.link!r}")


def _run_can(spec: TrialSpec, policy: Policy) -> dict[str, Any]:
    plant = spec.make_plant()
    config = controller_config(plant.scenario, spec.sonar)
    injector = FaultInjector(spec.faults)
    trace, buffer = new_trace(deterministic=False, path=spec.trace_path)
    with open_can_pair(key=spec.link_key()) as pair:
        channel = pair.controller_url.split(":", 2)[2]
        tap = CanTap(channel, spec.record_path, realtime=True) if spec.record_path is not None else None
        robot = RobotSide(plant, FaultyLink(pair.robot, injector))
        controller = Controller(pair.controller, policy, config, trace)
        done, goal = threading.Event(), threading.Event()
        t0 = time.monotonic_ns() + START_DELAY_NS
        thread = threading.Thread(
            target=robot_loop,
            args=(robot, t0, config.period_ns, spec.step_limit + 1, done.is_set, goal.set),
            name="hil-robot",
            daemon=True,
        )
        thread.start()
        try:
            stats, observer = _controller_run(controller, t0, spec, goal.is_set)
        finally:
            done.set()
            thread.join(JOIN_TIMEOUT_S)
            record_path = tap.close() if tap is not None else None
            trace.close()
    extra = {
        "plant": plant_record(spec, plant),
        "faults": injector.report(),
        "windows": injector.windows,
        "record": None if record_path is None else str(record_path),
        "trajectory": plant.trajectory,
        "movers": plant.mover_trajectory,
    }
    return _finish(spec, controller, stats, observer, _robot_report(robot), buffer, extra)


# --- the robot in a process of its own -------------------------------------------------------------


def _windows(reported: list[dict[str, Any]]) -> list[FaultWindow]:
    """The fault windows as the robot process reported them."""
    return [FaultWindow(w["kind"], w["target"], w["start"], w["length"]) for w in reported]


def _open_robot_end(kind: str, address: Any) -> tuple[Link[Any], Any]:
    if kind == "serial":
        master, slave = address
        return SerialLink({"main": PtyMaster(master)}, "binary", "robot"), slave
    return open_link(f"mavlink:udpout:{LOOPBACK}:{address}", role="robot"), None


def robot_process(spec: TrialSpec, conn: Any, done: Any, goal: Any) -> None:
    """Child process: open the robot end, run the robot loop, send the outcome back over ``conn``."""
    plant = spec.make_plant()
    injector = FaultInjector(spec.faults)
    if spec.link == "serial":
        import tty

        master, slave = os.openpty()
        tty.setraw(slave)
        conn.send(("pty", os.ttyname(slave)))
        link, keep = _open_robot_end("serial", (master, slave))
    else:
        port = conn.recv()
        link, keep = _open_robot_end("mavlink", port)
        conn.send(("ready", port))
    try:
        t0 = conn.recv()
        robot = RobotSide(plant, FaultyLink(link, injector))
        robot_loop(robot, t0, 100_000_000, spec.step_limit + 1, done.is_set, goal.set)
        conn.send(
            {
                "plant": plant_record(spec, plant),
                "faults": injector.report(),
                "robot": _robot_report(robot),
                "trajectory": plant.trajectory,
                "movers": plant.mover_trajectory,
            }
        )
    finally:
        link.close()
        if keep is not None:
            os.close(keep)


def _run_process(spec: TrialSpec, policy: Policy) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    done, goal = ctx.Event(), ctx.Event()
    scenario = spec.scenario()
    config = controller_config(scenario, spec.sonar)
    process = ctx.Process(target=robot_process, args=(spec, child, done, goal), name="hil-robot", daemon=True)
    process.start()
    controller_link: Link[Any] | None = None
    try:
        if spec.link == "serial":
            _, path = parent.recv()
            controller_link = open_link(f"serial:{path}", role="controller")
        else:
            port = free_udp_port()
            controller_link = open_link(f"mavlink:udpin:{LOOPBACK}:{port}", role="controller")
            parent.send(port)
            parent.recv()
        trace, buffer = new_trace(deterministic=False, path=spec.trace_path)
        controller = Controller(controller_link, policy, config, trace)
        t0 = time.monotonic_ns() + START_DELAY_NS
        parent.send(t0)
        try:
            stats, observer = _controller_run(controller, t0, spec, goal.is_set)
        finally:
            done.set()
            trace.close()
        outcome = parent.recv() if parent.poll(JOIN_TIMEOUT_S) else None
    finally:
        done.set()
        process.join(JOIN_TIMEOUT_S)
        if process.is_alive():
            process.terminate()
            process.join(JOIN_TIMEOUT_S)
        if controller_link is not None:
            controller_link.close()
        parent.close()
    if outcome is None:
        raise RuntimeError(f"the robot process ended without a report (exit code {process.exitcode})")
    extra = {**outcome, "windows": _windows(outcome["faults"]["windows"])}
    return _finish(spec, controller, stats, observer, outcome["robot"], buffer, extra)
