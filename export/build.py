"""Compile the exported kernel: host runner, Cortex-M4/M0 builds with sizes, and the QEMU test image.

``python -m export.build --artifacts build/artifacts --out build/firmware`` (``make firmware``)
builds from the exported sources in ARTIFACTS and checks them against the Python integer
reference (``controller.fixed_point``): the host runner, the same runner under
``-fsanitize=undefined,address``, and the Cortex-M4 image under ``qemu-system-arm -M mps2-an386``.
The firmware's AES-CMAC (``export.cmac_build``) is checked the same three ways against FIPS-197, RFC 4493
and the Python model, and measured.

Sizes per CPU (the toolchain is ``export.arm``'s):
- ``flash_bytes`` = text + rodata of ``pqlf_infer.o`` (kernel + model tables) + the libgcc
  helpers it pulls in (measured in a minimal linked image);
- ``ram_bytes`` = data + bss of ``pqlf_infer.o`` + the worst-case stack of the deepest entry point,
  from ``-fstack-usage``/``-fcallgraph-info`` (libgcc helpers: every push and ``sub sp`` counted).
"""

from __future__ import annotations

import argparse
import itertools
import random
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from controller.cli_args import HelpFormatter
from controller.codecs.can_codec import DBC_PATH
from controller.errors import ExportError
from controller.files import write_json_atomic, write_text_atomic
from controller.fixed_point import FixedPointModel
from export.arm import (
    CPUS,
    QEMU_MACHINE,
    CallGraph,
    arm_compile,
    arm_link,
    defined_symbols,
    float_symbols,
    helper_stack,
    linked_helpers,
    section_sizes,
    toolchain_version,
)
from export.c_codegen import (
    KERNEL_HEADER,
    KERNEL_SOURCE,
    MODEL_HEADER,
    VECTORS_HEADER,
    static_source,
    vectors_header,
)
from export.cmac_build import cmac_figures
from export.cmac_build import prepare as prepare_cmac
from export.cmac_build import verify_all as verify_cmac
from export.controller_cost import compile_cantools_c, compile_example, controller_figures
from export.domain_check import ALLOW_FLAG, check_host
from export.host_c import compile_host, run, tool

BOUNDARY_CM: Final = (0, 19, 20, 21, 99, 100, 400, 65535)
"""Ranges around the 20 cm edge, the trained range's end, and what a sonar can send but training never saw."""
EDGE_RANDOM_VECTORS: Final = 2000
_INT32_MIN: Final = -(2**31)
_INT32_MAX: Final = 2**31 - 1
STATIC_SOURCES: Final = (
    "host_runner.c",
    "classify_dispatch.h",
    "startup.c",
    "semihost.h",
    "qemu_main.c",
    "size_main.c",
    "mps2.ld",
)
EXPORTED_SOURCES: Final = (MODEL_HEADER, KERNEL_HEADER, KERNEL_SOURCE)
QEMU_TIMEOUT_S: Final = 120.0


def prepare_sources(artifacts: Path, src: Path) -> Path:
    """Copy the exported kernel and the static C files into ``src``; returns ``src``."""
    src.mkdir(parents=True, exist_ok=True)
    for name in EXPORTED_SOURCES:
        if not (artifacts / name).is_file():
            raise ExportError(f"{artifacts / name} is missing: run `python -m export` first")
        shutil.copyfile(artifacts / name, src / name)
    for name in STATIC_SOURCES:
        write_text_atomic(src / name, static_source(name))
    return src


# --- host -------------------------------------------------------------------------------------------


def build_host_runner(src: Path, out: Path, sanitize: bool = False) -> Path:
    """The stdin/stdout test-vector runner (``-std=c99 -Wall -Wextra -Werror``)."""
    target = out / ("host_runner_sanitized" if sanitize else "host_runner")
    return compile_host([src / "host_runner.c", src / KERNEL_SOURCE], target, sanitize=sanitize)


def vectors_text(vectors: Sequence[Sequence[int]]) -> str:
    return "".join(" ".join(str(v) for v in vector) + "\n" for vector in vectors)


def run_host(runner: Path, vectors: Sequence[Sequence[int]], raw: bool = False) -> list[list[int]]:
    """Each vector's output line as integers: ``[id]``, or ``[id, out0, …]`` with ``raw``."""
    env_free = [str(runner), *(["--raw"] if raw else [])]
    out = run(env_free, stdin=vectors_text(vectors), timeout=300.0)
    rows = [[int(v) for v in line.split()] for line in out.splitlines()]
    if len(rows) != len(vectors):
        raise ExportError(f"host runner printed {len(rows)} lines for {len(vectors)} vectors")
    return rows


# --- Cortex-M ---------------------------------------------------------------------------------------


ENTRY_POINTS: Final = ("pqlf_classify_cm", "pqlf_classify_goal", "pqlf_predict", "pqlf_infer")


def build_cortex(src: Path, out: Path, cpu: str) -> dict[str, Any]:
    """Cross-compile the kernel for ``cpu``, link the minimal size image, and measure it."""
    work = out / cpu
    work.mkdir(parents=True, exist_ok=True)
    kernel = arm_compile(src, work, cpu, KERNEL_SOURCE)
    startup = arm_compile(src, work, cpu, "startup.c")
    size_main = arm_compile(src, work, cpu, "size_main.c")
    elf = arm_link(src, [startup, kernel, size_main], work / "pqlf_size.elf", cpu)
    ours = set(defined_symbols(kernel)) | set(defined_symbols(startup)) | set(defined_symbols(size_main))
    helpers = linked_helpers(elf, ours)
    graph = CallGraph()
    graph.read(work / "pqlf_infer.ci")
    external = helper_stack(elf, sorted(helpers))
    entries = [name for name in ENTRY_POINTS if name in graph.frames]
    stack = {name: graph.worst(name, external) for name in entries}
    obj = section_sizes(kernel)
    flash = obj["text"] + obj["rodata"] + sum(helpers.values())
    worst_stack = max(stack.values())
    return {
        "cpu": cpu,
        "object": str(kernel.relative_to(out)),
        "kernel_text_bytes": obj["text"],
        "kernel_rodata_bytes": obj["rodata"],
        "kernel_data_bytes": obj["data"],
        "kernel_bss_bytes": obj["bss"],
        "libgcc_helpers": helpers,
        "stack_bytes": stack,
        "worst_stack_bytes": worst_stack,
        "flash_bytes": flash,
        "ram_bytes": obj["data"] + obj["bss"] + worst_stack,
        "size_image": section_sizes(elf),
        "float_symbols": sorted(set(float_symbols(elf)) | set(float_symbols(kernel))),
    }


def build_qemu_image(src: Path, out: Path, vectors_h: str, cpu: str = "cortex-m4") -> Path:
    """The bare-metal test image with the given ``pqlf_vectors.h``."""
    work = out / f"qemu-{cpu}"
    work.mkdir(parents=True, exist_ok=True)
    write_text_atomic(src / VECTORS_HEADER, vectors_h)
    objects = [arm_compile(src, work, cpu, name, ("-g",)) for name in ("startup.c", KERNEL_SOURCE, "qemu_main.c")]
    return arm_link(src, objects, out / f"pqlf_qemu_{cpu.replace('-', '_')}.elf", cpu)


@dataclass(frozen=True)
class QemuResult:
    returncode: int
    ids: list[int]
    raw: list[list[int]]
    mismatches: int | None
    passed: bool
    output: str


def run_qemu(image: Path, timeout: float = QEMU_TIMEOUT_S) -> QemuResult:
    """Run the image on ``qemu-system-arm -M mps2-an386 -semihosting``; parse its report."""
    command = [
        tool("qemu-system-arm"),
        "-M",
        QEMU_MACHINE,
        "-nographic",
        "-semihosting",
        "-kernel",
        str(image),
    ]
    try:
        done = subprocess.run(
            [*command, "-monitor", "none", "-serial", "none"],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,  # the semihosting console writes to QEMU's stderr
            text=True,
            timeout=timeout,
            check=False,
            stdin=subprocess.DEVNULL,
        )
    except subprocess.TimeoutExpired as error:
        raise ExportError(f"QEMU did not finish within {timeout} s (no SYS_EXIT?)") from error
    ids: list[int] = []
    raw: list[list[int]] = []
    mismatches = None
    output = done.stdout
    for line in output.splitlines():
        if line.startswith("ids "):
            ids += [int(v) for v in line.split()[1:]]
        elif line.startswith("raw "):
            raw.append([int(v) for v in line.split()[2:]])
        elif line.startswith("mismatches "):
            mismatches = int(line.split()[1])
    passed = done.returncode == 0 and mismatches == 0 and "PASS" in output.splitlines()
    return QemuResult(done.returncode, ids, raw, mismatches, passed, output)


# --- vectors and verification -------------------------------------------------------------------------


def boundary_vectors(n_inputs: int = 3) -> list[list[int]]:
    """Every combination of :data:`BOUNDARY_CM` over ``n_inputs`` inputs (8**3 = 512 for the perceptron)."""
    return [list(v) for v in itertools.product(BOUNDARY_CM, repeat=n_inputs)]


def clamp_edge_vectors(model: FixedPointModel, n_random: int = EDGE_RANDOM_VECTORS, seed: int = 0) -> list[list[int]]:
    """Vectors for a model of more than four inputs (the Q-network: 5**5 + 17 + 2000 = 5142).

    Every combination of each input's clamp edges ``{low-1, low, mid, high, high+1}``; each input
    alone at INT32_MIN, INT32_MAX and 65535 (uint16's end) with the others mid-range; all inputs at
    either int32 extreme; then a seeded uniform sample reaching 10 % beyond the box.
    """
    box = list(zip(model.input_low, model.input_high, strict=True))
    edges = [(lo - 1, lo, (lo + hi) // 2, hi, hi + 1) for lo, hi in box]
    vectors = [list(v) for v in itertools.product(*edges)]
    middle = [(lo + hi) // 2 for lo, hi in box]
    for index in range(len(box)):
        for extreme in (_INT32_MIN, _INT32_MAX, 65535):
            vectors.append([extreme if i == index else m for i, m in enumerate(middle)])
    vectors += [[_INT32_MIN] * len(box), [_INT32_MAX] * len(box)]
    rng = random.Random(seed)
    margin = [max(1, (hi - lo) // 10) for lo, hi in box]
    for _ in range(n_random):
        vectors.append([rng.randint(lo - m, hi + m) for (lo, hi), m in zip(box, margin, strict=True)])
    return vectors


def check_vectors(model: FixedPointModel) -> list[list[int]]:
    """The vectors every build is checked on: :func:`boundary_vectors` up to four inputs, else the clamp edges."""
    return boundary_vectors(model.n_inputs) if model.n_inputs <= 4 else clamp_edge_vectors(model)


def reference_vectors_header(model: FixedPointModel, vectors: Sequence[Sequence[int]], n_raw: int = 16) -> str:
    """``pqlf_vectors.h`` with the Python reference's ids and the raw outputs of the first ``n_raw``."""
    expected = [model.predict(v) for v in vectors]
    raw = [model.infer(v) for v in vectors[:n_raw]]
    return vectors_header(vectors, expected, raw)


def build_all(
    artifacts: Path,
    out: Path,
    vectors: Sequence[Sequence[int]],
    verify: bool = True,
    allow_domain_disagreement: bool = False,
) -> dict[str, Any]:
    """Everything ``make firmware`` builds; with ``verify`` also runs and compares it (raises on mismatch).

    Verifying includes the host kernel on the whole finite input domain (``export.domain_check``).
    """
    model = FixedPointModel.load(artifacts)
    src = prepare_sources(artifacts, out / "src")
    summary: dict[str, Any] = {"toolchain": toolchain_version(), "n_vectors": len(vectors)}
    runner = build_host_runner(src, out)
    sanitized = build_host_runner(src, out, sanitize=True)
    summary["cortex"] = {cpu: build_cortex(src, out, cpu) for cpu in CPUS}
    image = build_qemu_image(src, out, reference_vectors_header(model, vectors))
    summary["qemu_image"] = image.name
    summary["controller"] = whole_controller(artifacts, out / "controller")
    summary["cmac"] = cmac_figures(out / "cmac")
    if verify:
        summary["cmac"]["verify"] = verify_cmac(prepare_cmac(out / "cmac" / "src"), out / "cmac")
        expected = [model.predict(v) for v in vectors]
        host = [row[0] for row in run_host(runner, vectors)]
        boundary = check_vectors(model)
        san = [row[0] for row in run_host(sanitized, boundary)]
        qemu = run_qemu(image)
        summary["verify"] = {
            "host_identical": host == expected,
            "sanitized_identical": san == [model.predict(v) for v in boundary],
            "qemu_identical": qemu.ids == expected and qemu.passed,
            "qemu_returncode": qemu.returncode,
        }
        if not all(v for k, v in summary["verify"].items() if k.endswith("identical")):
            raise ExportError(f"firmware disagrees with the Python reference: {summary['verify']}")
        summary["verify"]["domain"] = check_host(runner, model, allow_domain_disagreement)
    return summary


def whole_controller(artifacts: Path, work: Path) -> dict[str, Any]:
    """The whole controller's sizes and instructions per step, the README's example built for M0 and M4,
    and cantools' C of the DBC built with the strict host flags (``export.controller_cost``)."""
    figures = controller_figures(artifacts, work)
    if "skipped" in figures:
        return figures
    figures["example_objects"] = compile_example(work / "src", work)
    figures["cantools_c"] = str(compile_cantools_c(DBC_PATH, work / "cantools").relative_to(work))
    return figures


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m export.build",
        description="Build the host runner, Cortex-M4/M0 objects and the QEMU test image from exported\n"
        "artefacts, and check them against the Python integer reference.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--artifacts", type=Path, required=True, help="folder written by `python -m export`")
    parser.add_argument("--out", type=Path, required=True, help="build folder (e.g. build/firmware)")
    parser.add_argument(
        "--dataset",
        type=Path,
        help="dataset.csv (whole-number inputs) whose rows are added to the test vectors; without it the "
        "boundary set (up to four inputs) or the clamp-edge set (the Q-network) is used alone",
    )
    parser.add_argument("--no-verify", action="store_true", help="build only; do not run host runner and QEMU")
    parser.add_argument(
        ALLOW_FLAG,
        action="store_true",
        help="do not fail when the C classifier disagrees with the table on its finite input domain",
    )
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    from export.dataset_file import read_dataset_csv

    args = parse_args(argv)
    try:
        model = FixedPointModel.load(args.artifacts)
        vectors = check_vectors(model)
        if args.dataset is not None:
            data = read_dataset_csv(args.dataset, list(model.input_names))
            vectors += [[int(v) for v in row] for row in data.x_all.tolist()]
        summary = build_all(args.artifacts, args.out, vectors, not args.no_verify, args.allow_domain_disagreement)
    except ExportError as error:
        print(f"export.build: {error}", file=sys.stderr)
        return 1
    write_json_atomic(args.out / "firmware.json", summary)
    for cpu, sizes in summary["cortex"].items():
        print(
            f"{cpu}: flash {sizes['flash_bytes']} B (kernel+model+libgcc), RAM {sizes['ram_bytes']} B "
            f"(stack {sizes['worst_stack_bytes']} B), float symbols: {sizes['float_symbols'] or 'none'}"
        )
    _print_controller(summary["controller"])
    _print_cmac(summary["cmac"])
    if "verify" in summary:
        print(f"{summary['n_vectors']} vectors: host, sanitized host and QEMU {QEMU_MACHINE} agree with the reference")
        domain = summary["verify"]["domain"]
        if domain["applies"]:
            print(
                f"whole input domain, {domain['n_points']:,} points: host C identical to the reference, "
                f"{100 * domain['agreement']:.3f} % agreement with the table ({domain['disagreements']} wrong)"
            )
    print(f"firmware in {args.out}/ (summary: firmware.json)")
    return 0


def _print_controller(figures: dict[str, Any]) -> None:
    if "skipped" in figures:
        print(f"whole controller: not built ({figures['skipped']})")
        return
    for cpu, sizes in figures["cortex"].items():
        print(
            f"whole controller, {cpu}: flash {sizes['flash_bytes']} B, RAM {sizes['ram_bytes']} B "
            f"(state {sizes['state_bytes']} B + stack {sizes['worst_stack_bytes']} B)"
        )
    for cpu, key in (("cortex-m4", "instructions"), ("cortex-m0", "instructions_cortex_m0")):
        ticks = figures[key]["ticks"]
        print(f"{cpu} instructions per step: " + ", ".join(f"{k} {v['instructions']}" for k, v in ticks.items()))
    missed = [name for name, target in figures["targets"].items() if not target["met"]]
    print(f"size and cost targets: {'all met' if not missed else 'missed: ' + ', '.join(missed)}")


def _print_cmac(figures: dict[str, Any]) -> None:
    for cpu, sizes in figures["cortex"].items():
        stack = sizes["worst_stack_bytes"]
        print(f"AES-CMAC, {cpu}: flash {sizes['flash_bytes']} B, RAM {sizes['ram_bytes']} B + stack {stack} B")
    ops = figures["instructions"]
    print(f"cortex-m4 instructions: AES-CMAC of 16 bytes {ops['cmac_16']}, of 64 bytes {ops['cmac_64']}, "
          f"key set-up {ops['cmac_init']}")  # fmt: skip
    if "verify" in figures:
        print(f"AES-CMAC: FIPS-197 C.1, RFC 4493 and random vectors agree on {', '.join(figures['verify'])}")


if __name__ == "__main__":
    raise SystemExit(main())
