"""Latency benchmark: per-step compute, the bare onnxruntime call, the real 100 ms loop, firmware figures.

``python -m hil.latency --json build/bench/latency.json`` (``make bench``) measures, in one run: (1) the
controller's per-step compute for every policy backend on every link codec, through the real link classes
over in-memory transports; (2) the bare onnxruntime call on the same model; (3) the real loop on the
monotonic clock (period error, long loops, drift); (4) flash/RAM of the Cortex-M builds and instructions per
inference (callgrind); (5) the C controller step in a C harness, through ctypes and as the core of the
host controller; (6) a Markdown table beside the paper's Table 4.

The collector is off during timing windows (collections are counted), nothing is subtracted, cells are
measured in interleaved rounds, and every cell checks that its frames were accepted and that the controller
did not sit in STOP. docs/HIL.md says what each figure measures.

Modules: ``config``, ``stats``, ``transports``, ``steps`` (1), ``ort_call`` (2), ``loop`` (3), ``firmware``
(4), ``c_step`` (5), ``measure`` (the whole run), ``report`` (targets, Markdown), ``cli`` (the flags).
"""

from __future__ import annotations

from hil.latency.config import BACKENDS, DEFAULT_LINKS, LINKS, NO_CODEC, PAPER_TABLE4_S, TARGETS, Options
from hil.latency.measure import run_bench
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
