"""The host C build, in one place: compiler flags, the gcc driver, sanitizer flags, the tool lookup.

Used by ``export.build`` (the test-vector runner, plain and sanitised; the Cortex-M tools through
:func:`tool` and :func:`run`) and by the latency benchmark (``hil.latency``: the kernel as a
shared library for ctypes, the callgrind driver). Every host build of the exported kernel gets
the same strict flags, so a warning that fails one fails all.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Final

from controller.errors import ExportError

HOST_CFLAGS: Final = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")
SANITIZE_FLAGS: Final = (
    "-fsanitize=undefined,address",
    "-fno-sanitize-recover=all",
    "-fno-omit-frame-pointer",
    "-g",
)
SHARED_FLAGS: Final = ("-shared", "-fPIC")
"""A shared library for ctypes."""
_PACKAGES: Final = {"qemu-system-arm": "qemu-system-arm", "gcc": "gcc", "valgrind": "valgrind"}


def tool(name: str) -> str:
    """Absolute path of a build tool; raises :class:`ExportError` naming the Debian package."""
    path = shutil.which(name)
    if path is None:
        package = _PACKAGES.get(name, "gcc-arm-none-eabi")
        raise ExportError(f"{name} not found (Debian package {package}; `make setup` installs it)")
    return path


def run(command: Sequence[str], cwd: Path | None = None, stdin: str | None = None, timeout: float = 120.0) -> str:
    """Run a command; raises :class:`ExportError` with its output when it fails."""
    try:
        done = subprocess.run(
            list(command), cwd=cwd, input=stdin, capture_output=True, text=True, timeout=timeout, check=False
        )
    except subprocess.TimeoutExpired as error:
        raise ExportError(f"timed out after {timeout} s: {' '.join(command)}") from error
    if done.returncode != 0:
        raise ExportError(f"failed ({done.returncode}): {' '.join(command)}\n{done.stdout}{done.stderr}")
    return done.stdout


def host_flags(*, sanitize: bool = False, shared: bool = False) -> tuple[str, ...]:
    """:data:`HOST_CFLAGS`, plus :data:`SANITIZE_FLAGS` and :data:`SHARED_FLAGS` when asked."""
    return (*HOST_CFLAGS, *(SANITIZE_FLAGS if sanitize else ()), *(SHARED_FLAGS if shared else ()))


def compile_host(
    sources: Sequence[Path],
    target: Path,
    *,
    include: Sequence[Path] = (),
    sanitize: bool = False,
    shared: bool = False,
) -> Path:
    """``gcc`` the ``sources`` into ``target`` with :func:`host_flags`; returns ``target``.

    Raises :class:`ExportError` when gcc is missing or fails (its diagnostics in the message).
    """
    target.parent.mkdir(parents=True, exist_ok=True)
    flags = host_flags(sanitize=sanitize, shared=shared)
    run([tool("gcc"), *flags, *(f"-I{folder}" for folder in include), "-o", str(target), *map(str, sources)])
    return target
