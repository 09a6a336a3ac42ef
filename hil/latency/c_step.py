"""Part 5, the C controller step (``export/c/src/pqlf_controller.c``, fixed-point kernel) in the benchmark.

Three rows, on the CAN frames of the same recorded stream as the Python rows:

- ``harness``: ``export/c/harness/pqlf_step_bench.c``, a C ``main`` timing each ``pqlf_step`` with
  ``clock_gettime`` (≥ 10⁵ steps, no Python; built by ``export.host_c``);
- ``ctypes``: :class:`controller.firmware.FirmwareStep` from Python, frames in → frames out;
- the host controller with the C core (python-can receive + C step + send) is a cell of the step
  table (backend ``c_step``, built by :func:`c_step_controller`), measured with the others.
"""

from __future__ import annotations

import subprocess
import time
from array import array
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import can

from controller.errors import ExportError
from controller.files import write_text_atomic
from controller.firmware import FirmwareStep, Frame, frame_of, integer_config
from controller.firmware import make_controller as make_firmware_controller
from controller.link import Link
from controller.loop import Controller, ControllerConfig
from controller.messages import Mode
from controller.policies import Policy
from export.c_codegen import c_array, static_source
from export.controller_codegen import EXAMPLE, PIL_MAIN
from export.controller_cost import COST_FRAMES_HEADER, cost_frames_header
from export.controller_sil import build_library
from export.host_c import compile_host, host_flags
from hil.latency.stats import summarize_ns

HARNESS: Final = "pqlf_step_bench.c"
HARNESS_STEPS: Final = 100_000
_NOT_HOST: Final = (EXAMPLE, PIL_MAIN, "pqlf_controller.c", HARNESS)
"""Sources in the step's folder that are not part of a host build with the kernel."""


def build(artifacts: Path, work: Path) -> Path:
    """The step with the kernel exported to ``artifacts`` as a shared library in ``work/c_step``."""
    return build_library(work / "c_step", kernel_artifacts=artifacts)


def can_ticks(encoded: Sequence[Sequence[Any]]) -> list[list[Frame]]:
    """The CAN link's encoded stream (python-can messages per tick) as the step's frames."""
    return [[frame_of(message) for message in tick if isinstance(message, can.Message)] for tick in encoded]


def run_harness(
    library: Path, ticks: Sequence[Sequence[Frame]], config: ControllerConfig, steps: int
) -> dict[str, Any]:
    """``steps`` timed steps in the C harness; the spans' summary (µs), the run's checks and the build flags.

    Raises :class:`ExportError` when the harness does not build, run or report.
    """
    folder = library.parent
    raw = bytes(integer_config(config, use_kernel=True))
    header = cost_frames_header(ticks) + "\n".join(c_array("uint8_t", "pqlf_bench_config", list(raw))) + "\n"
    write_text_atomic(folder / COST_FRAMES_HEADER, header)
    harness = write_text_atomic(folder / HARNESS, static_source(HARNESS))
    units = [path for path in sorted(folder.glob("*.c")) if path.name not in _NOT_HOST]
    exe = compile_host([harness, *units], folder / "pqlf_step_bench", include=[folder])
    spans_file = folder / "pqlf_step_bench.spans"
    command = [str(exe), str(steps), str(spans_file)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, check=False)
    words = done.stdout.split()
    if done.returncode != 0 or len(words) != 6:
        raise ExportError(f"the C harness failed ({done.returncode}): {done.stderr.strip()[-300:]}")
    spans = array("q")
    spans.frombytes(spans_file.read_bytes())
    out = summarize_ns(spans)
    out.update(
        stops=int(words[3]),
        frames_out=int(words[5]),
        recorded_ticks=len(ticks),
        cflags=" ".join(host_flags()),
        clock="clock_gettime(CLOCK_MONOTONIC) around each pqlf_step (not subtracted)",
    )
    out["valid"] = out["n"] == steps and out["stops"] == 0
    return out


def time_ctypes(library: Path, ticks: Sequence[Sequence[Frame]], config: ControllerConfig, n: int) -> dict[str, Any]:
    """``n`` steps through ctypes (:meth:`FirmwareStep.step`: frames in, frames out), each timed from Python."""
    step = FirmwareStep(library, config, use_kernel=True)
    perf = time.perf_counter_ns
    spans = array("q", bytes(8 * n))
    stops = 0
    for k in range(n):
        frames = ticks[k % len(ticks)]
        if k and k % len(ticks) == 0:
            step = FirmwareStep(library, config, use_kernel=True)  # a fresh state for the replayed stream
        t0 = perf()
        step.step(frames, k % len(ticks))
        spans[k] = perf() - t0
        stops += step.decision.mode == Mode.STOP
    out = summarize_ns(spans)
    out.update(stops=stops, valid=stops == 0, span="perf_counter_ns around FirmwareStep.step (ctypes)")
    return out


def c_step_controller(link: Link[Any], policy: Policy, config: ControllerConfig, library: Path) -> Controller:
    """The host controller with the C core on ``link`` (what ``python -m controller --firmware host`` runs)."""
    return make_firmware_controller("host", link, policy, config, None, library)
