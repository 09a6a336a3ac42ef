"""The shipped C compiles warning-free with the strict set, for the host and for Cortex-M0 and M4.

Every C file a user copies (export/c/src/, the step also as its kernel unit, cantools' pqlf_dbc.c, the
AES-CMAC pqlf_cmac.c) with the generated headers of a real export: the perceptron's (three ranges) and
the PQLF Q-network's (ranges and goal), so both kernel entry points of the step are compiled.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from controller.errors import ExportError
from export.arm import arm_compile
from export.c_codegen import static_names, static_source
from export.cmac_build import HEADER as CMAC_HEADER
from export.cmac_build import SOURCE as CMAC_SOURCE
from export.controller_codegen import KERNEL_UNIT, copy_kernel, write_controller_sources
from export.host_c import run, tool

STRICT = ("-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Wsign-conversion", "-Wshadow", "-Werror")
HOST_EXTRA = ("-O2",)
"""Some warnings (-Wmaybe-uninitialized) need the optimiser's analysis: the host builds at -O2 as the SIL library."""
TARGETS = ("host", "cortex-m0", "cortex-m4")
MODELS = ("kernel_export", "pqlf_kernel_export")
SHIPPED_UNITS = (
    *(name for name in static_names("src") if name.endswith(".c")),
    KERNEL_UNIT,  # pqlf_controller.c with PQLF_CONTROLLER_KERNEL: the step's kernel path
    "pqlf_dbc.c",
)


def needs(target: str) -> None:
    compiler = "gcc" if target == "host" else "arm-none-eabi-gcc"
    if shutil.which(compiler) is None:
        pytest.skip(f"{compiler} missing")


def strict_compile(src: Path, out: Path, target: str, name: str) -> Path:
    """``name`` of ``src`` compiled with :data:`STRICT` for ``target``; raises :class:`ExportError` on a warning."""
    if target == "host":
        obj = out / f"{Path(name).stem}.o"
        run([tool("gcc"), *STRICT, *HOST_EXTRA, "-c", str(src / name), "-o", str(obj)])
        return obj
    return arm_compile(src, out, target, name, STRICT)  # the build's Cortex-M flags, then the strict set


@pytest.fixture(scope="module", params=MODELS)
def shipped(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with the shipped C and the generated headers of one real export."""
    artifacts = request.getfixturevalue(request.param)
    src = tmp_path_factory.mktemp(f"shipped-{request.param}")
    write_controller_sources(src)
    copy_kernel(artifacts, src)
    for name in (CMAC_HEADER, CMAC_SOURCE):  # not part of the step (yet): copied beside it
        (src / name).write_text(static_source(name), encoding="utf-8")
    return src


@pytest.mark.parametrize("target", TARGETS)
def test_every_shipped_c_file_compiles_without_a_warning(shipped: Path, target: str, tmp_path: Path) -> None:
    needs(target)
    assert {"pqlf_controller.c", "pqlf_controller_serial.c", "pqlf_infer.c", "pqlf_cmac.c"} <= set(SHIPPED_UNITS)
    for name in SHIPPED_UNITS:
        assert strict_compile(shipped, tmp_path, target, name).is_file()


@pytest.mark.parametrize("target", TARGETS)
def test_the_strict_set_fails_a_sign_conversion(target: str, tmp_path: Path) -> None:
    """What the test above would see if the shipped C had one: the build fails and names it."""
    needs(target)
    (tmp_path / "warn.c").write_text("int pqlf_warn(unsigned u);\nint pqlf_warn(unsigned u) { int x = u; return x; }\n")
    with pytest.raises(ExportError, match="sign-conversion"):
        strict_compile(tmp_path, tmp_path, target, "warn.c")
