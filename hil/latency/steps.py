"""Part 1, the steps: the input stream, one controller per backend × link with its samples, ``decide`` alone."""

from __future__ import annotations

import hashlib
import math
import random
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from controller.loop import Controller, ControllerConfig
from controller.messages import (
    HeadingReading,
    Mode,
    PositionFix,
    Reading,
    Sonar,
    SonarReading,
)
from controller.policies import Policy, PolicyInput
from hil.latency.config import GOAL_NE
from hil.latency.stats import perf_ns, summarize_ns
from hil.latency.transports import Transport

# --- the input stream ---------------------------------------------------------------------------------


def input_stream(n: int, seed: int) -> list[list[Reading]]:
    """``n`` ticks of readings: three sonars uniform in [0, 100) cm (Algorithm 2), a slowly moving fix.

    The robot circles 5 cm around the origin (position jumps are a few mm per tick, always
    plausible) and turns slowly; the goal (:data:`GOAL_NE`) is 10 m away, so it never arrives
    and every tick reaches the policy.
    """
    rng = random.Random(seed)
    ticks: list[list[Reading]] = []
    for k in range(n):
        angle = k / 40.0
        left, front, right = (rng.randrange(100) for _ in range(3))
        ticks.append(
            [
                SonarReading(Sonar.LEFT, left),
                SonarReading(Sonar.FRONT, front),
                SonarReading(Sonar.RIGHT, right),
                PositionFix(round(0.05 * math.sin(angle), 3), round(0.05 * math.cos(angle), 3)),
                HeadingReading(round(math.remainder(0.01 * k, math.tau), 4)),
            ]
        )
    return ticks


def policy_inputs(stream: Sequence[Sequence[Reading]]) -> list[PolicyInput]:
    """The observations the policy would see on each tick (ranges; a fixed goal bearing and distance)."""
    out = []
    for readings in stream:
        ranges = [0, 0, 0]
        for reading in readings:
            if isinstance(reading, SonarReading):
                ranges[int(reading.sonar)] = reading.range_cm
        out.append(PolicyInput((ranges[0], ranges[1], ranges[2]), 0.3, 10.0))
    return out


# --- part 1: the steps -----------------------------------------------------------------------------


@dataclass
class StepCell:
    """One backend × link: a controller on the real link over a memory transport, and its samples."""

    backend: str
    link: str
    controller: Controller
    transport: Transport
    frames: Sequence[Sequence[Any]]
    samples: array[int] = field(default_factory=lambda: array("q"))
    """The step: ``Controller.last_compute_ns`` of every tick."""
    tick_samples: array[int] = field(default_factory=lambda: array("q"))
    """The whole ``tick()`` (status frame and bookkeeping included)."""
    classes: list[int] = field(default_factory=list)
    position: int = 0

    def run(self, n: int, record: bool) -> None:
        """``n`` ticks; kept when ``record``.

        Two spans per tick, both ``perf_counter_ns``: the controller's own
        (``Controller.last_compute_ns``: poll + decode + decide + encode and send the
        command — the step) and ours around the whole ``tick()`` (adds the status frame and
        the bookkeeping after the command).
        """
        perf = perf_ns
        controller = self.controller
        tick = controller.tick
        period = controller.config.period_ns
        step = array("q", bytes(8 * n))
        whole = array("q", bytes(8 * n))
        classes = self.classes
        start = self.position
        feed, frames = self.transport.feed, self.frames
        for i in range(n):
            now = (start + i) * period
            feed(frames[start + i])  # this tick's frames arrive (outside both spans)
            t0 = perf()
            tick(now)
            whole[i] = perf() - t0
            step[i] = controller.last_compute_ns
            if record:
                command = controller.last_command
                classes.append(-1 if command is None else command.class_id)
        self.position = start + n
        if record:
            self.samples.extend(step)
            self.tick_samples.extend(whole)

    def report(self) -> dict[str, Any]:
        out = summarize_ns(self.samples)
        out["tick"] = summarize_ns(self.tick_samples)
        counts = self.controller.decision_counts
        link = self.controller.link
        out["modes"] = {mode.name: counts.get(mode.name, 0) for mode in Mode}
        out["frames_accepted"] = sum(link.accepted.values())
        out["frames_rejected"] = dict(link.rejected)
        out["failsafe"] = dict(self.controller.failsafe_counts)
        out["internal_error"] = self.controller.last_error
        out["classes_sha256"] = hashlib.sha256(bytes(c & 0xFF for c in self.classes)).hexdigest()[:16]
        stops = out["modes"]["STOP"]
        out["commands_sent"] = link.sent
        out["valid"] = (
            not link.rejected and stops == 0 and self.controller.last_error is None and link.sent == self.position
        )
        return out


def make_config(period_ns: int) -> ControllerConfig:
    return ControllerConfig(goal_ne=GOAL_NE, period_ns=period_ns)


def time_decide(policy: Policy, observations: Sequence[PolicyInput], n: int) -> array[int]:
    """``policy.decide`` alone, one span each, cycling through ``observations``."""
    perf = perf_ns
    decide = policy.decide
    m = len(observations)
    samples = array("q", bytes(8 * n))
    for i in range(n):
        obs = observations[i % m]
        t0 = perf()
        decide(obs)
        samples[i] = perf() - t0
    return samples


def profile_cell(spec: str, cells: Sequence[StepCell], n: int) -> dict[str, Any]:
    """cProfile ``n`` more steps of the cell ``backend:link``; the top functions by own time."""
    import cProfile
    import io
    import pstats

    backend, _, link = spec.partition(":")
    chosen = [cell for cell in cells if cell.backend == backend and cell.link == link]
    if not chosen:
        return {"error": f"no cell {spec!r}"}
    cell = chosen[0]
    n = min(n, len(cell.frames) - cell.position)
    profiler = cProfile.Profile()
    profiler.enable()
    cell.run(n, record=False)
    profiler.disable()
    buffer = io.StringIO()
    stats = pstats.Stats(profiler, stream=buffer)
    stats.sort_stats("tottime").print_stats(25)
    return {"cell": spec, "steps": n, "text": buffer.getvalue()}
