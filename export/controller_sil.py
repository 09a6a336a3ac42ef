"""Build the C controller step for the host (software in the loop): a shared library for ctypes.

:func:`build_library` writes the step's sources (``export.controller_codegen``) and compiles them
with the project's strict host flags (``export.host_c``), optionally under ASan/UBSan or with the
fixed-point kernel of an export folder; ``controller.firmware`` loads it.

``python -m export.controller_sil --out build/firmware/sil [--kernel build/artifacts]`` (``make sil-lib``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Final

from controller.errors import ExportError
from controller.files import write_text_atomic
from controller.firmware import DEFAULT_LIBRARY
from export.arm import PIL_LINKER_SCRIPTS, PIL_MACHINES, PIL_UART_DRIVERS, arm_compile, arm_link
from export.c_codegen import static_source
from export.controller_codegen import EXAMPLE, PIL_MAIN, copy_kernel, write_controller_sources
from export.host_c import compile_host

LIBRARY: Final = "libpqlf_controller.so"
DEFAULT_OUT: Final = DEFAULT_LIBRARY.parent


def build_library(out: Path, *, sanitize: bool = False, kernel_artifacts: Path | None = None) -> Path:
    """The step's sources into ``out`` and ``out/libpqlf_controller.so`` built from them.

    With ``kernel_artifacts`` (an export folder) the exported fixed-point kernel is linked in
    (``PQLF_CONTROLLER_KERNEL``). Raises :class:`~controller.errors.ExportError` when gcc fails.
    """
    sources = write_controller_sources(out)
    c_files = [path for path in sources if path.suffix == ".c" and path.name not in (EXAMPLE, PIL_MAIN)]
    if kernel_artifacts is not None:
        c_files = [*(path for path in c_files if path.name != "pqlf_controller.c"), *copy_kernel(kernel_artifacts, out)]
    return compile_host(c_files, out / LIBRARY, include=[out], sanitize=sanitize, shared=True)


PIL_CPU: Final = "cortex-m4"
_PIL_UNITS: Final = (
    "startup.c",
    "pqlf_mem.c",
    "pqlf_dbc.c",
    "pqlf_cmac.c",
    "pqlf_controller.c",
    "pqlf_controller_serial.c",
    PIL_MAIN,
)


PIL_LINKS: Final = ("uart", "semihosting")
"""The PIL image's byte link: the board's UART0 (lockstep with the bench) or semihosting files (batches)."""


def build_pil_image(out: Path, kernel_artifacts: Path | None = None, cpu: str = PIL_CPU, link: str = "uart") -> Path:
    """The bare-metal image that runs the step over UART0 of ``cpu``'s QEMU board
    (``export.arm.PIL_MACHINES``: Cortex-M4 on mps2-an386, Cortex-M0 on microbit), or with ``link =
    "semihosting"`` on batches of recorded ticks in files (``pil_link_semihost.c``).

    With ``kernel_artifacts`` (an export folder) the exported fixed-point kernel is linked in, as for
    :func:`build_library`. Raises :class:`~controller.errors.ExportError` when the ARM toolchain is
    missing or fails, or ``cpu`` has no PIL board.
    """
    if cpu not in PIL_MACHINES:
        raise ExportError(f"no PIL board for {cpu}: one of {', '.join(PIL_MACHINES)}")
    if link not in PIL_LINKS:
        raise ExportError(f"no PIL link {link!r}: one of {', '.join(PIL_LINKS)}")
    write_controller_sources(out)
    script = PIL_LINKER_SCRIPTS[cpu]
    driver = PIL_UART_DRIVERS[cpu] if link == "uart" else "pil_link_semihost.c"
    # No C library: pqlf_mem.c has memcpy/memset.
    for name in ("startup.c", "semihost.h", "pqlf_mem.c", "pil_uart.h", script, driver):
        write_text_atomic(out / name, static_source(name))
    units = [*_PIL_UNITS, driver]
    if kernel_artifacts is not None:
        kernel_units = [path.name for path in copy_kernel(kernel_artifacts, out)]
        units = [*(name for name in units if name != "pqlf_controller.c"), *kernel_units]
    objects = [arm_compile(out, out, cpu, name) for name in units]
    return arm_link(out, objects, out / f"pqlf_controller_pil_{link}.elf", cpu, script)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m export.controller_sil", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out", type=Path, default=Path("build/firmware/sil"), help="folder (default build/firmware/sil)"
    )
    parser.add_argument("--kernel", type=Path, metavar="DIR", help="link in the kernel exported to DIR (fixed policy)")
    parser.add_argument("--sanitize", action="store_true", help="build with ASan/UBSan")
    args = parser.parse_args(argv)
    try:
        library = build_library(args.out, sanitize=args.sanitize, kernel_artifacts=args.kernel)
    except (ExportError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(f"wrote {library}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
