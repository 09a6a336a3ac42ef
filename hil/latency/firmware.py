"""Part 4, the firmware: the host C kernel as a ctypes policy, flash/RAM from the manifest, callgrind.

The host builds go through ``export.host_c`` (the flags and gcc driver ``make firmware`` uses).
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any, Final

from controller.artifacts import KERNEL_HEADER, KERNEL_SOURCE, MODEL_HEADER, manifest_path, read_manifest
from controller.errors import ExportError, ModelError
from controller.files import write_text_atomic
from controller.policies import Policy, PolicyInput, make_policy
from export.host_c import compile_host, host_flags

SO_NAME: Final = "libpqlf_infer.so"

# --- the C kernel --------------------------------------------------------------------------------------


def build_kernel_library(artifacts: Path, work: Path) -> Path:
    """The exported ``pqlf_infer.c`` (with its ``pqlf_model.h``) as a shared library in ``work``.

    Built by ``export.host_c`` (its strict flags, ``-shared -fPIC``) under a temporary name and
    renamed, so a library already loaded is never rewritten in place. Raises
    ``FileNotFoundError`` when a source is missing, :class:`ExportError` when gcc is missing or fails.
    """
    source = artifacts / KERNEL_SOURCE
    for needed in (source, artifacts / KERNEL_HEADER, artifacts / MODEL_HEADER):
        if not needed.is_file():
            raise FileNotFoundError(f"{needed} is missing: run `python -m export` first")
    tmp = work / f".{SO_NAME}.{os.getpid()}.tmp"
    compile_host([source], tmp, include=[artifacts], shared=True)
    target = work / SO_NAME
    os.replace(tmp, target)
    return target


class CKernelPolicy(Policy):
    """The host-compiled C kernel (``pqlf_classify_cm``) called through ctypes."""

    name = "c"

    def __init__(self, library: Path) -> None:
        self.library = library
        self._lib = ctypes.CDLL(str(library.resolve()))
        classify = self._lib.pqlf_classify_cm
        classify.argtypes = (ctypes.c_uint16, ctypes.c_uint16, ctypes.c_uint16)
        classify.restype = ctypes.c_uint8
        self._classify = classify

    def decide(self, obs: PolicyInput) -> int:
        left, front, right = obs.ranges_cm
        result: int = self._classify(left, front, right)
        return result


def make_backend(name: str, artifacts: Path, model: Path | None, library: Path | None) -> Policy:
    """The policy of backend ``name``; raises ``ValueError``, ``ModelError`` or ``OSError`` when it cannot."""
    if name == "c":
        if library is None:
            raise FileNotFoundError("the host C kernel library was not built")
        return CKernelPolicy(library)
    if name == "mlp":
        return make_policy("mlp", model if model is not None else artifacts)
    return make_policy(name, artifacts)


# --- part 4: firmware and the instruction count ------------------------------------------------------


def firmware_figures(artifacts: Path, cpu: str = "cortex-m4") -> dict[str, Any]:
    """Flash and RAM from ``manifest.json`` (``firmware.cortex.<cpu>``); ``None`` figures when absent."""
    path = manifest_path(artifacts)
    out: dict[str, Any] = {"source": str(path), "cpu": cpu, "flash_bytes": None, "ram_bytes": None}
    try:
        manifest = read_manifest(artifacts)
    except ModelError as error:
        out["error"] = str(error)
        return out
    sizes = None if manifest is None else manifest.cortex_sizes(cpu)
    if manifest is None or sizes is None:
        out["error"] = f"{path} is missing or has no firmware.cortex.{cpu} (export run with --no-firmware?)"
        return out
    firmware = manifest.firmware or {}
    out["flash_bytes"] = sizes.get("flash_bytes")
    out["ram_bytes"] = sizes.get("ram_bytes")
    out["toolchain"] = firmware.get("toolchain")
    out["cortex"] = {
        name: {key: figures.get(key) for key in ("flash_bytes", "ram_bytes")}
        for name, figures in (firmware.get("cortex") or {}).items()
    }
    out["model_sha256"] = manifest.model.sha256 or None
    out["step_instructions"] = step_instructions(firmware.get("controller") or {})
    return out


def step_instructions(controller: dict[str, Any]) -> dict[str, Any]:
    """Per CPU, the whole step's instructions per measured tick (kernel policy) with its split into stages,
    from the manifest's ``firmware.controller`` (``export.controller_cost``); CPUs it lacks are left out."""
    out: dict[str, Any] = {}
    for cpu, key in (("cortex-m4", "instructions"), ("cortex-m0", "instructions_cortex_m0")):
        ticks = (controller.get(key) or {}).get("ticks")
        if ticks:
            out[cpu] = {
                name: {"instructions": t["instructions"], "stages": t.get("stages", {})} for name, t in ticks.items()
            }
    return out


CALLGRIND_DRIVER: Final = r"""/* pqlf latency bench: K = argv[1] calls of pqlf_classify_cm. */
#include <stdint.h>
#include <stdlib.h>

#include "pqlf_infer.h"

#define N_VECTORS 256u
volatile uint32_t pqlf_bench_sink;

int main(int argc, char **argv)
{
    static uint16_t vectors[N_VECTORS][3];
    uint32_t state = 12345u;
    uint32_t acc = 0u;
    long k = argc > 1 ? strtol(argv[1], NULL, 10) : 0;
    long i;
    unsigned v;
    for (v = 0; v < N_VECTORS; ++v) { /* the same table whatever K is: cancels in the difference */
        unsigned s;
        for (s = 0; s < 3u; ++s) {
            state = state * 1103515245u + 12345u;
            vectors[v][s] = (uint16_t)((state >> 16) % 100u);
        }
    }
    for (i = 0; i < k; ++i) {
        const uint16_t *x = vectors[(unsigned long)i % N_VECTORS];
        acc += pqlf_classify_cm(x[0], x[1], x[2]);
    }
    pqlf_bench_sink = acc;
    return 0;
}
"""


def _callgrind_total(out_file: Path) -> int:
    """The ``summary:`` (or ``totals:``) Ir of a callgrind output file."""
    text = out_file.read_text(encoding="utf-8", errors="replace")
    match = re.search(r"^(?:summary|totals):\s*(\d+)", text, re.MULTILINE)
    if match is None:
        raise RuntimeError(f"no summary line in {out_file}")
    return int(match.group(1))


def _inclusive(out_file: Path, function: str) -> int | None:
    """Inclusive Ir of ``function`` from ``callgrind_annotate --inclusive=yes`` (None when not listed)."""
    annotate = shutil.which("callgrind_annotate")
    if annotate is None:
        return None
    done = subprocess.run(
        [annotate, "--inclusive=yes", "--threshold=100", str(out_file)],
        capture_output=True,
        text=True,
        check=False,
    )
    for line in done.stdout.splitlines():
        if re.search(rf"[:\s]{re.escape(function)}(\s|$|\[)", line):
            number = re.match(r"\s*([\d,]+)", line)
            if number:
                return int(number.group(1).replace(",", ""))
    return None


def _callgrind_ir(valgrind: str, driver: Path, out_file: Path, count: int) -> int:
    """Total Ir of one driver run with ``count`` inferences; raises ``RuntimeError`` when valgrind fails."""
    command = [valgrind, "--tool=callgrind", f"--callgrind-out-file={out_file}", str(driver), str(count)]
    done = subprocess.run(command, capture_output=True, text=True, check=False, timeout=300)
    if done.returncode != 0:
        raise RuntimeError(f"valgrind failed: {done.stderr.strip()[-500:]}")
    return _callgrind_total(out_file)


def instruction_count(artifacts: Path, work: Path, k: int) -> dict[str, Any]:
    """Instructions per ``pqlf_classify_cm`` (3 → hidden → 8 inference + argmax) under callgrind."""
    out: dict[str, Any] = {"instructions_per_inference": None, "k": k, "function": "pqlf_classify_cm"}
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        out["error"] = "valgrind not found (Debian package valgrind)"
        return out
    driver_c = write_text_atomic(work / "callgrind_driver.c", CALLGRIND_DRIVER)
    try:
        driver = compile_host([driver_c, artifacts / KERNEL_SOURCE], work / "callgrind_driver", include=[artifacts])
        totals = {count: _callgrind_ir(valgrind, driver, work / f"callgrind.out.k{count}", count) for count in (0, k)}
    except (ExportError, RuntimeError, subprocess.TimeoutExpired) as error:
        out["error"] = str(error)
        return out
    inclusive = _inclusive(work / f"callgrind.out.k{k}", "pqlf_classify_cm")
    version = subprocess.run([valgrind, "--version"], capture_output=True, text=True, check=False).stdout.strip()
    out.update(
        instructions_per_inference=round((totals[k] - totals[0]) / k, 1),
        ir_with_k=totals[k],
        ir_with_0=totals[0],
        inclusive_per_call=None if inclusive is None else round(inclusive / k, 1),
        method="(Ir with K calls − Ir with 0 calls) / K; the driver's loop (index, 3 loads, add) is included",
        cflags=" ".join(host_flags()),
        valgrind=version,
        driver=str(driver_c),
    )
    return out
