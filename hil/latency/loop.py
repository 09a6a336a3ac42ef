"""Part 3: the real loop, ``controller.loop.run_loop`` on the monotonic clock over python-can's ``virtual`` bus."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Final

from controller.loop import Controller, MonotonicClock, run_loop
from controller.messages import (
    Mode,
    SteeringCommand,
)
from controller.policies import make_policy
from hil.latency.stats import involuntary_switches
from hil.latency.steps import input_stream, make_config

_HZ: Final = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100

# --- part 3: the real loop ---------------------------------------------------------------------------


class RecordingClock:
    """A :class:`MonotonicClock` that remembers the deadlines it slept to and the tick start times."""

    def __init__(self) -> None:
        self.inner = MonotonicClock()
        self.first_ns: int | None = None
        self.starts: list[int] = []
        self.deadlines: list[int] = []
        self._woke = False

    def now_ns(self) -> int:
        now = self.inner.now_ns()
        if self.first_ns is None:
            self.first_ns = now
        elif self._woke:  # run_loop reads the clock right after waking: the tick's start
            self.starts.append(now)
            self._woke = False
        return now

    def sleep_until(self, deadline_ns: int) -> None:
        self.deadlines.append(deadline_ns)
        self.inner.sleep_until(deadline_ns)
        self._woke = True


def steal_ticks() -> int | None:
    """Host steal time so far (``/proc/stat``, USER_HZ ticks): a virtual CPU the host took away."""
    try:
        fields = Path("/proc/stat").read_text(encoding="ascii").split("\n", 1)[0].split()
        return int(fields[8])
    except (OSError, IndexError, ValueError):
        return None


def set_realtime(priority: int = 50) -> str:
    """Put this process under ``SCHED_FIFO`` (``priority``); returns what was done (or why not)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as error:
        return f"SCHED_OTHER (SCHED_FIFO refused: {error})"
    return f"SCHED_FIFO priority {priority}"


def restore_scheduling() -> None:
    if hasattr(os, "sched_setscheduler"):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def measure_loop(artifacts: Path, ticks: int, period_ns: int, seed: int, realtime: bool = False) -> dict[str, Any]:
    """``run_loop`` on the monotonic clock: the fixed-point controller on python-can's ``virtual`` bus.

    The robot end (same process, ``open_link(..., role="robot")``) sends each tick's frames
    right after the previous tick (``after_tick``, outside the tick's compute time) and drains
    the commands, so the controller's poll really receives over the bus.
    """
    from controller.links import open_link

    url = f"can:virtual:pqlf-latency-{os.getpid()}"
    stream = input_stream(ticks + 1, seed + 1)
    controller_link = open_link(url, role="controller")
    robot = open_link(url, role="robot")
    received = 0
    try:
        controller = Controller(controller_link, make_policy("fixed", artifacts), make_config(period_ns))
        clock = RecordingClock()

        def after_tick(ctl: Controller, command: SteeringCommand) -> None:
            nonlocal received
            received += len(robot.poll_commands())
            robot.send_readings(stream[ctl.tick_count])

        robot.send_readings(stream[0])
        scheduling = set_realtime() if realtime else "SCHED_OTHER (default)"
        switches = involuntary_switches()
        steal = steal_ticks()
        load = os.getloadavg()[0]
        started = time.monotonic_ns()
        try:
            stats = run_loop(controller, clock, max_ticks=ticks, after_tick=after_tick)
        finally:
            if realtime:
                restore_scheduling()
        wall_ns = time.monotonic_ns() - started
        switches = involuntary_switches() - switches
        steal_end = steal_ticks()
        received += len(robot.poll_commands())
    finally:
        controller_link.close()
        robot.close()
    starts = clock.starts
    drift_ns = 0
    if starts:
        drift_ns = starts[-1] - starts[0] - (len(starts) - 1 + stats.skipped_deadlines) * period_ns
    ms = 1e-6
    return {
        "ticks": stats.ticks,
        "period_ms": period_ns * ms,
        "link": "can (python-can virtual bus, robot end in the same process)",
        "policy": "fixed",
        "clock": "MonotonicClock (time.monotonic_ns, sleep to absolute deadlines t0 + k·period)",
        "gc": "enabled (as deployed)",
        "scheduling": scheduling,
        "involuntary_switches": switches,
        "host_steal_ms": None if steal is None or steal_end is None else (steal_end - steal) * 1000 / _HZ,
        "load_average_at_start": load,
        "period_error_p50_ms": stats.period_error_ns.p50 * ms,
        "period_error_p99_ms": stats.period_error_ns.p99 * ms,
        "period_error_max_ms": stats.period_error_ns.max * ms,
        "lateness_p50_ms": stats.lateness_ns.p50 * ms,
        "lateness_p99_ms": stats.lateness_ns.p99 * ms,
        "lateness_max_ms": stats.lateness_ns.max * ms,
        "compute_p50_us": stats.compute_ns.p50 / 1e3,
        "compute_p99_us": stats.compute_ns.p99 / 1e3,
        "compute_max_us": stats.compute_ns.max / 1e3,
        "long_loops": stats.long_loops,
        "overruns": stats.overruns,
        "skipped_deadlines": stats.skipped_deadlines,
        "drift_ms": drift_ns * ms,
        "drift": "last tick start − first tick start − (ticks − 1 + skipped deadlines) · period",
        "wall_s": wall_ns / 1e9,
        "modes": {mode.name: controller.decision_counts.get(mode.name, 0) for mode in Mode},
        "frames_rejected": dict(controller_link.rejected),
        "commands_received_by_robot": received,
    }
