"""The Cortex-M toolchain, in one place: flags, compile and link, and what is measured in the objects.

``arm-none-eabi-gcc -mthumb -O2`` (-O2 rather than -Os: the step must fit an instruction budget per
tick) for each of :data:`CPUS`, linked with ``export/c/harness/mps2.ld`` (QEMU's ``mps2-an386``, also
used for the size images); section sizes, defined symbols, linked libgcc helpers, soft-float symbols
and the static call graph of ``-fcallgraph-info=su`` with each frame's stack. Used by the kernel's
build (``export.build``), the whole controller's figures (``export.controller_cost``) and the PIL
image (``export.controller_sil``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

from controller.errors import ExportError
from export.host_c import run, tool

CPUS: Final = ("cortex-m4", "cortex-m0")
ARM_CFLAGS: Final = (
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-mthumb",
    "-O2",
    "-ffreestanding",
    "-ffunction-sections",
    "-fdata-sections",
    "-fno-tree-loop-distribute-patterns",
    "-fstack-usage",
    "-fcallgraph-info=su",
)
ARM_LDFLAGS: Final = ("-nostdlib", "-Wl,--gc-sections", "-Wl,--build-id=none")
LINKER_SCRIPT: Final = "mps2.ld"
QEMU_MACHINE: Final = "mps2-an386"
"""QEMU's Cortex-M4 board the test, cost and PIL images run on."""
PIL_MACHINES: Final = {"cortex-m4": QEMU_MACHINE, "cortex-m0": "microbit"}
"""QEMU's board per CPU for the PIL images: the M0's is the nRF51822 of the BBC micro:bit."""
PIL_LINKER_SCRIPTS: Final = {"cortex-m4": LINKER_SCRIPT, "cortex-m0": "nrf51.ld"}
PIL_UART_DRIVERS: Final = {"cortex-m4": "pil_uart_cmsdk.c", "cortex-m0": "pil_uart_nrf51.c"}
"""Per CPU, the memory map and the UART driver of its PIL board (``export/c/harness/``)."""
FLOAT_SYMBOL: Final = re.compile(
    r"^(__aeabi_[fd]\w*|__(add|sub|mul|div|neg|cmp|eq|ne|lt|le|gt|ge|un|extend|trunc)[sdt]f\d\w*"
    r"|__(fix|fixuns|float|floatun)\w*[sdt]f\w*|__aeabi_[il]2[fd]|__aeabi_ui2[fd]|__aeabi_ul2[fd]|"
    r"__aeabi_[fd]2\w+)$"
)
"""Soft-float helper names of libgcc (ARM EABI and generic): none may appear in the M0 image."""


def toolchain_version() -> str:
    """First line of ``arm-none-eabi-gcc --version``."""
    return run([tool("arm-none-eabi-gcc"), "--version"]).splitlines()[0]


def arm_compile(src: Path, out: Path, cpu: str, name: str, extra: Sequence[str] = ()) -> Path:
    obj = out / f"{Path(name).stem}.o"
    run(
        [
            tool("arm-none-eabi-gcc"),
            *ARM_CFLAGS,
            f"-mcpu={cpu}",
            *extra,
            "-c",
            str(src / name),
            "-o",
            str(obj),
        ]
    )
    return obj


def arm_link(src: Path, objects: Sequence[Path], elf: Path, cpu: str, script: str = LINKER_SCRIPT) -> Path:
    command = [tool("arm-none-eabi-gcc"), "-mthumb", f"-mcpu={cpu}", *ARM_LDFLAGS, "-T", str(src / script)]
    run([*command, "-o", str(elf), *map(str, objects), "-lgcc"])
    return elf


def section_sizes(binary: Path) -> dict[str, int]:
    """text / rodata / data / bss bytes of an object or image (``arm-none-eabi-size -A``)."""
    sizes = {"text": 0, "rodata": 0, "data": 0, "bss": 0}
    for line in run([tool("arm-none-eabi-size"), "-A", str(binary)]).splitlines():
        parts = line.split()
        if len(parts) < 2 or not parts[1].isdigit():
            continue
        name = parts[0]
        for kind in sizes:
            if name == f".{kind}" or name.startswith(f".{kind}."):
                sizes[kind] += int(parts[1])
        if name.startswith(".ARM.exidx"):
            sizes["rodata"] += int(parts[1])
    return sizes


def defined_symbols(binary: Path) -> dict[str, tuple[int, int]]:
    """Symbols with a size defined in a binary: name → (address, size)."""
    result: dict[str, tuple[int, int]] = {}
    for line in run([tool("arm-none-eabi-nm"), "-S", "--defined-only", str(binary)]).splitlines():
        parts = line.split()
        if len(parts) == 4:
            result[parts[3]] = (int(parts[0], 16), int(parts[1], 16))
    return result


def linked_helpers(elf: Path, ours: set[str]) -> dict[str, int]:
    """Library functions in a linked image (not defined by our objects): first alias name → size."""
    by_address: dict[int, tuple[str, int]] = {}
    for name, (address, size) in sorted(defined_symbols(elf).items()):
        if name in ours or size == 0 or "$" in name:
            continue
        if address not in by_address or name.startswith("__aeabi"):
            by_address[address] = (name, size)
    return dict(sorted(by_address.values()))


def float_symbols(binary: Path) -> list[str]:
    """Soft-float helpers referenced or defined in ``binary`` (``arm-none-eabi-nm``)."""
    names = [line.split()[-1] for line in run([tool("arm-none-eabi-nm"), str(binary)]).splitlines() if line.strip()]
    return sorted(name for name in names if FLOAT_SYMBOL.match(name))


@dataclass
class CallGraph:
    """Static frame sizes and call edges from ``-fcallgraph-info=su``."""

    frames: dict[str, int] = field(default_factory=dict)
    dynamic: set[str] = field(default_factory=set)
    edges: dict[str, set[str]] = field(default_factory=dict)

    def read(self, ci_file: Path) -> None:
        text = ci_file.read_text(encoding="utf-8")
        for title, label in re.findall(r'node: \{ title: "([^"]+)" label: "([^"]*)"', text):
            match = re.search(r"(\d+) bytes \(([a-z, ]+)\)", label)
            if match:
                self.frames[title] = int(match.group(1))
                if "dynamic" in match.group(2) and "bounded" not in match.group(2):
                    self.dynamic.add(title)
        for source, target in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', text):
            self.edges.setdefault(source, set()).add(target)

    def worst(self, root: str, external: dict[str, int], seen: tuple[str, ...] = ()) -> int:
        """Deepest stack below and including ``root``; raises :class:`ExportError` on recursion."""
        if root in seen:
            raise ExportError(f"recursion through {root}: stack not bounded")
        if root in self.dynamic:
            raise ExportError(f"{root} has an unbounded dynamic stack")
        if root in self.frames:
            frame = self.frames[root]
        elif root in external:
            frame = external[root]
        else:
            raise ExportError(f"no stack figure for {root}")
        callees = self.edges.get(root, set())
        return frame + max((self.worst(c, external, (*seen, root)) for c in sorted(callees)), default=0)


def helper_stack(elf: Path, names: Sequence[str]) -> dict[str, int]:
    """Upper bound of each libgcc helper's stack: every push and ``sub sp, #n`` in its code."""
    listing = run([tool("arm-none-eabi-objdump"), "-d", "--no-show-raw-insn", str(elf)])
    result = {}
    for name in names:
        body = re.search(rf"<{re.escape(name)}>:\n(.*?)(?:\n\n|\n[0-9a-f]+ <|\Z)", listing, re.S)
        if body is None:
            raise ExportError(f"helper {name} not found in {elf.name}")
        total = 0
        for line in body.group(1).splitlines():
            push = re.search(r"\bpush(?:\.w)?\s+\{([^}]*)\}", line)
            if push:
                regs = [r.strip() for r in push.group(1).split(",")]
                total += 4 * sum(register_count(r) for r in regs)
            sub = re.search(r"\bsub(?:\.w)?\s+sp,\s*(?:sp,\s*)?#(\d+)", line)
            if sub:
                total += int(sub.group(1))
        result[name] = total
    return result


def register_count(spec: str) -> int:
    if "-" in spec:
        first, last = (int(r.strip().lstrip("r")) for r in spec.split("-"))
        return last - first + 1
    return 1
