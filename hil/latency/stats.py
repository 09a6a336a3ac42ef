"""Timing statistics and the honesty tools: percentiles in µs, the GC watch, machine jitter, the cost of a span."""

from __future__ import annotations

import gc
import resource
import time
from array import array
from collections.abc import Sequence
from typing import Any, Final

from controller.loop import Percentiles

perf_ns: Final = time.perf_counter_ns
JITTER_WORK_ITERATIONS: Final = 600

# --- statistics ---------------------------------------------------------------------------------------


def summarize_ns(samples: Sequence[int]) -> dict[str, Any]:
    """p50 / p99 (nearest rank, as :class:`controller.loop.Percentiles`), max and mean, in µs; and ``n``."""
    p = Percentiles.of(list(samples))
    mean = sum(samples) / len(samples) if samples else 0.0
    return {
        "p50_us": round(p.p50 / 1e3, 3),
        "p99_us": round(p.p99 / 1e3, 3),
        "max_us": round(p.max / 1e3, 3),
        "mean_us": round(mean / 1e3, 3),
        "n": len(samples),
        "over_1ms": sum(1 for v in samples if v > 1_000_000),
    }


def involuntary_switches() -> int:
    """Involuntary context switches of this thread so far (the scheduler took the CPU away)."""
    return resource.getrusage(getattr(resource, "RUSAGE_THREAD", resource.RUSAGE_SELF)).ru_nivcsw


class GcWatch:
    """Counts garbage collections that start while it is armed (``gc.callbacks``), and preemptions."""

    def __init__(self) -> None:
        self.during_windows = 0
        self.preemptions = 0
        """Involuntary context switches inside timing windows (machine noise, not our code)."""
        self._armed = False

    def __enter__(self) -> GcWatch:
        gc.callbacks.append(self._callback)
        return self

    def __exit__(self, *exc_info: object) -> None:
        gc.callbacks.remove(self._callback)

    def _callback(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start" and self._armed:
            self.during_windows += 1

    def window(self) -> _Window:
        return _Window(self)


class _Window:
    """One timing window: ``gc.collect()`` before, collector off inside, restored after."""

    def __init__(self, watch: GcWatch) -> None:
        self.watch = watch
        self._was_enabled = True
        self._switches = 0

    def __enter__(self) -> None:
        self._was_enabled = gc.isenabled()
        gc.collect()
        gc.disable()
        self.watch._armed = True
        self._switches = involuntary_switches()

    def __exit__(self, *exc_info: object) -> None:
        self.watch.preemptions += involuntary_switches() - self._switches
        self.watch._armed = False
        if self._was_enabled:
            gc.enable()


def _fixed_work(iterations: int) -> int:
    total = 0
    for i in range(iterations):
        total += i * i
    return total


def jitter_reference(n: int, iterations: int = JITTER_WORK_ITERATIONS) -> dict[str, Any]:
    """The machine's own noise: the same pure-arithmetic work (no allocation, no I/O) timed ``n`` times.

    Its p99 / p50 is what this machine does to *any* span of a few tens of µs (interrupts,
    a hypervisor's steal, frequency changes); a step's p99 cannot be read without it.
    """
    perf = perf_ns
    samples = array("q", bytes(8 * n))
    for i in range(n):
        t0 = perf()
        _fixed_work(iterations)
        samples[i] = perf() - t0
    report = summarize_ns(samples)
    report["work"] = f"sum of i*i for i < {iterations}"
    report["p99_over_p50"] = round(report["p99_us"] / report["p50_us"], 2) if report["p50_us"] else None
    return report


def timer_overhead(n: int) -> dict[str, Any]:
    """The cost of an empty span: a ``perf_counter_ns`` pair and a store, as in both step spans."""
    perf = perf_ns
    samples = array("q", bytes(8 * n))
    for i in range(n):
        t0 = perf()
        samples[i] = perf() - t0
    return summarize_ns(samples)
