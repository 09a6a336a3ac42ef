"""The targets (measured value, limit, met) and the Markdown report with the paper's Table 4 beside ours."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from hil.latency.config import LINKS, NO_CODEC, PAPER_TABLE4_S, PYTHON_BACKENDS, TARGETS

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
    _c_step_targets(result, add)
    return targets


def _c_step_targets(result: dict[str, Any], add: Callable[[str, Any, Any, bool | None], None]) -> None:
    """The C step's latency targets: in the C harness p99 ≤ 5 µs and ≤ 1 × onnxruntime; through ctypes ≤ 3 ×."""
    harness, ctypes_row = _get(result, "c_step", "harness"), _get(result, "c_step", "ctypes")
    ort = result.get("onnxruntime")
    p99 = None if harness is None else harness["p99_us"]
    add("C step in the C harness, p99 (µs)", p99, TARGETS["c_harness_p99_us"], _le(p99, TARGETS["c_harness_p99_us"]))
    for name, row, key in (("C harness", harness, "c_harness"), ("C step through ctypes", ctypes_row, "c_ctypes")):
        ratio = None
        if row is not None and ort is not None and ort["p99_us"] > 0:
            ratio = round(row["p99_us"] / ort["p99_us"], 3)
        limit = TARGETS[f"{key}_over_onnxruntime"]
        add(f"{name} p99 / bare onnxruntime call p99", ratio, limit, _le(ratio, limit))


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
    ort = result.get("onnxruntime")
    ort_p50 = None if ort is None else ort["p50_us"]
    sections = (
        _md_header(result),
        _md_table4(result.get("steps", {})),
        _md_steps(result.get("steps", {}), ort_p50),
        _md_decide(result, ort, ort_p50),
        _md_c_step(result.get("c_step", {}), ort),
        _md_loop(result.get("loop", {})),
        _md_firmware(result.get("firmware", {}), result.get("c_kernel", {})),
        _md_targets(result),
    )
    return "\n".join(line for section in sections for line in section) + "\n"


def _md_header(result: dict[str, Any]) -> list[str]:
    env = result["environment"]
    empty = result["timer"]["empty_span"]
    gc_info = result.get("gc", {})
    return [
        "# pqlf latency benchmark",
        "",
        f"Python {env['python']} on {env['cpu'] or env['platform']} ({env['cpu_count']} CPUs, load "
        f"{env['load_average_start'][0]:.2f} → {env.get('load_average_end', [math.nan])[0]:.2f}); "
        f"perf_counter resolution {env['perf_counter']['resolution_s'] * 1e9:.0f} ns, empty timing span "
        f"p50 {empty['p50_us'] * 1e3:.0f} ns / p99 {empty['p99_us'] * 1e3:.0f} ns (not subtracted).",
        f"GC: collected before and disabled during every timing window "
        f"({gc_info.get('collections_during_windows')} collections inside windows). The scheduler took "
        f"the CPU away {gc_info.get('involuntary_switches_during_windows')} times inside timing windows "
        "(involuntary context switches): on a shared machine these make the p99 and max columns; "
        "'>1 ms' counts the samples they hit.",
    ]


def _md_table4(steps: dict[str, dict[str, Any]]) -> list[str]:
    fixed_can = _get(steps, "fixed", "can")
    means = [(b, ln, c["mean_us"]) for b, by in steps.items() for ln, c in by.items() if ln in LINKS]
    worst = max(means, key=lambda item: item[2]) if means else None
    ours = None if fixed_can is None else fixed_can["mean_us"] * 1e-6
    worst_s = None if worst is None else worst[2] * 1e-6
    lines = [
        "",
        "## Per step: the paper's Table 4 (Proposed) beside ours",
        "",
        "| environment | paper (s) | ours: fixed-point step, CAN, mean (s) | paper / ours "
        "| ours: worst cell, mean (s) | paper / worst |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for (env_name, n), paper in PAPER_TABLE4_S.items():
        lines.append(
            f"| {env_name} {n} | {paper:.3f} | {_fmt(ours, 6)} | {_ratio(paper, ours)} | "
            f"{_fmt(worst_s, 6)} | {_ratio(paper, worst_s)} |"
        )
    if worst is not None:
        lines += [
            "",
            f"Worst cell: {worst[0]} / {worst[1]}. The paper's figure is a mean per step in MATLAB + "
            "CoppeliaSim on a desktop; ours is the controller step alone (no simulator) on this host.",
        ]
    return lines


def _md_steps(steps: dict[str, dict[str, Any]], ort_p50: float | None) -> list[str]:
    lines = [
        "",
        "## Per-step compute, every backend × link (µs)",
        "",
        "| backend | link | p50 | p99 | max | mean | n | >1 ms | p50 / ORT call | whole tick() p50 / p99 | valid |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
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
    return lines


def _md_decide(result: dict[str, Any], ort: dict[str, Any] | None, ort_p50: float | None) -> list[str]:
    lines = [
        "",
        "## Policy decide alone, and the bare onnxruntime call (µs)",
        "",
        "| what | p50 | p99 | max | mean | n | p50 / ORT call |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, cell in result.get("decide", {}).items():
        lines.append(
            f"| decide: {name} | {cell['p50_us']:.2f} | {cell['p99_us']:.2f} | {cell['max_us']:.1f} | "
            f"{cell['mean_us']:.2f} | {cell['n']} | {_ratio(cell['p50_us'], ort_p50)} |"
        )
    for method, cell in ({} if ort is None else ort["methods"]).items():
        mark = " (reference)" if ort is not None and method == ort["chosen"] else ""
        lines.append(
            f"| onnxruntime {method}{mark} | {cell['p50_us']:.2f} | {cell['p99_us']:.2f} | "
            f"{cell['max_us']:.1f} | {cell['mean_us']:.2f} | {cell['n']} | — |"
        )
    empty = result["timer"]["empty_span"]
    lines.append(
        f"| empty timing span | {empty['p50_us']:.3f} | {empty['p99_us']:.3f} | {empty['max_us']:.1f} | "
        f"{empty['mean_us']:.3f} | {empty['n']} | — |"
    )
    return lines + _md_jitter(result["timer"].get("jitter_reference"))


def _md_c_step(rows: dict[str, Any], ort: dict[str, Any] | None) -> list[str]:
    """The C step's rows beside the bare onnxruntime call (the step-table row ``c_step`` is the third)."""
    named = [("C step in a C harness (no Python)", rows.get("harness")), ("C step through ctypes", rows.get("ctypes"))]
    shown = [(name, row) for name, row in named if row]
    if not shown:
        return []
    lines = [
        "",
        "## The C controller step (fixed-point kernel, CAN frames in → command frame out), µs",
        "",
        "| what | p50 | p99 | max | n | STOPs | p99 / ORT call p99 |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    ort_p99 = None if ort is None else ort["p99_us"]
    for name, row in shown:
        lines.append(
            f"| {name} | {row['p50_us']:.3f} | {row['p99_us']:.3f} | {row['max_us']:.1f} | {row['n']} | "
            f"{row['stops']} | {_ratio(row['p99_us'], ort_p99)} |"
        )
    note = "The host controller with the C core (python-can receive + C step + send) is the `c_step` row."
    return [*lines, "", note]


def _md_jitter(jitter: dict[str, Any] | None) -> list[str]:
    if not jitter:
        return []
    return [
        f"| machine jitter reference ({jitter['work']}) | {jitter['p50_us']:.2f} | {jitter['p99_us']:.2f} | "
        f"{jitter['max_us']:.1f} | {jitter['mean_us']:.2f} | {jitter['n']} | — |",
        "",
        f"The jitter reference is fixed arithmetic, no allocation and no I/O: its p99 is "
        f"{jitter['p99_over_p50']}× its p50 on this machine, and every span here, a step's too, "
        "carries the same noise.",
    ]


def _md_loop(loop: dict[str, Any]) -> list[str]:
    if not loop.get("ticks"):
        return []
    return [
        "",
        f"## Real loop: {loop['ticks']} ticks of {loop['period_ms']:g} ms",
        "",
        f"Policy {loop['policy']}, link {loop['link']}; {loop['clock']}; GC {loop['gc']}; "
        f"{loop['scheduling']}; load {loop['load_average_at_start']:.2f} at the start; "
        f"{loop['involuntary_switches']} involuntary context switches and "
        f"{_fmt(loop.get('host_steal_ms'), 0)} ms of host steal time during the loop. "
        f"Compute inside the loop: p50 {loop['compute_p50_us']:.0f} µs, above the step figures "
        "(the same work back to back): a tick after a sleep starts with cold caches, and here it "
        "also crosses python-can's virtual bus.",
        "",
        "| period error p50 | p99 | max | long loops | overruns | drift at end | compute p99 |",
        "|---:|---:|---:|---:|---:|---:|---:|",
        f"| {loop['period_error_p50_ms']:.3f} ms | {loop['period_error_p99_ms']:.3f} ms | "
        f"{loop['period_error_max_ms']:.3f} ms | {loop['long_loops']} | {loop['overruns']} | "
        f"{loop['drift_ms']:.3f} ms | {loop['compute_p99_us']:.1f} µs |",
    ]


def _md_firmware(fw: dict[str, Any], ck: dict[str, Any]) -> list[str]:
    return [
        "",
        "## Firmware",
        "",
        f"Cortex-M4 kernel + model: flash {_fmt(fw.get('flash_bytes'))} B, "
        f"RAM {_fmt(fw.get('ram_bytes'))} B (from {fw.get('source')}). Host C kernel: "
        f"{_fmt(ck.get('instructions_per_inference'))} instructions per inference "
        f"(callgrind, K = {ck.get('k')}, difference method; inclusive count of "
        f"{ck.get('function')} per call {_fmt(ck.get('inclusive_per_call'))}).",
        *_md_stages(fw.get("step_instructions") or {}),
    ]


def _md_stages(per_cpu: dict[str, Any]) -> list[str]:
    """The whole step's instructions per tick on each emulated CPU, split into its stages (the manifest's)."""
    if not per_cpu:
        return []
    stages = ("frame_checks", "geometry", "policy", "executor", "output_frames")
    lines = ["", "Instructions per `pqlf_step` on the emulated MCU (kernel policy; QEMU, SysTick under -icount):", "",
             "| CPU | tick | total | " + " | ".join(s.replace("_", " ") for s in stages) + " |",
             "|---|---|---:|" + "---:|" * len(stages)]  # fmt: skip
    for cpu, ticks in per_cpu.items():
        for name, tick in ticks.items():
            cells = [str(tick["stages"].get(s, "–")) for s in stages]
            lines.append(f"| {cpu} | {name} | {tick['instructions']} | " + " | ".join(cells) + " |")
    return lines


def _md_targets(result: dict[str, Any]) -> list[str]:
    lines = ["", "## Targets", "", "| target | measured | limit | met |", "|---|---:|---:|---|"]
    for target in result.get("targets", []):
        met = target["met"]
        shown = "not measured" if met is None else ("yes" if met else "**NO**")
        lines.append(f"| {target['target']} | {_fmt(target['measured'], 3)} | {_fmt(target['limit'])} | {shown} |")
    if result.get("missing"):
        lines += ["", "Not measured: " + "; ".join(f"{k}: {v}" for k, v in result["missing"].items())]
    return lines


def _ratio(a: float | None, b: float | None) -> str:
    if a is None or b is None or b == 0:
        return "—"
    return f"{a / b:.1f}×"
