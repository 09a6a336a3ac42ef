"""Latency benchmark: per-step compute, the bare onnxruntime call, the real 100 ms loop, firmware figures.

``python -m hil.latency --json build/bench/latency.json`` (``make bench``) measures, in one run:

1. **Per-step compute** of the controller for every policy backend (``table``, ``mlp``,
   ``fixed``, ``onnx`` and ``c`` — the host-compiled C kernel called through ctypes) on every
   link codec (``can``, ``serial``, ``mavlink``). One step is one :meth:`Controller.tick
   <controller.loop.Controller.tick>` of the real link class (``CanLink``, ``SerialLink``,
   ``MavlinkLink``) whose transport is in memory (:class:`MemoryBus`, :class:`MemoryPort`,
   :class:`MemoryMavfile`): no I/O wait, but everything the link does on the controller side —
   reading the transport, deframing, CRC / checksum / alive-counter checks, MAVLink parsing,
   decoding, the shared :class:`~controller.link.Link` counting, encoding (and packing) the
   command. The robot end of the same link class pre-encodes every input tick before the timing
   starts. The step is the controller's own ``perf_counter_ns`` span
   (``Controller.last_compute_ns``): poll + decode + sensor state + failsafe + decide +
   arbitration + encode of the command + hand-over to the in-memory transport. A second span
   of ours around the whole ``tick()`` (which also sends the status frame) is reported beside it.
2. **The bare onnxruntime call** on the same ``model.onnx``, one thread, sequential,
   pre-allocated input: ``sess.run(None, feed)`` and ``run_with_iobinding`` with a pre-bound
   output are both measured; the faster (by p50) is the reference for the ratios.
3. **The real loop**: :func:`controller.loop.run_loop` on :class:`~controller.loop.MonotonicClock`
   for ``--ticks`` ticks of ``--period-ms`` (fixed-point policy, CAN codec): period error
   p50/p99/max, long loops, overruns, lateness and the drift of the last tick start.
4. **Firmware**: flash and RAM of the Cortex-M builds from ``manifest.json``, and instructions
   per inference of the host C kernel under ``valgrind --tool=callgrind`` (a driver run with K
   inferences minus one with none, divided by K; the inclusive count of ``pqlf_classify_cm``
   per call is reported beside it).
5. **A Markdown table** (printed, and saved next to the JSON) with the paper's Table 4 beside
   ours and the ratios.

Honesty rules kept by the code: ``gc.collect()`` before and ``gc.disable()`` during every
timing window (collections during windows are counted through ``gc.callbacks``; the loop of
part 3 runs with the collector on, as a deployed loop would); the timer's resolution and
the measured cost of an empty timing span are reported, and nothing is subtracted; the
cells are measured in interleaved rounds so that machine noise spreads over all of them;
every cell checks that its frames were all accepted and that the controller did not sit in
STOP (which would time the failsafe instead of the policy).
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import hashlib
import json
import math
import os
import platform
import random
import re
import resource
import shutil
import subprocess
import sys
import time
from array import array
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import can
import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from controller.files import write_json_atomic, write_text_atomic
from controller.link import Link, Role
from controller.loop import Controller, ControllerConfig, MonotonicClock, Percentiles, run_loop
from controller.messages import (
    HeadingReading,
    Mode,
    PositionFix,
    Reading,
    Sonar,
    SonarReading,
    SteeringCommand,
)
from controller.policies import Policy, PolicyInput, make_policy

FORMAT: Final = "pqlf-latency/1"
BACKENDS: Final = ("table", "mlp", "fixed", "onnx", "c")
"""Policy backends: the four of ``controller.policies`` and the host C kernel through ctypes."""
PYTHON_BACKENDS: Final = ("table", "mlp", "fixed")
"""Backends whose decision is computed by Python code (the onnx and c ones call into native code)."""
LINKS: Final = ("can", "serial", "mavlink")
NO_CODEC: Final = "none"
"""Diagnostic link: ``controller.replay.MemoryLink`` with the readings handed over as objects (no codec)."""
DEFAULT_LINKS: Final = (*LINKS, NO_CODEC)
DEFAULT_ARTIFACTS: Final = Path("build/artifacts")
DEFAULT_WORK: Final = Path("build/bench")
DEFAULT_JSON: Final = DEFAULT_WORK / "latency.json"
GOAL_NE: Final = (6.0, 8.0)
"""Far from where the simulated robot wanders (near the origin): it never arrives."""
C_FLAGS: Final = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")
SO_NAME: Final = "libpqlf_infer.so"

PAPER_TABLE4_S: Final = {
    ("Regular", 50): 0.002,
    ("Regular", 100): 0.003,
    ("Regular", 150): 0.003,
    ("Random", 50): 0.002,
    ("Random", 100): 0.007,
    ("Random", 150): 0.005,
    ("Free", 50): 0.005,
    ("Free", 100): 0.01,
    ("Free", 150): 0.013,
}
"""The paper's Table 4, "Proposed" column: mean computing time per step, s (MATLAB 2021a + CoppeliaSim)."""

TARGETS: Final = {
    "fixed_can_p99_us": 50.0,
    "fixed_can_over_onnxruntime": 3.0,
    "loop_period_error_p99_ms": 1.0,
    "loop_long_loops": 0,
    "flash_bytes": 4096,
    "ram_bytes": 512,
}

_perf = time.perf_counter_ns
JITTER_WORK_ITERATIONS: Final = 600
"""About 20 µs of CPython arithmetic on a current x86 core: the size of a controller step."""
_HZ: Final = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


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
    perf = _perf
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
    perf = _perf
    samples = array("q", bytes(8 * n))
    for i in range(n):
        t0 = perf()
        samples[i] = perf() - t0
    return summarize_ns(samples)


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


# --- links: the real link classes over in-memory transports ---------------------------------------


class MemoryBus(can.BusABC):
    """A python-can bus in memory: ``recv`` pops what :meth:`feed` queued, ``send`` keeps or counts.

    The controller's :class:`~controller.links.CanLink` runs on it unchanged (receive,
    decoding, checks, counters), minus the ``virtual`` bus's thread-safe queue and copy.
    """

    def __init__(self, keep: bool = False) -> None:
        super().__init__(channel="memory")
        self._rx: deque[can.Message] = deque()
        self.keep = keep
        self.sent: list[can.Message] = []
        self.sent_count = 0

    def feed(self, units: Sequence[can.Message]) -> None:
        self._rx.extend(units)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self._rx.popleft() if self._rx else None), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent_count += 1
        if self.keep:
            self.sent.append(msg)

    def take(self) -> list[can.Message]:
        taken, self.sent = self.sent, []
        return taken


class MemoryPort:
    """A serial :class:`~controller.links.serial_link.Port` in memory (``read`` never blocks)."""

    def __init__(self, keep: bool = False) -> None:
        self._rx = b""
        self.keep = keep
        self.sent: list[bytes] = []
        self.sent_count = 0

    def feed(self, units: Sequence[bytes]) -> None:
        self._rx += b"".join(units)

    def read(self, size: int = 1) -> bytes:
        data, self._rx = self._rx[:size], self._rx[size:]
        return data

    def write(self, data: bytes, /) -> int:
        self.sent_count += 1
        if self.keep:
            self.sent.append(bytes(data))
        return len(data)

    def take(self) -> list[bytes]:
        taken, self.sent = self.sent, []
        return [b"".join(taken)] if taken else []

    def close(self) -> None:
        """Nothing to release."""


class MemoryMavfile(mavutil.mavfile):  # type: ignore[misc]
    """A pymavlink connection in memory: the same parser path (``recv_match`` → ``parse_char``), no socket.

    Set up the way ``controller.links.mavlink_link.connect`` sets up a real one: its own
    MAVLink 2 ``common`` parser, robust parsing, no dialect auto-switching.
    """

    def __init__(self, sysid: int, compid: int, keep: bool = False) -> None:
        super().__init__(None, "memory", source_system=sysid, source_component=compid, input=False)
        self.mav = mavlink2.MAVLink(self, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.WIRE_PROTOCOL_VERSION = "2.0"
        self.first_byte = False
        self._rx = b""
        self.keep = keep
        self.sent: list[bytes] = []
        self.sent_count = 0

    def feed(self, units: Sequence[bytes]) -> None:
        self._rx += b"".join(units)

    def recv(self, n: int | None = None) -> bytes:
        if n is None:
            data, self._rx = self._rx, b""
        else:
            data, self._rx = self._rx[:n], self._rx[n:]
        return data

    def write(self, buf: bytes) -> int:
        self.sent_count += 1
        if self.keep:
            self.sent.append(bytes(buf))
        return len(buf)

    def take(self) -> list[bytes]:
        taken, self.sent = self.sent, []
        return [b"".join(taken)] if taken else []

    def close(self) -> None:
        """Nothing to release."""


class ReadingInjector:
    """The ``none`` link's transport: each tick's readings go straight into a ``MemoryLink``."""

    def __init__(self, link: Any) -> None:
        self._inject = link.inject

    def feed(self, units: Sequence[Reading]) -> None:
        self._inject(*units)

    def take(self) -> list[Any]:
        return []


def _no_frame(command: SteeringCommand) -> bytes:
    return b""


Transport = MemoryBus | MemoryPort | MemoryMavfile | ReadingInjector


def memory_end(name: str, role: Role, keep: bool = False) -> tuple[Link[Any], Transport]:
    """The real link class ``name`` (can, serial, mavlink) as ``role``, on a fresh in-memory transport."""
    from controller.links import CanLink, MavlinkLink, SerialLink

    if name == "can":
        bus = MemoryBus(keep)
        return CanLink(bus, role), bus
    if name == "serial":
        port = MemoryPort(keep)
        return SerialLink({"main": port}, "binary", role), port
    if name == "mavlink":
        from controller.links.mavlink_link import CONTROLLER_COMPONENT, DEFAULT_SYSID, ROBOT_COMPONENT

        compid = CONTROLLER_COMPONENT if role == "controller" else ROBOT_COMPONENT
        connection = MemoryMavfile(DEFAULT_SYSID, compid, keep)
        return MavlinkLink(connection, role), connection
    if name == NO_CODEC:
        from controller.replay import MemoryLink

        memory = MemoryLink(command_encoder=_no_frame)
        return memory, ReadingInjector(memory)
    raise ValueError(f"unknown link {name!r}; choose from {', '.join(DEFAULT_LINKS)}")


def encode_stream(name: str, stream: Sequence[Sequence[Reading]]) -> list[list[Any]]:
    """Every tick's readings as the robot end of link ``name`` puts them on the wire (frames or bytes).

    Raises ``RuntimeError`` when the robot end refuses a batch (a bench bug, never expected).
    """
    if name == NO_CODEC:
        return [list(readings) for readings in stream]
    robot, transport = memory_end(name, "robot", keep=True)
    ticks = []
    try:
        for k, readings in enumerate(stream):
            if not robot.send_readings(list(readings)):
                raise RuntimeError(f"{name} robot end refused tick {k}: {dict(robot.rejected)}")
            ticks.append(transport.take())
    finally:
        robot.close()
    return ticks


# --- the C kernel --------------------------------------------------------------------------------------


def build_kernel_library(artifacts: Path, work: Path) -> Path:
    """``gcc -O2 -shared -fPIC`` of the exported ``pqlf_infer.c`` (with its ``pqlf_model.h``) into ``work``.

    Raises ``FileNotFoundError`` when a source or gcc is missing, ``RuntimeError`` when gcc fails.
    """
    source = artifacts / "pqlf_infer.c"
    for needed in (source, artifacts / "pqlf_infer.h", artifacts / "pqlf_model.h"):
        if not needed.is_file():
            raise FileNotFoundError(f"{needed} is missing: run `python -m export` first")
    gcc = shutil.which("gcc")
    if gcc is None:
        raise FileNotFoundError("gcc not found")
    work.mkdir(parents=True, exist_ok=True)
    target = work / SO_NAME
    tmp = work / f".{SO_NAME}.{os.getpid()}.tmp"
    command = [gcc, *C_FLAGS, "-shared", "-fPIC", f"-I{artifacts}", "-o", str(tmp), str(source)]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"gcc failed: {' '.join(command)}\n{done.stderr}")
    os.replace(tmp, target)
    return target


class CKernelPolicy(Policy):
    """The host-compiled C kernel (``pqlf_classify_cm``) called through ctypes."""

    name = "c"

    def __init__(self, library: Path) -> None:
        self.library = library
        self._lib = ctypes.CDLL(str(library.resolve()))
        classify = self._lib.pqlf_classify_cm
        classify.argtypes = (ctypes.c_uint16, ctypes.c_uint16, ctypes.c_uint16)
        classify.restype = ctypes.c_uint8
        self._classify = classify

    def decide(self, obs: PolicyInput) -> int:
        left, front, right = obs.ranges_cm
        result: int = self._classify(left, front, right)
        return result


def make_backend(name: str, artifacts: Path, model: Path | None, library: Path | None) -> Policy:
    """The policy of backend ``name``; raises ``ValueError``, ``ModelError`` or ``OSError`` when it cannot."""
    if name == "c":
        if library is None:
            raise FileNotFoundError("the host C kernel library was not built")
        return CKernelPolicy(library)
    if name == "mlp":
        return make_policy("mlp", model if model is not None else artifacts)
    return make_policy(name, artifacts)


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
        perf = _perf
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
    perf = _perf
    decide = policy.decide
    m = len(observations)
    samples = array("q", bytes(8 * n))
    for i in range(n):
        obs = observations[i % m]
        t0 = perf()
        decide(obs)
        samples[i] = perf() - t0
    return samples


# --- part 2: the bare onnxruntime call -----------------------------------------------------------------


class OrtCall:
    """One session (1 thread, sequential), one pre-allocated input, two ways to call it."""

    METHODS: Final = ("run", "iobinding")

    def __init__(self, path: Path, sample: Sequence[float]) -> None:
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        graph_input = self.session.get_inputs()[0]
        graph_output = self.session.get_outputs()[0]
        dtype = np.float64 if graph_input.type == "tensor(double)" else np.float32
        self.x = np.zeros((1, int(graph_input.shape[-1])), dtype=dtype)
        self.x[0, : len(sample)] = sample
        self.feed = {graph_input.name: self.x}
        self.binding = self.session.io_binding()
        self.binding.bind_cpu_input(graph_input.name, self.x)
        out_shape = [1 if not isinstance(d, int) else d for d in graph_output.shape]
        out_dtype = np.float64 if graph_output.type == "tensor(double)" else np.float32
        self.y = np.zeros(out_shape, dtype=out_dtype)
        self.y_value = ort.OrtValue.ortvalue_from_numpy(self.y)
        self.binding.bind_ortvalue_output(graph_output.name, self.y_value)
        self.samples: dict[str, array[int]] = {method: array("q") for method in self.METHODS}
        self.version = ort.__version__
        self.check()

    def check(self) -> None:
        """Both methods give the same logits (so both are honest calls of the same model)."""
        (logits,) = self.session.run(None, self.feed)
        self.session.run_with_iobinding(self.binding)
        if not np.array_equal(np.asarray(logits), self.y):
            raise RuntimeError("onnxruntime: run and run_with_iobinding disagree")

    def run(self, method: str, n: int, record: bool) -> None:
        perf = _perf
        chunk = array("q", bytes(8 * n))
        if method == "run":
            call, feed = self.session.run, self.feed
            for i in range(n):
                t0 = perf()
                call(None, feed)
                chunk[i] = perf() - t0
        else:
            call_b, binding = self.session.run_with_iobinding, self.binding
            for i in range(n):
                t0 = perf()
                call_b(binding)
                chunk[i] = perf() - t0
        if record:
            self.samples[method].extend(chunk)

    def report(self) -> dict[str, Any]:
        methods = {method: summarize_ns(samples) for method, samples in self.samples.items()}
        chosen = min(methods, key=lambda m: (methods[m]["p50_us"], methods[m]["p99_us"]))
        return {
            "methods": methods,
            "chosen": chosen,
            "call": {
                "run": "session.run(None, {input: x}), x pre-allocated [1, n]",
                "iobinding": "session.run_with_iobinding(binding), input and output OrtValue bound once",
            },
            "session": "intra_op_num_threads=1, inter_op_num_threads=1, ORT_SEQUENTIAL, CPUExecutionProvider",
            "onnxruntime_version": self.version,
            **{key: methods[chosen][key] for key in ("p50_us", "p99_us", "max_us", "mean_us", "n")},
        }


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


# --- part 4: firmware and the instruction count ------------------------------------------------------


def firmware_figures(artifacts: Path, cpu: str = "cortex-m4") -> dict[str, Any]:
    """Flash and RAM from ``manifest.json`` (``firmware.cortex.<cpu>``); ``None`` figures when absent."""
    manifest_path = artifacts / "manifest.json"
    out: dict[str, Any] = {"source": str(manifest_path), "cpu": cpu, "flash_bytes": None, "ram_bytes": None}
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as error:
        out["error"] = f"cannot read {manifest_path}: {error}"
        return out
    firmware = manifest.get("firmware") or {}
    cortex = firmware.get("cortex") or {}
    if cpu not in cortex:
        out["error"] = f"{manifest_path} has no firmware.cortex.{cpu} (export run with --no-firmware?)"
        return out
    out["flash_bytes"] = cortex[cpu].get("flash_bytes")
    out["ram_bytes"] = cortex[cpu].get("ram_bytes")
    out["toolchain"] = firmware.get("toolchain")
    out["cortex"] = {
        name: {key: sizes.get(key) for key in ("flash_bytes", "ram_bytes")} for name, sizes in cortex.items()
    }
    out["model_sha256"] = (manifest.get("model") or {}).get("sha256")
    return out


CALLGRIND_DRIVER: Final = r"""/* pqlf latency bench: K = argv[1] calls of pqlf_classify_cm. */
#include <stdint.h>
#include <stdlib.h>

#include "pqlf_infer.h"

#define N_VECTORS 256u
volatile uint32_t pqlf_bench_sink;

int main(int argc, char **argv)
{
    static uint16_t vectors[N_VECTORS][3];
    uint32_t state = 12345u;
    uint32_t acc = 0u;
    long k = argc > 1 ? strtol(argv[1], NULL, 10) : 0;
    long i;
    unsigned v;
    for (v = 0; v < N_VECTORS; ++v) { /* the same table whatever K is: cancels in the difference */
        unsigned s;
        for (s = 0; s < 3u; ++s) {
            state = state * 1103515245u + 12345u;
            vectors[v][s] = (uint16_t)((state >> 16) % 100u);
        }
    }
    for (i = 0; i < k; ++i) {
        const uint16_t *x = vectors[(unsigned long)i % N_VECTORS];
        acc += pqlf_classify_cm(x[0], x[1], x[2]);
    }
    pqlf_bench_sink = acc;
    return 0;
}
"""


def _callgrind_total(out_file: Path) -> int:
    """The ``summary:`` (or ``totals:``) Ir of a callgrind output file."""
    text = out_file.read_text(encoding="utf-8", errors="replace")
    match = re.search(r"^(?:summary|totals):\s*(\d+)", text, re.MULTILINE)
    if match is None:
        raise RuntimeError(f"no summary line in {out_file}")
    return int(match.group(1))


def _inclusive(out_file: Path, function: str) -> int | None:
    """Inclusive Ir of ``function`` from ``callgrind_annotate --inclusive=yes`` (None when not listed)."""
    annotate = shutil.which("callgrind_annotate")
    if annotate is None:
        return None
    done = subprocess.run(
        [annotate, "--inclusive=yes", "--threshold=100", str(out_file)],
        capture_output=True,
        text=True,
        check=False,
    )
    for line in done.stdout.splitlines():
        if re.search(rf"[:\s]{re.escape(function)}(\s|$|\[)", line):
            number = re.match(r"\s*([\d,]+)", line)
            if number:
                return int(number.group(1).replace(",", ""))
    return None


def instruction_count(artifacts: Path, work: Path, k: int) -> dict[str, Any]:
    """Instructions per ``pqlf_classify_cm`` (3 → hidden → 8 inference + argmax) under callgrind."""
    out: dict[str, Any] = {"instructions_per_inference": None, "k": k, "function": "pqlf_classify_cm"}
    valgrind, gcc = shutil.which("valgrind"), shutil.which("gcc")
    if valgrind is None or gcc is None:
        out["error"] = "valgrind or gcc not found (Debian packages valgrind, gcc)"
        return out
    work.mkdir(parents=True, exist_ok=True)
    driver_c = write_text_atomic(work / "callgrind_driver.c", CALLGRIND_DRIVER)
    driver = work / "callgrind_driver"
    command = [
        gcc,
        *C_FLAGS,
        f"-I{artifacts}",
        "-o",
        str(driver),
        str(driver_c),
        str(artifacts / "pqlf_infer.c"),
    ]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        out["error"] = f"gcc failed: {done.stderr.strip()}"
        return out
    totals: dict[int, int] = {}
    inclusive: int | None = None
    for count in (0, k):
        out_file = work / f"callgrind.out.k{count}"
        run = subprocess.run(
            [valgrind, "--tool=callgrind", f"--callgrind-out-file={out_file}", str(driver), str(count)],
            capture_output=True,
            text=True,
            check=False,
            timeout=300,
        )
        if run.returncode != 0:
            out["error"] = f"valgrind failed: {run.stderr.strip()[-500:]}"
            return out
        totals[count] = _callgrind_total(out_file)
        if count == k:
            inclusive = _inclusive(out_file, "pqlf_classify_cm")
    version = subprocess.run([valgrind, "--version"], capture_output=True, text=True, check=False).stdout.strip()
    out.update(
        instructions_per_inference=round((totals[k] - totals[0]) / k, 1),
        ir_with_k=totals[k],
        ir_with_0=totals[0],
        inclusive_per_call=None if inclusive is None else round(inclusive / k, 1),
        method="(Ir with K calls − Ir with 0 calls) / K; the driver's loop (index, 3 loads, add) is included",
        cflags=" ".join(C_FLAGS),
        valgrind=version,
        driver=str(driver_c),
    )
    return out


# --- the whole run ---------------------------------------------------------------------------------


@dataclass
class Options:
    artifacts: Path = DEFAULT_ARTIFACTS
    model: Path | None = None
    work: Path = DEFAULT_WORK
    json_path: Path = DEFAULT_JSON
    markdown_path: Path | None = None
    steps: int = 10_000
    warmup: int = 1_000
    rounds: int = 5
    ticks: int = 600
    period_ms: float = 100.0
    callgrind_k: int = 2_000
    backends: tuple[str, ...] = BACKENDS
    links: tuple[str, ...] = DEFAULT_LINKS
    seed: int = 0
    profile: str | None = None
    loop: bool = True
    realtime: bool = False


def environment() -> dict[str, Any]:
    clock = time.get_clock_info("perf_counter")
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "python": sys.version.split()[0],
        "implementation": platform.python_implementation(),
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "load_average_start": list(os.getloadavg()),
        "perf_counter": {
            "implementation": clock.implementation,
            "resolution_s": clock.resolution,
            "monotonic": clock.monotonic,
        },
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }


def _chunks(total: int, rounds: int) -> list[int]:
    rounds = max(1, min(rounds, total)) if total > 0 else 1
    base, extra = divmod(total, rounds)
    return [base + (1 if r < extra else 0) for r in range(rounds)]


def run_bench(options: Options, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Everything; returns the report (also the JSON's content). Parts that cannot run go to ``missing``."""
    result: dict[str, Any] = {"format": FORMAT, "environment": environment(), "missing": {}}
    missing: dict[str, str] = result["missing"]
    result["config"] = _config(options)
    with GcWatch() as watch:
        with watch.window():
            result["timer"] = {"empty_span": timer_overhead(max(options.steps, 1000)), "subtracted": False}
        with watch.window():
            result["timer"]["jitter_reference"] = jitter_reference(max(options.steps, 1000))
        policies = _load_backends(options, result)
        stream = input_stream(options.warmup + options.steps * (2 if options.profile else 1), options.seed)
        cells = _build_cells(options, policies, stream, missing)
        observations = policy_inputs(stream)
        ort_call = _ort_call(options.artifacts, observations[0], missing)
        log(
            f"latency: {len(cells)} cells × {options.steps} steps (+{options.warmup} warm-up) "
            f"in {options.rounds} interleaved rounds"
        )
        decide = _measure_steps(options, cells, ort_call, policies, observations, watch)
        result["gc"] = {
            "collect_before_each_window": True,
            "disabled_during_windows": True,
            "collections_during_windows": watch.during_windows,
            "involuntary_switches_during_windows": watch.preemptions,
            "loop": "enabled during the real loop (as deployed)",
        }
    steps: dict[str, dict[str, Any]] = {}
    for cell in cells:
        steps.setdefault(cell.backend, {})[cell.link] = cell.report()
    result["steps"] = steps
    result["decide"] = {name: summarize_ns(samples) for name, samples in decide.items()}
    result["consistency"] = _consistency(steps)
    result["onnxruntime"] = None if ort_call is None else ort_call.report()
    result["onnxruntime_call_us"] = None if ort_call is None else result["onnxruntime"]["p50_us"]
    if options.profile:
        result["profile"] = profile_cell(options.profile, cells, options.steps)
    for cell in cells:
        cell.controller.link.close()

    result["loop"] = {"period_error_p99_ms": None, "long_loops": None}
    if options.loop:
        log(f"latency: real loop, {options.ticks} ticks of {options.period_ms:g} ms (MonotonicClock)")
        try:
            result["loop"] = measure_loop(
                options.artifacts, options.ticks, _period_ns(options), options.seed, options.realtime
            )
        except Exception as error:  # reported, the rest still runs
            missing["loop"] = f"{type(error).__name__}: {error}"
    _firmware_parts(options, result, log)
    result["environment"]["load_average_end"] = list(os.getloadavg())
    result["targets"] = evaluate_targets(result)
    result["paper"] = {
        "table4_proposed_s": {f"{env} {n}": value for (env, n), value in PAPER_TABLE4_S.items()},
        "what": "mean computing time per step, MATLAB 2021a + CoppeliaSim 4.2.0 (Sec. 4, Table 4)",
    }
    return result


def _period_ns(options: Options) -> int:
    return int(options.period_ms * 1e6)


def _config(options: Options) -> dict[str, Any]:
    return {
        "artifacts": str(options.artifacts),
        "steps": options.steps,
        "warmup": options.warmup,
        "rounds": options.rounds,
        "ticks": options.ticks,
        "period_ms": options.period_ms,
        "seed": options.seed,
        "backends": list(options.backends),
        "links": list(options.links),
        "realtime_loop": options.realtime,
        "step_span": "Controller.last_compute_ns (perf_counter_ns) of Controller.tick on the real link "
        "class over an in-memory transport (no I/O wait): read + deframe + checks + decode + sensor "
        "state + failsafe + decide + arbitrate + encode + hand-over of the command; steps.*.*.tick: "
        "our span around the whole tick() (adds the status frame and bookkeeping)",
    }


def _load_backends(options: Options, result: dict[str, Any]) -> dict[str, Policy]:
    """Every backend that can be made (the C one after building its library); the rest to ``missing``."""
    missing = result["missing"]
    library: Path | None = None
    if "c" in options.backends:
        try:
            library = build_kernel_library(options.artifacts, options.work)
            result["c_library"] = {"path": str(library), "cflags": " ".join((*C_FLAGS, "-shared", "-fPIC"))}
        except (OSError, RuntimeError) as error:
            missing["c_library"] = str(error)
    policies: dict[str, Policy] = {}
    for name in options.backends:
        try:
            policies[name] = make_backend(name, options.artifacts, options.model, library)
        except Exception as error:  # any failure to load a backend is reported, the others still run
            missing[f"backend:{name}"] = f"{type(error).__name__}: {error}"
    return policies


def _build_cells(
    options: Options, policies: dict[str, Policy], stream: list[list[Reading]], missing: dict[str, str]
) -> list[StepCell]:
    """Pre-encode the stream once per link (robot end), then one controller per backend × link."""
    encoded: dict[str, list[list[Any]]] = {}
    for name in options.links:
        try:
            encoded[name] = encode_stream(name, stream)
        except Exception as error:  # a link that cannot be built is reported, the others still run
            missing[f"link:{name}"] = f"{type(error).__name__}: {error}"
    cells = []
    for backend, policy in policies.items():
        for name, frames in encoded.items():
            link, transport = memory_end(name, "controller")
            controller = Controller(link, policy, make_config(_period_ns(options)))
            cells.append(StepCell(backend, name, controller, transport, frames))
    return cells


def _ort_call(artifacts: Path, first: PolicyInput, missing: dict[str, str]) -> OrtCall | None:
    from controller.policies import find_onnx_model

    try:
        return OrtCall(find_onnx_model(artifacts), [float(v) for v in first.ranges_cm])
    except Exception as error:  # reported, the rest still runs
        missing["onnxruntime_call"] = f"{type(error).__name__}: {error}"
        return None


def _measure_steps(
    options: Options,
    cells: Sequence[StepCell],
    ort_call: OrtCall | None,
    policies: dict[str, Policy],
    observations: Sequence[PolicyInput],
    watch: GcWatch,
) -> dict[str, array[int]]:
    """Warm-up, then interleaved rounds: every cell, both onnxruntime calls, every ``decide`` alone."""
    ort_methods = [] if ort_call is None else [(ort_call, method) for method in OrtCall.METHODS]
    for cell in cells:  # warm-up, not recorded
        with watch.window():
            cell.run(options.warmup, record=False)
    for call, method in ort_methods:
        with watch.window():
            call.run(method, options.warmup, record=False)
    decide: dict[str, array[int]] = {name: array("q") for name in policies}
    for chunk in _chunks(options.steps, options.rounds):
        for cell in cells:
            with watch.window():
                cell.run(chunk, record=True)
        for call, method in ort_methods:
            with watch.window():
                call.run(method, chunk, record=True)
        for name, policy in policies.items():
            with watch.window():
                decide[name].extend(time_decide(policy, observations, chunk))
    return decide


def _firmware_parts(options: Options, result: dict[str, Any], log: Callable[[str], None]) -> None:
    missing = result["missing"]
    result["firmware"] = firmware_figures(options.artifacts)
    if result["firmware"]["flash_bytes"] is None:
        missing["firmware"] = result["firmware"].get("error", "no figures")
    log("latency: callgrind")
    result["c_kernel"] = instruction_count(options.artifacts, options.work, options.callgrind_k)
    if result["c_kernel"]["instructions_per_inference"] is None:
        missing["c_kernel"] = result["c_kernel"].get("error", "no count")


def _consistency(steps: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Cross-checks: the C kernel and the fixed reference decide the same on every link; each link agrees."""
    out: dict[str, Any] = {}
    fixed, c = steps.get("fixed", {}), steps.get("c", {})
    for link in fixed:
        if link in c:
            out[f"c_equals_fixed_{link}"] = fixed[link]["classes_sha256"] == c[link]["classes_sha256"]
    for backend, by_link in steps.items():
        hashes = {cell["classes_sha256"] for cell in by_link.values()}
        out[f"{backend}_same_classes_on_every_link"] = len(hashes) == 1
    return out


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


# --- targets and the table -----------------------------------------------------------------------------


def _get(data: dict[str, Any], *keys: str) -> Any:
    for key in keys:
        if not isinstance(data, dict) or data.get(key) is None:
            return None
        data = data[key]
    return data


def evaluate_targets(result: dict[str, Any]) -> list[dict[str, Any]]:
    """The issue's targets, each with its measured value and whether it holds (None: not measured)."""
    fixed_can = _get(result, "steps", "fixed", "can")
    ort = result.get("onnxruntime")
    targets: list[dict[str, Any]] = []

    def add(name: str, value: Any, limit: Any, ok: bool | None, note: str = "") -> None:
        targets.append({"target": name, "measured": value, "limit": limit, "met": ok, "note": note})

    p99 = None if fixed_can is None else fixed_can["p99_us"]
    add(
        "fixed-point step on CAN, p99 (µs)",
        p99,
        TARGETS["fixed_can_p99_us"],
        _le(p99, TARGETS["fixed_can_p99_us"]),
    )
    for stat in ("p50_us", "p99_us"):
        ratio = None
        if fixed_can is not None and ort is not None and ort[stat] > 0:
            ratio = round(fixed_can[stat] / ort[stat], 2)
        add(
            f"fixed-point CAN step / bare onnxruntime call ({stat[:3]})",
            ratio,
            TARGETS["fixed_can_over_onnxruntime"],
            _le(ratio, TARGETS["fixed_can_over_onnxruntime"]),
        )
    decide = result.get("decide", {})
    python = {name: decide[name] for name in PYTHON_BACKENDS if name in decide}
    if python and ort is not None:
        fastest = min(python, key=lambda name: python[name]["p50_us"])
        value = python[fastest]["p50_us"]
        add(
            f"fastest Python policy ({fastest}) decide p50 < onnxruntime call p50 (µs)",
            value,
            ort["p50_us"],
            value < ort["p50_us"],
        )
        steps = result.get("steps", {})
        step_cells = [
            (b, ln, c["p50_us"]) for b in PYTHON_BACKENDS for ln, c in steps.get(b, {}).items() if ln in LINKS
        ]
        if step_cells:
            b, ln, v = min(step_cells, key=lambda item: item[2])
            add(
                f"fastest Python backend whole step ({b}/{ln}) p50 < onnxruntime call p50 (µs)",
                v,
                ort["p50_us"],
                v < ort["p50_us"],
                "stricter reading: the whole controller step, codec included",
            )
    else:
        add("fastest Python policy faster than the onnxruntime call", None, None, None)
    loop = result.get("loop", {})
    p99_ms, long_loops = loop.get("period_error_p99_ms"), loop.get("long_loops")
    ticks = loop.get("ticks")
    add(
        f"loop period error p99 (ms) over {ticks} ticks",
        p99_ms,
        TARGETS["loop_period_error_p99_ms"],
        _le(p99_ms, TARGETS["loop_period_error_p99_ms"]),
    )
    add("loop long loops", long_loops, TARGETS["loop_long_loops"], _le(long_loops, TARGETS["loop_long_loops"]))
    firmware = result.get("firmware", {})
    for key in ("flash_bytes", "ram_bytes"):
        value = firmware.get(key)
        add(f"Cortex-M4 kernel + model {key}", value, TARGETS[key], _le(value, TARGETS[key]))
    return targets


def _le(value: float | None, limit: float) -> bool | None:
    return None if value is None else value <= limit


def _fmt(value: Any, digits: int = 1) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "NO"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def markdown(result: dict[str, Any]) -> str:
    """The report as Markdown: Table 4 beside ours, the steps, the reference, loop, firmware, targets."""
    lines: list[str] = []
    env = result["environment"]
    ort = result.get("onnxruntime")
    ort_p50 = None if ort is None else ort["p50_us"]
    steps = result.get("steps", {})
    fixed_can = _get(steps, "fixed", "can")
    means = [(b, ln, c["mean_us"]) for b, by in steps.items() for ln, c in by.items() if ln in LINKS]
    worst = max(means, key=lambda item: item[2]) if means else None
    lines.append("# pqlf latency benchmark")
    lines.append("")
    lines.append(
        f"Python {env['python']} on {env['cpu'] or env['platform']} ({env['cpu_count']} CPUs, load "
        f"{env['load_average_start'][0]:.2f} → {env.get('load_average_end', [math.nan])[0]:.2f}); "
        f"perf_counter resolution {env['perf_counter']['resolution_s'] * 1e9:.0f} ns, empty timing span "
        f"p50 {result['timer']['empty_span']['p50_us'] * 1e3:.0f} ns / p99 "
        f"{result['timer']['empty_span']['p99_us'] * 1e3:.0f} ns (not subtracted)."
    )
    gc_info = result.get("gc", {})
    lines.append(
        f"GC: collected before and disabled during every timing window "
        f"({gc_info.get('collections_during_windows')} collections inside windows). The scheduler took "
        f"the CPU away {gc_info.get('involuntary_switches_during_windows')} times inside timing windows "
        "(involuntary context switches): on a shared machine these make the p99 and max columns; "
        "'>1 ms' counts the samples they hit."
    )
    lines.append("")
    lines.append("## Per step: the paper's Table 4 (Proposed) beside ours")
    lines.append("")
    lines.append(
        "| environment | paper (s) | ours: fixed-point step, CAN, mean (s) | paper / ours "
        "| ours: worst cell, mean (s) | paper / worst |"
    )
    lines.append("|---|---:|---:|---:|---:|---:|")
    for (env_name, n), paper in PAPER_TABLE4_S.items():
        ours = None if fixed_can is None else fixed_can["mean_us"] * 1e-6
        worst_s = None if worst is None else worst[2] * 1e-6
        lines.append(
            f"| {env_name} {n} | {paper:.3f} | {_fmt(ours, 6)} | {_ratio(paper, ours)} | "
            f"{_fmt(worst_s, 6)} | {_ratio(paper, worst_s)} |"
        )
    if worst is not None:
        lines.append("")
        lines.append(
            f"Worst cell: {worst[0]} / {worst[1]}. The paper's figure is a mean per step in MATLAB + "
            "CoppeliaSim on a desktop; ours is the controller step alone (no simulator) on this host."
        )
    lines.append("")
    lines.append("## Per-step compute, every backend × link (µs)")
    lines.append("")
    lines.append(
        "| backend | link | p50 | p99 | max | mean | n | >1 ms | p50 / ORT call | whole tick() p50 / p99 | valid |"
    )
    lines.append("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for backend, by_link in steps.items():
        for link, cell in by_link.items():
            whole = cell["tick"]
            shown = f"{link} (no codec)" if link == NO_CODEC else link
            lines.append(
                f"| {backend} | {shown} | {cell['p50_us']:.1f} | {cell['p99_us']:.1f} | "
                f"{cell['max_us']:.1f} | {cell['mean_us']:.1f} | {cell['n']} | {cell['over_1ms']} | "
                f"{_ratio(cell['p50_us'], ort_p50)} | {whole['p50_us']:.1f} / {whole['p99_us']:.1f} | "
                f"{_fmt(cell['valid'])} |"
            )
    lines.append("")
    lines.append("## Policy decide alone, and the bare onnxruntime call (µs)")
    lines.append("")
    lines.append("| what | p50 | p99 | max | mean | n | p50 / ORT call |")
    lines.append("|---|---:|---:|---:|---:|---:|---:|")
    for name, cell in result.get("decide", {}).items():
        lines.append(
            f"| decide: {name} | {cell['p50_us']:.2f} | {cell['p99_us']:.2f} | {cell['max_us']:.1f} | "
            f"{cell['mean_us']:.2f} | {cell['n']} | {_ratio(cell['p50_us'], ort_p50)} |"
        )
    if ort is not None:
        for method, cell in ort["methods"].items():
            mark = " (reference)" if method == ort["chosen"] else ""
            lines.append(
                f"| onnxruntime {method}{mark} | {cell['p50_us']:.2f} | {cell['p99_us']:.2f} | "
                f"{cell['max_us']:.1f} | {cell['mean_us']:.2f} | {cell['n']} | — |"
            )
    empty = result["timer"]["empty_span"]
    lines.append(
        f"| empty timing span | {empty['p50_us']:.3f} | {empty['p99_us']:.3f} | {empty['max_us']:.1f} | "
        f"{empty['mean_us']:.3f} | {empty['n']} | — |"
    )
    jitter = result["timer"].get("jitter_reference")
    if jitter:
        lines.append(
            f"| machine jitter reference ({jitter['work']}) | {jitter['p50_us']:.2f} | {jitter['p99_us']:.2f} | "
            f"{jitter['max_us']:.1f} | {jitter['mean_us']:.2f} | {jitter['n']} | — |"
        )
        lines.append("")
        lines.append(
            f"The jitter reference is fixed arithmetic, no allocation and no I/O: its p99 is "
            f"{jitter['p99_over_p50']}× its p50 on this machine, and every span here, a step's too, "
            "carries the same noise."
        )
    loop = result.get("loop", {})
    if loop.get("ticks"):
        lines.append("")
        lines.append(f"## Real loop: {loop['ticks']} ticks of {loop['period_ms']:g} ms")
        lines.append("")
        lines.append(
            f"Policy {loop['policy']}, link {loop['link']}; {loop['clock']}; GC {loop['gc']}; "
            f"{loop['scheduling']}; load {loop['load_average_at_start']:.2f} at the start; "
            f"{loop['involuntary_switches']} involuntary context switches and "
            f"{_fmt(loop.get('host_steal_ms'), 0)} ms of host steal time during the loop. "
            f"Compute inside the loop: p50 {loop['compute_p50_us']:.0f} µs, above the step figures "
            "(the same work back to back): a tick after a sleep starts with cold caches, and here it "
            "also crosses python-can's virtual bus."
        )
        lines.append("")
        lines.append("| period error p50 | p99 | max | long loops | overruns | drift at end | compute p99 |")
        lines.append("|---:|---:|---:|---:|---:|---:|---:|")
        lines.append(
            f"| {loop['period_error_p50_ms']:.3f} ms | {loop['period_error_p99_ms']:.3f} ms | "
            f"{loop['period_error_max_ms']:.3f} ms | {loop['long_loops']} | {loop['overruns']} | "
            f"{loop['drift_ms']:.3f} ms | {loop['compute_p99_us']:.1f} µs |"
        )
    fw, ck = result.get("firmware", {}), result.get("c_kernel", {})
    lines.append("")
    lines.append("## Firmware")
    lines.append("")
    lines.append(
        f"Cortex-M4 kernel + model: flash {_fmt(fw.get('flash_bytes'))} B, "
        f"RAM {_fmt(fw.get('ram_bytes'))} B (from {fw.get('source')}). Host C kernel: "
        f"{_fmt(ck.get('instructions_per_inference'))} instructions per inference "
        f"(callgrind, K = {ck.get('k')}, difference method; inclusive count of "
        f"{ck.get('function')} per call {_fmt(ck.get('inclusive_per_call'))})."
    )
    lines.append("")
    lines.append("## Targets")
    lines.append("")
    lines.append("| target | measured | limit | met |")
    lines.append("|---|---:|---:|---|")
    for target in result.get("targets", []):
        met = target["met"]
        shown = "not measured" if met is None else ("yes" if met else "**NO**")
        lines.append(f"| {target['target']} | {_fmt(target['measured'], 3)} | {_fmt(target['limit'])} | {shown} |")
    if result.get("missing"):
        lines.append("")
        lines.append("Not measured: " + "; ".join(f"{k}: {v}" for k, v in result["missing"].items()))
    return "\n".join(lines) + "\n"


def _ratio(a: float | None, b: float | None) -> str:
    if a is None or b is None or b == 0:
        return "—"
    return f"{a / b:.1f}×"


# --- command line ---------------------------------------------------------------------------------


def parse_args(argv: Sequence[str] | None = None) -> Options:
    parser = argparse.ArgumentParser(
        prog="python -m hil.latency",
        description="Per-step latency of the controller (every policy backend × link codec), the bare "
        "onnxruntime call, the real 100 ms loop, and the firmware figures; JSON and a Markdown table.",
    )
    parser.add_argument("--json", type=Path, default=DEFAULT_JSON, help=f"report file (default {DEFAULT_JSON})")
    parser.add_argument("--markdown", type=Path, help="Markdown table (default: the JSON path with .md)")
    parser.add_argument(
        "--artifacts",
        type=Path,
        default=DEFAULT_ARTIFACTS,
        help="export folder (model.onnx, fixed_point.json, C)",
    )
    parser.add_argument("--model", type=Path, help="float model folder or model.json (default: found in ARTIFACTS)")
    parser.add_argument("--work", type=Path, default=DEFAULT_WORK, help="scratch folder for the .so and callgrind")
    parser.add_argument("--steps", type=int, default=10_000, help="timed steps per backend × link (default 10000)")
    parser.add_argument("--warmup", type=int, default=1_000, help="untimed steps per cell first (default 1000)")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds the steps are split into")
    parser.add_argument("--ticks", type=int, default=600, help="ticks of the real loop (default 600)")
    parser.add_argument("--period-ms", type=float, default=100.0, help="loop period (default 100 ms)")
    parser.add_argument("--no-loop", action="store_true", help="skip the real-time loop")
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="run the loop (only the loop) under SCHED_FIFO, as a deployed controller would; needs root "
        "or CAP_SYS_NICE, falls back to the default scheduler and says so",
    )
    parser.add_argument("--callgrind-k", type=int, default=2_000, help="inferences in the callgrind driver")
    parser.add_argument("--backends", default=",".join(BACKENDS), help=f"comma list from {','.join(BACKENDS)}")
    parser.add_argument(
        "--links",
        default=",".join(DEFAULT_LINKS),
        help=f"comma list from {','.join(DEFAULT_LINKS)} ({NO_CODEC}: no codec, a diagnostic baseline)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the input stream")
    parser.add_argument("--profile", metavar="BACKEND:LINK", help="also cProfile that cell (e.g. fixed:can)")
    args = parser.parse_args(argv)
    backends = tuple(b for b in args.backends.split(",") if b)
    links = tuple(ln for ln in args.links.split(",") if ln)
    for chosen, allowed, what in ((backends, BACKENDS, "backend"), (links, DEFAULT_LINKS, "link")):
        unknown = [c for c in chosen if c not in allowed]
        if unknown:
            parser.error(f"unknown {what} {unknown}; choose from {', '.join(allowed)}")
    if args.steps < 1 or args.warmup < 0 or args.ticks < 2 or args.period_ms <= 0 or args.callgrind_k < 1:
        parser.error("need --steps ≥ 1, --warmup ≥ 0, --ticks ≥ 2, --period-ms > 0, --callgrind-k ≥ 1")
    return Options(
        artifacts=args.artifacts,
        model=args.model,
        work=args.work,
        json_path=args.json,
        markdown_path=args.markdown,
        steps=args.steps,
        warmup=args.warmup,
        rounds=args.rounds,
        ticks=args.ticks,
        period_ms=args.period_ms,
        callgrind_k=args.callgrind_k,
        backends=backends,
        links=links,
        seed=args.seed,
        profile=args.profile,
        loop=not args.no_loop,
        realtime=args.realtime,
    )


def main(argv: Sequence[str] | None = None) -> int:
    options = parse_args(argv)
    result = run_bench(options, log=lambda line: print(line, file=sys.stderr))
    write_json_atomic(options.json_path, result)
    table = markdown(result)
    md_path = options.markdown_path or options.json_path.with_suffix(".md")
    write_text_atomic(md_path, table)
    print(table)
    if "profile" in result:
        print(result["profile"].get("text", result["profile"]))
    print(f"latency: {options.json_path} and {md_path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
