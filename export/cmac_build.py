"""The firmware's AES-CMAC (``export/c/src/pqlf_cmac.c``): checked against the standards and measured.

- **Vectors**: FIPS-197 Appendix C.1 (AES-128) and RFC 4493 section 4 (the four CMAC examples, with the
  subkeys K1, K2), plus seeded random keys and messages of every length 0..64 tagged by the Python model
  (:func:`controller.security.cmac`, ``cryptography``'s CMAC). :func:`vectors_header` compiles them into
  ``pqlf_cmac_vectors.h`` for the check harness ``export/c/harness/pqlf_cmac_check.c``, which
  :func:`check_host` runs on the host (plain or under ASan/UBSan) and :func:`check_qemu` bare metal on
  QEMU's Cortex-M4 (``mps2-an386``, semihosting); :func:`read_report` holds every computed tag and
  subkey to the expected ones and the harness's own verdict.
- **ctypes**: :class:`HostCmac` is the C built as a host shared library (:func:`build_library`), for
  differential tests against the Python model.
- **Figures** (:func:`cmac_figures`, recorded by ``make firmware`` and in the manifest's ``firmware.cmac``):
  per Cortex-M the object's flash (text + rodata + data of ``pqlf_cmac.o`` with the build's flags: it
  calls no library function), its RAM (data + bss: none) and the worst stack of its entry points; on the
  emulated M4 the instructions of each operation (``export/c/harness/pqlf_cmac_cost.c``, SysTick under
  ``-icount`` as ``export.controller_cost`` measures the step).
"""

from __future__ import annotations

import ctypes
import random
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from controller.errors import ExportError
from controller.files import write_text_atomic
from controller.security import KEY_BYTES, TAG_BYTES, cmac
from export.arm import CPUS, QEMU_MACHINE, CallGraph, arm_compile, arm_link, float_symbols, section_sizes
from export.c_codegen import c_array, static_source
from export.controller_cost import COST_QEMU_ICOUNT, run_cost_image
from export.host_c import compile_host, run, tool

SOURCE: Final = "pqlf_cmac.c"
HEADER: Final = "pqlf_cmac.h"
CHECK_MAIN: Final = "pqlf_cmac_check.c"
COST_MAIN: Final = "pqlf_cmac_cost.c"
VECTORS_HEADER: Final = "pqlf_cmac_vectors.h"
LIBRARY: Final = "libpqlf_cmac.so"
_STATIC: Final = (SOURCE, HEADER, CHECK_MAIN, COST_MAIN, "startup.c", "semihost.h", "mps2.ld", "pqlf_mem.c")
ENTRY_POINTS: Final = (
    "pqlf_aes128_key_schedule",
    "pqlf_aes128_encrypt_block",
    "pqlf_cmac_init",
    "pqlf_cmac",
    "pqlf_cmac_verify",
    "pqlf_tag_equal",
    "pqlf_cmac_clear",
)
QEMU_TIMEOUT_S: Final = 60.0
RANDOM_SEED: Final = 4493
MAX_RANDOM_LENGTH: Final = 64

# --- the standards' vectors ------------------------------------------------------------------------

FIPS197_C1: Final = (
    bytes.fromhex("000102030405060708090a0b0c0d0e0f"),
    bytes.fromhex("00112233445566778899aabbccddeeff"),
    bytes.fromhex("69c4e0d86a7b0430d8cdb78070b4c55a"),
)
"""FIPS-197 Appendix C.1, AES-128: key, plaintext, ciphertext."""
RFC4493_KEY: Final = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
RFC4493_AES_ZERO: Final = bytes.fromhex("7df76b0c1ab899b33e42f047b91b546f")
"""RFC 4493 section 4: AES-128(key, 0^128), the L of the subkeys."""
RFC4493_SUBKEYS: Final = (
    bytes.fromhex("fbeed618357133667c85e08f7236a8de"),
    bytes.fromhex("f7ddac306ae266ccf90bc11ee46d513b"),
)
"""RFC 4493 section 4: K1, K2."""
_RFC4493_MESSAGE: Final = bytes.fromhex(
    "6bc1bee22e409f96e93d7e117393172a"
    "ae2d8a571e03ac9c9eb76fac45af8e51"
    "30c81c46a35ce411e5fbc1191a0a52ef"
    "f69f2445df4f9b17ad2b417be66c3710"
)
RFC4493_EXAMPLES: Final = (
    (b"", bytes.fromhex("bb1d6929e95937287fa37d129b756746")),
    (_RFC4493_MESSAGE[:16], bytes.fromhex("070a16b46b4d4144f79bdd9dd04a287c")),
    (_RFC4493_MESSAGE[:40], bytes.fromhex("dfa66747de9ae63030ca32611497c827")),
    (_RFC4493_MESSAGE, bytes.fromhex("51f0bebf7e3b9d92fc49741779363cfe")),
)
"""RFC 4493 section 4, examples 1-4 (empty, 16, 40 and 64 bytes) under :data:`RFC4493_KEY`: message, tag."""


@dataclass(frozen=True)
class CmacVector:
    key: bytes
    message: bytes
    tag: bytes
    """The full 16-byte tag."""


def rfc4493_vectors() -> list[CmacVector]:
    return [CmacVector(RFC4493_KEY, message, tag) for message, tag in RFC4493_EXAMPLES]


def random_vectors(per_length: int = 1, seed: int = RANDOM_SEED) -> list[CmacVector]:
    """``per_length`` seeded random keys and messages of each length 0..64, tagged by the Python model."""
    rng = random.Random(seed)
    vectors = []
    for length in range(MAX_RANDOM_LENGTH + 1):
        for _ in range(per_length):
            key, message = rng.randbytes(KEY_BYTES), rng.randbytes(length)
            vectors.append(CmacVector(key, message, cmac(key, message)))
    return vectors


def check_vectors() -> tuple[list[tuple[bytes, bytes, bytes]], list[CmacVector]]:
    """What the harness checks: the AES vectors (FIPS-197 C.1; the RFC 4493 key on the zero block) and the
    CMAC vectors (RFC 4493's examples, then one random vector per length 0..64)."""
    aes = [FIPS197_C1, (RFC4493_KEY, bytes(16), RFC4493_AES_ZERO)]
    return aes, [*rfc4493_vectors(), *random_vectors()]


def _bytes_rows(ctype: str, name: str, rows: Sequence[bytes]) -> list[str]:
    lines = [f"static const {ctype} {name}[{len(rows)}][{len(rows[0])}] = {{"]
    lines += ["    {" + ", ".join(f"0x{b:02x}u" for b in row) + "}," for row in rows]
    return [*lines, "};"]


def vectors_header(aes: Sequence[tuple[bytes, bytes, bytes]], vectors: Sequence[CmacVector]) -> str:
    """``pqlf_cmac_vectors.h``: the AES vectors (key, plaintext, ciphertext) and the CMAC vectors."""
    starts = [0]
    for vector in vectors:
        starts.append(starts[-1] + len(vector.message))
    pool = b"".join(vector.message for vector in vectors) or b"\x00"
    aes_rows = ["    {" + ", ".join("{" + ", ".join(f"0x{b:02x}u" for b in part) + "}" for part in row) + "},"
                for row in aes]  # fmt: skip
    return "\n".join(
        [
            "/* pqlf_cmac_vectors.h - generated by export/cmac_build.py; do not edit. */",
            "#include <stdint.h>",
            f"#define PQLF_N_AES_VECTORS {len(aes)}u",
            f"#define PQLF_N_CMAC_VECTORS {len(vectors)}u",
            f"static const uint8_t pqlf_aes_vectors[{len(aes)}][3][16] = {{",
            *aes_rows,
            "};",
            *_bytes_rows("uint8_t", "pqlf_cmac_keys", [v.key for v in vectors]),
            *_bytes_rows("uint8_t", "pqlf_cmac_tags", [v.tag for v in vectors]),
            *c_array("uint32_t", "pqlf_cmac_start", starts),
            *c_array("uint8_t", "pqlf_cmac_messages", list(pool)),
            "",
        ]
    )


def prepare(src: Path) -> Path:
    """The CMAC's C, its harnesses, the bare-metal files and ``pqlf_cmac_vectors.h`` in ``src``; returns ``src``."""
    src.mkdir(parents=True, exist_ok=True)
    for name in _STATIC:
        write_text_atomic(src / name, static_source(name))
    write_text_atomic(src / VECTORS_HEADER, vectors_header(*check_vectors()))
    return src


# --- running the check harness ------------------------------------------------------------------------


@dataclass(frozen=True)
class CheckReport:
    """What the harness printed, parsed: every computed block, subkey pair and tag, and its verdict."""

    aes: dict[int, bytes]
    subkeys: dict[int, tuple[bytes, bytes]]
    tags: dict[int, tuple[int, bytes]]
    mismatches: int | None
    passed: bool
    output: str


def read_report(output: str, returncode: int) -> CheckReport:
    aes: dict[int, bytes] = {}
    subkeys: dict[int, tuple[bytes, bytes]] = {}
    tags: dict[int, tuple[int, bytes]] = {}
    mismatches = None
    for line in output.splitlines():
        parts = line.split()
        if parts[:1] == ["aes"] and len(parts) == 3:
            aes[int(parts[1])] = bytes.fromhex(parts[2])
        elif parts[:1] == ["subkeys"] and len(parts) == 4:
            subkeys[int(parts[1])] = (bytes.fromhex(parts[2]), bytes.fromhex(parts[3]))
        elif parts[:1] == ["cmac"] and len(parts) == 4:
            tags[int(parts[1])] = (int(parts[2]), bytes.fromhex(parts[3]))
        elif parts[:1] == ["mismatches"]:
            mismatches = int(parts[1])
    passed = returncode == 0 and mismatches == 0 and "PASS" in output.splitlines()
    return CheckReport(aes, subkeys, tags, mismatches, passed, output)


def disagreements(report: CheckReport) -> list[str]:
    """Every way ``report`` differs from the vectors it was built with (empty: it agrees), the harness's
    own verdict included: a computed value is compared here too, not only by the C."""
    aes, vectors = check_vectors()
    wrong = [f"AES vector {k}" for k, (_, _, ct) in enumerate(aes) if report.aes.get(k) != ct]
    if report.subkeys.get(1) != RFC4493_SUBKEYS:
        wrong.append("RFC 4493 subkeys K1, K2")
    wrong += [f"CMAC vector {k} ({len(v.message)} bytes)" for k, v in enumerate(vectors)
              if report.tags.get(k) != (len(v.message), v.tag)]  # fmt: skip
    if not report.passed:
        wrong.append(f"the harness's verdict (mismatches {report.mismatches})")
    return wrong


def build_host_check(src: Path, out: Path, *, sanitize: bool = False) -> Path:
    """The check harness for the host, with the strict host flags (and ASan/UBSan with ``sanitize``)."""
    target = out / ("pqlf_cmac_check_sanitized" if sanitize else "pqlf_cmac_check")
    return compile_host([src / CHECK_MAIN, src / SOURCE], target, include=[src], sanitize=sanitize)


def check_host(binary: Path, timeout: float = QEMU_TIMEOUT_S) -> CheckReport:
    try:
        done = subprocess.run([str(binary)], capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired as error:
        raise ExportError(f"{binary.name} did not finish within {timeout} s") from error
    return read_report(done.stdout + done.stderr, done.returncode)


def build_qemu_check(src: Path, out: Path, cpu: str = "cortex-m4") -> Path:
    """The check harness as a bare-metal image for QEMU ``mps2-an386``."""
    work = out / f"cmac-check-{cpu}"
    work.mkdir(parents=True, exist_ok=True)
    objects = [arm_compile(src, work, cpu, name) for name in ("startup.c", "pqlf_mem.c", SOURCE, CHECK_MAIN)]
    return arm_link(src, objects, work / "pqlf_cmac_check.elf", cpu)


def check_qemu(image: Path, timeout: float = QEMU_TIMEOUT_S) -> CheckReport:
    command = [tool("qemu-system-arm"), "-M", QEMU_MACHINE, "-nographic", "-semihosting", "-monitor", "none",
               "-serial", "none", "-kernel", str(image)]  # fmt: skip
    try:
        done = subprocess.run(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                              text=True, timeout=timeout, check=False)  # fmt: skip
    except subprocess.TimeoutExpired as error:
        raise ExportError(f"the CMAC check image did not finish within {timeout} s") from error
    return read_report(done.stdout, done.returncode)


def verify_all(src: Path, out: Path) -> dict[str, Any]:
    """The harness on the host, under ASan/UBSan and on QEMU's Cortex-M4; raises :class:`ExportError`
    naming what disagrees with the vectors."""
    results = {
        "host": check_host(build_host_check(src, out)),
        "sanitized": check_host(build_host_check(src, out, sanitize=True)),
        f"qemu {QEMU_MACHINE}": check_qemu(build_qemu_check(src, out)),
    }
    summary: dict[str, Any] = {}
    for where, report in results.items():
        wrong = disagreements(report)
        if wrong:
            raise ExportError(f"AES-CMAC on {where} disagrees with {', '.join(wrong[:5])}: {report.output[-300:]}")
        summary[where] = {"aes_vectors": len(report.aes), "cmac_vectors": len(report.tags), "identical": True}
    return summary


# --- the C through ctypes ----------------------------------------------------------------------------

_U8 = ctypes.c_uint8


class CmacContext(ctypes.Structure):
    """``pqlf_cmac_ctx``."""

    _fields_ = [("round_keys", ctypes.c_uint32 * 44), ("k1", _U8 * 16), ("k2", _U8 * 16)]


def build_library(out: Path, *, sanitize: bool = False) -> Path:
    """``pqlf_cmac.c`` as a host shared library (strict flags) in ``out``; returns its path."""
    out.mkdir(parents=True, exist_ok=True)
    for name in (SOURCE, HEADER):
        write_text_atomic(out / name, static_source(name))
    return compile_host([out / SOURCE], out / LIBRARY, include=[out], sanitize=sanitize, shared=True)


class HostCmac:
    """The C AES and CMAC of a host shared library (:func:`build_library`), called through ctypes."""

    def __init__(self, library: Path) -> None:
        lib = ctypes.CDLL(str(library))
        u8p, ctx = ctypes.POINTER(_U8), ctypes.POINTER(CmacContext)
        lib.pqlf_cmac_init.argtypes = [ctx, u8p]
        lib.pqlf_cmac_init.restype = None
        lib.pqlf_cmac.argtypes = [ctx, u8p, ctypes.c_uint32, u8p]
        lib.pqlf_cmac.restype = None
        lib.pqlf_cmac_verify.argtypes = [ctx, u8p, ctypes.c_uint32, u8p, ctypes.c_uint32]
        lib.pqlf_cmac_verify.restype = ctypes.c_bool
        lib.pqlf_tag_equal.argtypes = [u8p, u8p, ctypes.c_uint32]
        lib.pqlf_tag_equal.restype = ctypes.c_bool
        lib.pqlf_aes128_key_schedule.argtypes = [ctypes.c_void_p, u8p]
        lib.pqlf_aes128_key_schedule.restype = None
        lib.pqlf_aes128_encrypt_block.argtypes = [ctypes.c_void_p, u8p, u8p]
        lib.pqlf_aes128_encrypt_block.restype = None
        lib.pqlf_cmac_clear.argtypes = [ctx]
        lib.pqlf_cmac_clear.restype = None
        self._lib = lib

    @staticmethod
    def _buffer(data: bytes) -> ctypes.Array[ctypes.c_uint8]:
        return (_U8 * max(len(data), 1)).from_buffer_copy(data or b"\x00")

    def context(self, key: bytes) -> CmacContext:
        """A ``pqlf_cmac_ctx`` set up by ``pqlf_cmac_init`` for ``key`` (16 bytes: the C reads 16)."""
        if len(key) != KEY_BYTES:
            raise ValueError(f"an AES-128 key is {KEY_BYTES} bytes, this one is {len(key)}")
        ctx = CmacContext()
        self._lib.pqlf_cmac_init(ctypes.byref(ctx), self._buffer(key))
        return ctx

    def cmac(self, key: bytes, message: bytes) -> bytes:
        tag = (_U8 * TAG_BYTES)()
        self._lib.pqlf_cmac(ctypes.byref(self.context(key)), self._buffer(message), len(message), tag)
        return bytes(tag)

    def verify(self, key: bytes, message: bytes, tag: bytes) -> bool:
        ctx = self.context(key)
        return bool(self._lib.pqlf_cmac_verify(ctypes.byref(ctx), self._buffer(message), len(message),
                                               self._buffer(tag), len(tag)))  # fmt: skip

    def tag_equal(self, a: bytes, b: bytes) -> bool:
        return bool(self._lib.pqlf_tag_equal(self._buffer(a), self._buffer(b), min(len(a), len(b))))

    def encrypt_block(self, key: bytes, block: bytes) -> bytes:
        if len(key) != KEY_BYTES or len(block) != 16:
            raise ValueError("AES-128 takes a 16-byte key and a 16-byte block")
        schedule = (ctypes.c_uint32 * 44)()
        out = (_U8 * 16)()
        self._lib.pqlf_aes128_key_schedule(schedule, self._buffer(key))
        self._lib.pqlf_aes128_encrypt_block(schedule, self._buffer(block), out)
        return bytes(out)

    def clear(self, ctx: CmacContext) -> None:
        self._lib.pqlf_cmac_clear(ctypes.byref(ctx))


# --- figures: flash, stack, instructions --------------------------------------------------------------


def undefined_symbols(obj: Path) -> list[str]:
    """What an object needs from elsewhere (``arm-none-eabi-nm -u``): for the CMAC, nothing."""
    return sorted(line.split()[-1] for line in run([tool("arm-none-eabi-nm"), "-u", str(obj)]).splitlines() if line)


def object_sizes(src: Path, work: Path, cpu: str) -> dict[str, Any]:
    """``pqlf_cmac.o`` for ``cpu`` with the build's flags: flash, RAM, stack per entry point, what it links."""
    work.mkdir(parents=True, exist_ok=True)
    obj = arm_compile(src, work, cpu, SOURCE)
    sizes = section_sizes(obj)
    graph = CallGraph()
    graph.read(obj.with_suffix(".ci"))
    stack = {name: graph.worst(name, {}) for name in ENTRY_POINTS}
    return {
        "cpu": cpu,
        "object": sizes,
        "flash_bytes": sizes["text"] + sizes["rodata"] + sizes["data"],
        "ram_bytes": sizes["data"] + sizes["bss"],
        "stack_bytes": stack,
        "worst_stack_bytes": max(stack.values()),
        "undefined_symbols": undefined_symbols(obj),
        "float_symbols": float_symbols(obj),
    }


def read_cost(output: str) -> dict[str, Any]:
    """Instructions per operation from the cost image's report; raises :class:`ExportError` when incomplete."""
    calibration: list[int] = []
    counts: dict[str, int] = {}
    for line in output.splitlines():
        parts = line.split()
        if parts[:1] == ["cal"] and len(parts) == 4:
            calibration = [int(v) for v in parts[1:]]
        elif parts[:1] == ["op"] and len(parts) == 3:
            counts[parts[1]] = int(parts[2])
    expected = {"key_schedule", "aes_block", "cmac_init", "cmac_0", "cmac_16", "cmac_64", "verify_16_tag_4"}
    if len(calibration) != 3 or set(counts) != expected:
        raise ExportError(f"the CMAC cost image's report is incomplete: {output[-300:]}")
    empty, nops, n_nops = calibration
    scale = n_nops / (nops - empty)
    return {
        "instructions": {name: round((count - empty) * scale) for name, count in sorted(counts.items())},
        "method": f"SysTick around each call on QEMU {QEMU_MACHINE} -icount {COST_QEMU_ICOUNT}, scaled by a "
        f"{n_nops}-nop block ({nops - empty} counts), empty span ({empty}) subtracted",
    }


def cost(src: Path, work: Path) -> dict[str, Any]:
    """Instructions per operation on the emulated Cortex-M4 (``export/c/harness/pqlf_cmac_cost.c``)."""
    work.mkdir(parents=True, exist_ok=True)
    objects = [arm_compile(src, work, "cortex-m4", name) for name in ("startup.c", "pqlf_mem.c", SOURCE, COST_MAIN)]
    return read_cost(run_cost_image(arm_link(src, objects, work / "pqlf_cmac_cost.elf", "cortex-m4")))


def cmac_figures(work: Path) -> dict[str, Any]:
    """Flash, RAM and stack of ``pqlf_cmac.o`` per Cortex-M and instructions per operation on the M4."""
    src = prepare(work / "src")
    figures: dict[str, Any] = {"cortex": {cpu: object_sizes(src, work / cpu, cpu) for cpu in CPUS}}
    figures |= cost(src, work / "cost")
    return figures
