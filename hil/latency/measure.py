"""The whole run: every part in order; the report is a dict (the JSON's content)."""

from __future__ import annotations

import os
import platform
import sys
import time
from array import array
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from controller.errors import ExportError
from controller.loop import Controller
from controller.messages import (
    Reading,
)
from controller.policies import Policy, PolicyInput
from export.host_c import host_flags
from hil.latency import c_step
from hil.latency.config import C_STEP, FORMAT, PAPER_TABLE4_S, Options
from hil.latency.firmware import build_kernel_library, firmware_figures, instruction_count, make_backend
from hil.latency.loop import measure_loop
from hil.latency.ort_call import OrtCall
from hil.latency.report import evaluate_targets
from hil.latency.stats import GcWatch, jitter_reference, summarize_ns, timer_overhead
from hil.latency.steps import StepCell, input_stream, make_config, policy_inputs, profile_cell, time_decide
from hil.latency.transports import encode_stream, memory_end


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
        step_library = _c_step_library(options, policies, missing)
        stream = input_stream(options.warmup + options.steps * (2 if options.profile else 1), options.seed)
        cells = _build_cells(options, policies, stream, missing, step_library)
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
    if step_library is not None:
        log(f"latency: the C step, {c_step.HARNESS_STEPS} steps in the C harness and {options.steps} through ctypes")
        result["c_step"] = _c_step_rows(options, step_library, cells, missing)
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
            result["c_library"] = {"path": str(library), "cflags": " ".join(host_flags(shared=True))}
        except (OSError, ExportError) as error:
            missing["c_library"] = str(error)
    policies: dict[str, Policy] = {}
    for name in options.backends:
        try:
            policies[name] = make_backend(name, options.artifacts, options.model, library)
        except Exception as error:  # any failure to load a backend is reported, the others still run
            missing[f"backend:{name}"] = f"{type(error).__name__}: {error}"
    return policies


def _c_step_library(options: Options, policies: dict[str, Policy], missing: dict[str, str]) -> Path | None:
    """The C step with the kernel (needs the fixed backend: the policy it runs), or None and why in ``missing``."""
    if not options.c_step or "fixed" not in policies:
        missing["c_step"] = "not asked (--no-c-step) or no fixed backend (the policy the C step runs)"
        return None
    try:
        return c_step.build(options.artifacts, options.work)
    except (OSError, ExportError) as error:
        missing["c_step"] = str(error)
        return None


def _c_step_rows(options: Options, library: Path, cells: Sequence[StepCell], missing: dict[str, str]) -> dict[str, Any]:
    """The C harness and the ctypes rows over the CAN cells' frames (the same stream as every cell)."""
    can_cells = [cell for cell in cells if cell.link == "can"]
    if not can_cells:
        missing["c_step"] = "no CAN link: the C step's rows replay its frames"
        return {}
    ticks = c_step.can_ticks(can_cells[0].frames)
    config = make_config(_period_ns(options))
    out: dict[str, Any] = {"library": str(library)}
    try:
        out["harness"] = c_step.run_harness(library, ticks, config, c_step.HARNESS_STEPS)
    except ExportError as error:
        missing["c_step_harness"] = str(error)
    out["ctypes"] = c_step.time_ctypes(library, ticks, config, options.steps)
    return out


def _build_cells(
    options: Options,
    policies: dict[str, Policy],
    stream: list[list[Reading]],
    missing: dict[str, str],
    step_library: Path | None = None,
) -> list[StepCell]:
    """Pre-encode the stream once per link (robot end), then one controller per backend × link, and the
    host controller with the C core (backend ``c_step``) on CAN and serial."""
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
    for name in ("can", "serial"):
        if step_library is not None and name in encoded:
            link, transport = memory_end(name, "controller")
            config = make_config(_period_ns(options))
            controller = c_step.c_step_controller(link, policies["fixed"], config, step_library)
            cells.append(StepCell(C_STEP, name, controller, transport, encoded[name]))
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
    fixed = steps.get("fixed", {})
    for other in ("c", C_STEP):
        for link, cell in steps.get(other, {}).items():
            if link in fixed:
                out[f"{other}_equals_fixed_{link}"] = fixed[link]["classes_sha256"] == cell["classes_sha256"]
    for backend, by_link in steps.items():
        hashes = {cell["classes_sha256"] for cell in by_link.values()}
        out[f"{backend}_same_classes_on_every_link"] = len(hashes) == 1
    return out
