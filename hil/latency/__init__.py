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
5. **The C controller step** (``hil.latency.c_step``; fixed-point kernel, CAN frames in → command
   frame out): in a C harness with no Python (10⁵ steps), through ctypes, and as the core of the
   host controller (the ``c_step`` cells of part 1, on CAN and serial), with issue 11's targets.
6. **A Markdown table** (printed, and saved next to the JSON) with the paper's Table 4 beside
   ours and the ratios.

Honesty rules kept by the code: ``gc.collect()`` before and ``gc.disable()`` during every
timing window (collections during windows are counted through ``gc.callbacks``; the loop of
part 3 runs with the collector on, as a deployed loop would); the timer's resolution and
the measured cost of an empty timing span are reported, and nothing is subtracted; the
cells are measured in interleaved rounds so that machine noise spreads over all of them;
every cell checks that its frames were all accepted and that the controller did not sit in
STOP (which would time the failsafe instead of the policy).

Modules: ``config`` (backends, links, the options, Table 4, the targets), ``stats``
(percentiles, GC watch, jitter), ``transports`` (the in-memory transports), ``steps`` (part 1),
``ort_call`` (part 2), ``loop`` (part 3), ``firmware`` (part 4 and the ctypes C policy),
``bench`` (the whole run), ``report`` (targets, Markdown), ``cli`` (the flags).
"""

from __future__ import annotations

from hil.latency.bench import run_bench
from hil.latency.config import BACKENDS, DEFAULT_LINKS, LINKS, NO_CODEC, PAPER_TABLE4_S, TARGETS, Options
from hil.latency.report import markdown

__all__ = [
    "BACKENDS",
    "DEFAULT_LINKS",
    "LINKS",
    "NO_CODEC",
    "PAPER_TABLE4_S",
    "TARGETS",
    "Options",
    "markdown",
    "run_bench",
]
