"""The whole controller on the target: flash, RAM and worst stack per Cortex-M, instructions per step on the M4.

The image measured is the CAN step with the fixed-point kernel, its model and one ``pqlf_state``
(``export/c/harness/pqlf_controller_size.c``), linked with the start-up code and ``memcpy``/``memset``:

- ``flash_bytes`` = text + rodata + initialised data of the linked image (vectors, start-up and the
  measuring ``main`` included);
- ``ram_bytes`` = the controller's data + bss (none: no globals) + one ``pqlf_state`` + the worst
  stack below any of its entry points (``-fcallgraph-info``; libgcc helpers bounded by their pushes);
  ``image_ram_bytes`` is the whole image's, the measuring ``main``'s locals and inputs included.

Instructions: ``export/c/harness/pqlf_controller_cost.c`` replays recorded CAN ticks (clear, then a blocked
front sonar, then silence until STOP) on QEMU ``mps2-an386`` under ``-icount`` and times each
``pqlf_step`` with SysTick; a block of 1,000 ``nop`` calibrates SysTick counts to instructions.
:func:`controller_figures` is what ``make firmware`` and the export's manifest record.
"""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

from controller.codecs.can_codec import CanSensorEncoder
from controller.codecs.common import SensorBatch
from controller.errors import ExportError
from controller.files import write_text_atomic
from controller.firmware import Frame, runs_in_step
from controller.fixed_point import FixedPointModel
from controller.messages import HeadingReading, Mode, PositionFix
from export.arm import (
    CPUS,
    PIL_LINKER_SCRIPTS,
    PIL_MACHINES,
    QEMU_MACHINE,
    CallGraph,
    arm_compile,
    arm_link,
    defined_symbols,
    float_symbols,
    linked_helpers,
    register_count,
    section_sizes,
)
from export.c_codegen import c_array, static_source
from export.controller_codegen import EXAMPLE, KERNEL_UNIT, copy_kernel, write_controller_sources
from export.host_c import compile_host, run, tool

BUDGETS: Final = {"cortex-m4": {"flash_bytes": 8192, "ram_bytes": 1024}, "cortex-m0": {"flash_bytes": 12288}}
"""The size targets of the whole controller image, per CPU."""
BLOCKED_TICK_BUDGET: Final = 4000
SECURED_BLOCKED_TICK_BUDGET: Final = 24000
"""A secured blocked tick (three MACs verified, two computed) on the emulated Cortex-M4."""
SIZE_FLAGS: Final = ("-DPQLF_CONTROLLER_NO_SERIAL",)
"""The measured image is a CAN controller: no serial receive state in its pqlf_state."""
COST_QEMU_ICOUNT: Final = "shift=5"
"""32 ns per instruction: finer than SysTick's 40 ns at the machine's 25 MHz, so a count resolves one instruction."""
M0_COST_QEMU_ICOUNT: Final = "shift=7"
"""On the microbit SysTick counts QEMU's 16 MHz cpuclk (62.5 ns): 128 ns per instruction, two counts each."""
M0_COST_NOPS: Final = 256
"""The M0's calibration block (a Thumb-1 literal load reaches 1 KiB: 1,000 nops do not assemble there)."""
GOAL_MM: Final = (5000, 3000)
PHASES: Final = (("clear", 15, (300, 300, 300), Mode.GOAL), ("blocked", 6, (300, 10, 300), Mode.AVOID))
SILENT_TICKS: Final = 6
_STATIC: Final = (
    "startup.c",
    "semihost.h",
    "mps2.ld",
    "nrf51.ld",
    "pqlf_mem.c",
    "pqlf_controller_size.c",
    "pqlf_controller_cost.c",
    "pqlf_stage_marks.h",
)
_UNITS: Final = ("startup.c", "pqlf_dbc.c", KERNEL_UNIT, "pqlf_infer.c", "pqlf_cmac.c", "pqlf_mem.c")
_CONTROLLER_UNITS: Final = ("pqlf_dbc", Path(KERNEL_UNIT).stem, "pqlf_infer", "pqlf_cmac")
ENTRY_POINTS: Final = (
    "pqlf_step",
    "pqlf_init",
    "pqlf_config_defaults",
    "pqlf_set_goal",
    "pqlf_set_key",
    "pqlf_clear_key",
    "pqlf_get_freshness",
    "pqlf_set_freshness",
)
"""The controller's calls: the worst stack of any of them is what the caller's stack must leave free."""
COST_FRAMES_HEADER: Final = "pqlf_cost_frames.h"
STAGES: Final = ("frame_checks", "geometry", "policy", "executor", "output_frames")
"""Where a tick's instructions go, in the step's order (``PQLF_STAGE_MARK`` in ``pqlf_controller.c``):
the frames' checks with the sensors' freshness and the failsafe, the goal geometry and arrival, the policy
(table and kernel, arbitration), the executor, the STEERING_CMD and CONTROLLER_STATUS frames."""


def prepare(artifacts: Path, src: Path) -> Path:
    """The step, the exported kernel and the bare-metal files in ``src``; returns ``src``."""
    write_controller_sources(src)
    copy_kernel(artifacts, src)
    for name in _STATIC:
        write_text_atomic(src / name, static_source(name))
    return src


def _link(
    src: Path,
    work: Path,
    cpu: str,
    main: str,
    main_flags: Sequence[str] = (),
    script: str | None = None,
    step_flags: Sequence[str] = (),
) -> tuple[Path, list[Path]]:
    work.mkdir(parents=True, exist_ok=True)
    objects = [arm_compile(src, work, cpu, name, (*SIZE_FLAGS, *(step_flags if name == KERNEL_UNIT else ())))
               for name in _UNITS]  # fmt: skip
    objects.append(arm_compile(src, work, cpu, main, (*SIZE_FLAGS, *main_flags)))
    elf = work / f"{Path(main).stem}.elf"
    return (arm_link(src, objects, elf, cpu) if script is None else arm_link(src, objects, elf, cpu, script)), objects


def image_sizes(src: Path, work: Path, cpu: str) -> dict[str, Any]:
    """Flash, RAM and worst stack of the whole controller image for ``cpu`` (see the module docstring)."""
    elf, objects = _link(src, work, cpu, "pqlf_controller_size.c")
    ours = set().union(*(defined_symbols(obj) for obj in objects))
    helpers = linked_helpers(elf, ours)
    graph = CallGraph()
    for obj in objects:
        graph.read(obj.with_suffix(".ci"))
    external = library_stack_bound(elf, ours)
    linked = set(defined_symbols(elf)) | set(external)
    # An edge to a name the linked image does not define was expanded inline (e.g. division on the M4).
    external |= {c: 0 for callees in graph.edges.values() for c in callees if c not in linked and c not in graph.frames}
    stack = {name: graph.worst(name, external) for name in ENTRY_POINTS}
    image = section_sizes(elf)
    state = defined_symbols(elf)["controller"][1]
    controller = [section_sizes(obj) for obj in objects if obj.stem in _CONTROLLER_UNITS]
    statics = sum(sizes["data"] + sizes["bss"] for sizes in controller)
    return {
        "cpu": cpu,
        "image": image,
        "libgcc_helpers": helpers,
        "flash_bytes": image["text"] + image["rodata"] + image["data"],
        "state_bytes": state,
        "stack_bytes": stack,
        "worst_stack_bytes": max(stack.values()),
        "ram_bytes": statics + state + max(stack.values()),
        "image_ram_bytes": image["data"] + image["bss"] + graph.worst("reset_handler", external),
        "float_symbols": float_symbols(elf),
    }


_PUSH: Final = re.compile(r"\bpush(?:\.w)?\s+\{([^}]*)\}")
_SUB_SP: Final = re.compile(r"\bsub(?:\.w)?\s+sp,\s*(?:sp,\s*)?#(\d+)")
_PRE_DECREMENT: Final = re.compile(r"\bstr\w*\s+[^\[]*\[sp,\s*#-(\d+)\]!")


def library_stack_bound(elf: Path, ours: set[str]) -> dict[str, int]:
    """Every library function of ``elf`` → the sum of all library functions' stack (pushes, ``sub sp``,
    pre-decrement stores): a bound for any chain of them, whatever calls whatever (libgcc's 64-bit
    division helpers have no symbol size and save registers with ``strd ..., [sp, #-16]!``)."""
    listing = run([tool("arm-none-eabi-objdump"), "-d", "--no-show-raw-insn", str(elf)])
    total, name = 0, ""
    for line in listing.splitlines():
        label = re.match(r"[0-9a-f]+ <([^>]+)>:$", line)
        if label:
            name = label.group(1)
        elif name and name not in ours:
            push = _PUSH.search(line)
            total += 4 * sum(register_count(r.strip()) for r in push.group(1).split(",")) if push else 0
            total += sum(int(m.group(1)) for m in (_SUB_SP.search(line), _PRE_DECREMENT.search(line)) if m)
    names = {*defined_symbols(elf), *re.findall(r"<([^>+]+)>:", listing)} - ours
    return dict.fromkeys(names, total)


# --- instructions per step --------------------------------------------------------------------------


def cost_ticks() -> tuple[list[list[Frame]], dict[str, tuple[int, Mode]]]:
    """The recorded ticks and, per kind of tick, the index measured (each phase's last) and its mode."""
    encoder = CanSensorEncoder()
    pose = PositionFix(0.0, 0.0), HeadingReading(0.0)
    ticks: list[list[Frame]] = []
    measured: dict[str, tuple[int, Mode]] = {}
    for name, count, ranges, mode in PHASES:
        for _ in range(count):
            ticks.append([Frame(i, d) for i, d in encoder.encode(SensorBatch(ranges, *pose))])
        measured[name] = (len(ticks) - 1, mode)
    ticks += [[] for _ in range(SILENT_TICKS)]
    measured["stop"] = (len(ticks) - 1, Mode.STOP)
    return ticks, measured


def cost_frames_header(ticks: Sequence[Sequence[Frame]]) -> str:
    """``pqlf_cost_frames.h``: every tick's frames in one array and where each tick starts."""
    frames = [frame for tick in ticks for frame in tick]
    starts = [0]
    for tick in ticks:
        starts.append(starts[-1] + len(tick))
    rows = [
        f"    {{0x{f.arbitration_id:X}u, {f.flags}u, {len(f.data)}u, {{{', '.join(map(str, f.data))}}}}},"
        for f in frames
    ]
    return "\n".join(
        [
            "/* pqlf_cost_frames.h - generated by export/controller_cost.py; do not edit. */",
            f"#define PQLF_COST_TICKS {len(ticks)}u",
            f"#define PQLF_COST_FRAMES {max(len(frames), 1)}u",
            f"#define PQLF_COST_GOAL_NORTH_MM {GOAL_MM[0]}",
            f"#define PQLF_COST_GOAL_EAST_MM {GOAL_MM[1]}",
            f"static const pqlf_can_frame pqlf_cost_frames[{max(len(frames), 1)}] = {{",
            *rows,
            "};",
            *c_array("uint32_t", "pqlf_cost_start", starts),
            "",
        ]
    )


def run_cost_image(
    image: Path, timeout: float = 120.0, machine: str = QEMU_MACHINE, icount: str = COST_QEMU_ICOUNT
) -> str:
    """The image's semihosting output on QEMU ``machine`` under ``-icount``; raises :class:`ExportError`
    when it fails."""
    command = [tool("qemu-system-arm"), "-M", machine, "-nographic", "-semihosting", "-icount",
               icount, "-monitor", "none", "-serial", "none", "-kernel", str(image)]  # fmt: skip
    try:
        done = subprocess.run(
            command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            text=True, timeout=timeout, check=False,
        )  # fmt: skip
    except subprocess.TimeoutExpired as error:
        raise ExportError(f"the cost image did not finish within {timeout} s") from error
    if done.returncode != 0:
        raise ExportError(f"the cost image failed ({done.returncode}): {done.stdout[-500:]}")
    return done.stdout


def instructions(
    output: str, measured: dict[str, tuple[int, Mode]], machine: str = QEMU_MACHINE, icount: str = COST_QEMU_ICOUNT
) -> dict[str, Any]:
    """Instructions of each measured tick, kernel and table, from the image's report.

    Raises :class:`ExportError` when the report is incomplete or a tick's mode is not the one meant.
    """
    rows: dict[tuple[int, int, int], tuple[int, int, int]] = {}
    calibration: list[int] = []
    for line in output.splitlines():
        parts = line.split()
        if parts[:1] == ["cal"]:
            calibration = [int(v) for v in parts[1:]]
        elif parts[:1] == ["tick"]:
            kernel, secured, k, count, mode, class_id = (int(v) for v in parts[1:7])
            rows[kernel, secured, k] = (count, mode, class_id)
    if len(calibration) != 3 or len(rows) != 4 * (max(index for index, _ in measured.values()) + 1):
        raise ExportError(f"the cost image's report is incomplete: {output[-300:]}")
    empty, nops, n_nops = calibration
    scale = n_nops / (nops - empty)
    out: dict[str, Any] = {}
    for policy, kernel, secured in (("kernel", 1, 0), ("table", 0, 0), ("secured", 1, 1), ("secured_table", 0, 1)):
        for name, (index, mode) in measured.items():
            count, got_mode, class_id = rows[kernel, secured, index]
            if got_mode != mode:
                raise ExportError(f"the {name} tick (#{index}, {policy}) ran in mode {got_mode}, not {mode.name}")
            out.setdefault(policy, {})[name] = {
                "tick": index,
                "instructions": round((count - empty) * scale),
                "class_id": class_id,
            }
    return {
        "ticks": out["kernel"],
        "ticks_table_policy": out["table"],
        "ticks_secured": out["secured"],
        "ticks_secured_table_policy": out["secured_table"],
        "method": f"SysTick around pqlf_step on QEMU {machine} -icount {icount}, "
        f"scaled by a {n_nops}-nop block ({nops - empty} counts), empty span ({empty}) subtracted",
        "policy": "ticks: the fixed-point kernel decides (use_kernel=1, the firmware's path); "
        "ticks_table_policy: the steering table; CAN, 3 frames in, 2 out; ticks_secured*: the same ticks "
        "as secured CAN FD frames with a key set (3 MACs verified, 2 computed)",
    }


def stage_instructions(output: str, measured: dict[str, tuple[int, Mode]]) -> dict[str, dict[str, dict[str, int]]]:
    """Per policy (``kernel``, ``table``) and measured tick, the instructions of each of :data:`STAGES` from a
    staged image's report (a stage the tick skips: 0), scaled as :func:`instructions` scales the whole step.

    Raises :class:`ExportError` when the report lacks a measured tick's stages."""
    calibration = [int(v) for line in output.splitlines() if line.startswith("cal ") for v in line.split()[1:]]
    rows = {}
    for line in output.splitlines():
        if line.startswith("stage "):
            kernel, k, *counts = (int(v) for v in line.split()[1:])
            rows[kernel, k] = counts
    if len(calibration) != 3:
        raise ExportError(f"the staged cost image's report is incomplete: {output[-300:]}")
    empty, nops, n_nops = calibration
    scale = n_nops / (nops - empty)
    out: dict[str, dict[str, dict[str, int]]] = {}
    for policy, kernel in (("kernel", 1), ("table", 0)):
        for name, (index, _) in measured.items():
            if (kernel, index) not in rows:
                raise ExportError(f"the staged cost image reported no stages of the {name} tick (#{index})")
            counts = rows[kernel, index]
            out.setdefault(policy, {})[name] = {
                stage: max(0, round((count - empty) * scale)) if count >= 0 else 0
                for stage, count in zip(STAGES, counts, strict=True)
            }
    return out


def step_instructions(src: Path, work: Path, cpu: str = "cortex-m4") -> dict[str, Any]:
    """Instructions per step on the emulated Cortex-M4 (mps2-an386) or Cortex-M0 (microbit, its own memory
    map and a finer ``-icount``) for a clear, a blocked and a STOP tick; each tick's split into
    :data:`STAGES` from a second build with the stage marks (``stages``; they cost a few instructions each,
    so the stages add up to a little more than the unmarked step's ``instructions``)."""
    ticks, measured = cost_ticks()
    write_text_atomic(src / COST_FRAMES_HEADER, cost_frames_header(ticks))
    machine, icount, script = QEMU_MACHINE, COST_QEMU_ICOUNT, None
    flags: tuple[str, ...] = ()
    if cpu != "cortex-m4":
        machine, icount, script = PIL_MACHINES[cpu], M0_COST_QEMU_ICOUNT, PIL_LINKER_SCRIPTS[cpu]
        flags = (f"-DPQLF_COST_NOPS={M0_COST_NOPS}",)
    elf, _ = _link(src, work, cpu, "pqlf_controller_cost.c", flags, script)
    result = instructions(run_cost_image(elf, machine=machine, icount=icount), measured, machine, icount)
    marks = ("-include", str(src / "pqlf_stage_marks.h"))
    staged, _ = _link(
        src, work / "staged", cpu, "pqlf_controller_cost.c", (*flags, "-DPQLF_COST_STAGES"), script, marks
    )
    stages = stage_instructions(run_cost_image(staged, machine=machine, icount=icount), measured)
    for policy, key in (("kernel", "ticks"), ("table", "ticks_table_policy")):
        for name, entry in result[key].items():
            entry["stages"] = stages[policy][name]
    result["stages"] = (
        "instructions per stage, from a build with PQLF_STAGE_MARK (SysTick at each stage's end): " + ", ".join(STAGES)
    )
    return result


# --- what make firmware also compiles ----------------------------------------------------------------


def compile_example(src: Path, work: Path) -> list[str]:
    """``pqlf_controller_example.c`` (the README's) compiled for every CPU; returns the objects' names."""
    built = []
    for cpu in CPUS:
        folder = work / f"example-{cpu}"
        folder.mkdir(parents=True, exist_ok=True)
        built.append(str(arm_compile(src, folder, cpu, EXAMPLE).relative_to(work)))
    return built


def compile_cantools_c(dbc: Path, work: Path) -> Path:
    """cantools' ``generate_c_source`` of ``dbc`` built with the strict host flags (a shared library); returns it."""
    work.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, "-m", "cantools", "generate_c_source", str(dbc), "-o", str(work)]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise ExportError(f"cantools generate_c_source failed: {done.stderr.strip()[-500:]}")
    source = work / f"{dbc.stem}.c"
    return compile_host([source], work / f"lib{dbc.stem}_dbc.so", shared=True)


def targets(figures: dict[str, Any]) -> dict[str, Any]:
    """The size and cost targets, each with its figure and whether it is met."""
    out: dict[str, Any] = {}
    for cpu, budget in BUDGETS.items():
        for key, limit in budget.items():
            value = figures["cortex"][cpu][key]
            out[f"{cpu} {key} <= {limit}"] = {"value": value, "met": value <= limit}
    blocked = figures["instructions"]["ticks"]["blocked"]["instructions"]
    out[f"cortex-m4 blocked tick <= {BLOCKED_TICK_BUDGET} instructions"] = {
        "value": blocked,
        "met": blocked <= BLOCKED_TICK_BUDGET,
    }
    secured = figures["instructions"]["ticks_secured"]["blocked"]["instructions"]
    out[f"cortex-m4 secured blocked tick <= {SECURED_BLOCKED_TICK_BUDGET} instructions"] = {
        "value": secured,
        "met": secured <= SECURED_BLOCKED_TICK_BUDGET,
    }
    return out


def controller_figures(artifacts: Path, work: Path) -> dict[str, Any]:
    """Sizes per CPU and instructions per step of the whole controller with the kernel exported to ``artifacts``.

    Only for a model the C step calls (the perceptron's three ranges, the PQLF Q-network's five inputs);
    another gets ``skipped``.
    """
    model = FixedPointModel.load(artifacts)
    if not runs_in_step(model):
        return {"skipped": f"the C step calls the perceptron or the PQLF Q-network; this model has inputs "
                f"{list(model.input_names)}"}  # fmt: skip
    src = prepare(artifacts, work / "src")
    figures: dict[str, Any] = {"cortex": {cpu: image_sizes(src, work / cpu, cpu) for cpu in CPUS}}
    figures["instructions"] = step_instructions(src, work / "cost")
    figures["instructions_cortex_m0"] = step_instructions(src, work / "cost-m0", "cortex-m0")
    figures["targets"] = targets(figures)
    return figures


def main(argv: list[str] | None = None) -> int:
    """``python -m export.controller_cost --model DIR``: instructions per step on the M4 and the M0, as JSON."""
    import argparse
    import json
    import tempfile

    parser = argparse.ArgumentParser(prog="python -m export.controller_cost", description=main.__doc__)
    parser.add_argument("--model", type=Path, default=Path("build/artifacts"), help="export folder (build/artifacts)")
    parser.add_argument("--cpu", choices=CPUS, action="append", help="the CPUs (default: both)")
    args = parser.parse_args(argv)
    try:
        with tempfile.TemporaryDirectory(prefix="pqlf-cost-") as folder:
            src = prepare(args.model, Path(folder) / "src")
            result = {cpu: step_instructions(src, Path(folder) / cpu, cpu) for cpu in args.cpu or CPUS}
    except (ExportError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
