"""The firmware's AES-CMAC (export/c/src/pqlf_cmac.c): FIPS-197 C.1 and RFC 4493 on the host, under
ASan/UBSan and on QEMU's Cortex-M4; byte for byte the Python model (controller/security.py) on random keys
and messages; planted bugs caught; its flash, stack and instructions per operation measured."""

from __future__ import annotations

import random
import shutil
from pathlib import Path

import pytest

from controller.security import cmac
from export.cmac_build import (
    FIPS197_C1,
    RFC4493_EXAMPLES,
    RFC4493_KEY,
    RFC4493_SUBKEYS,
    SOURCE,
    HostCmac,
    build_host_check,
    build_library,
    build_qemu_check,
    check_host,
    check_qemu,
    check_vectors,
    cost,
    disagreements,
    object_sizes,
    prepare,
)

FLASH_LIMIT = 1536
"""The M4's 8 KiB budget for the secured controller less the controller's 6.5 KiB: what the MAC may take."""


def needs(*tools: str) -> None:
    for name in tools:
        if shutil.which(name) is None:
            pytest.skip(f"{name} missing")


@pytest.fixture(scope="module")
def src(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return prepare(tmp_path_factory.mktemp("cmac-src"))


@pytest.fixture(scope="module")
def host(tmp_path_factory: pytest.TempPathFactory) -> HostCmac:
    needs("gcc")
    return HostCmac(build_library(tmp_path_factory.mktemp("cmac-lib")))


def test_the_check_covers_fips_197_rfc_4493_and_every_length_to_64() -> None:
    aes, vectors = check_vectors()
    assert aes[0] == FIPS197_C1
    assert [(v.key, v.message, v.tag) for v in vectors[:4]] == [(RFC4493_KEY, m, t) for m, t in RFC4493_EXAMPLES]
    assert {len(v.message) for v in vectors[4:]} == set(range(65))


@pytest.mark.parametrize("sanitize", [False, True], ids=["plain", "asan-ubsan"])
def test_the_host_c_agrees_with_the_vectors(src: Path, tmp_path: Path, sanitize: bool) -> None:
    needs("gcc")
    report = check_host(build_host_check(src, tmp_path, sanitize=sanitize))
    assert disagreements(report) == [], report.output[-500:]
    assert report.tags[3] == (64, RFC4493_EXAMPLES[3][1])


def test_the_c_on_qemus_cortex_m4_agrees_with_the_vectors(src: Path, tmp_path: Path) -> None:
    needs("arm-none-eabi-gcc", "qemu-system-arm")
    report = check_qemu(build_qemu_check(src, tmp_path))
    assert disagreements(report) == [], report.output[-500:]
    assert report.aes[0] == FIPS197_C1[2] and report.subkeys[1] == RFC4493_SUBKEYS


def test_the_c_equals_the_python_model_byte_for_byte(host: HostCmac) -> None:
    rng = random.Random(20251)
    for n in range(3000):
        key, message = rng.randbytes(16), rng.randbytes(n % 65)
        tag = cmac(key, message)
        assert host.cmac(key, message) == tag, (n, len(message))
        length = 1 + n % 16
        assert host.verify(key, message, tag[:length])
        flipped = bytearray(tag[:length])
        flipped[rng.randrange(length)] ^= 1 << rng.randrange(8)
        assert not host.verify(key, message, bytes(flipped))
    for length in (65, 127, 128, 129, 1000):  # longer than one frame: still the same
        key, message = rng.randbytes(16), rng.randbytes(length)
        assert host.cmac(key, message) == cmac(key, message)


def test_the_c_context_holds_the_rfc_subkeys_and_the_aes_is_fips_197(host: HostCmac) -> None:
    ctx = host.context(RFC4493_KEY)
    assert (bytes(ctx.k1), bytes(ctx.k2)) == RFC4493_SUBKEYS
    key, plaintext, ciphertext = FIPS197_C1
    assert host.encrypt_block(key, plaintext) == ciphertext
    host.clear(ctx)
    assert bytes(ctx) == bytes(len(bytes(ctx)))


def test_verify_refuses_an_empty_or_overlong_tag_and_tag_equal_sees_every_byte(host: HostCmac) -> None:
    tag = cmac(RFC4493_KEY, b"")
    assert not host.verify(RFC4493_KEY, b"", b"") and not host.verify(RFC4493_KEY, b"", tag + b"\x00")
    for index in range(16):
        other = bytearray(tag)
        other[index] ^= 0x80
        assert not host.tag_equal(tag, bytes(other))
    assert host.tag_equal(tag, tag) and host.tag_equal(b"", b"")


PLANTED_BUGS = {
    "subkey shift carries the wrong bit": ("((uint32_t)in[i + 1u] >> 7)", "((uint32_t)in[i + 1u] >> 6)"),
    "subkey constant 0x86 for 0x87": ("(0x87u & (0u - carry))", "(0x86u & (0u - carry))"),
    "a complete last block takes K2": ("message[i] ^ ctx->k1[i]", "message[i] ^ ctx->k2[i]"),
    "padding bit at the wrong end": ("x[length] ^ 0x80u", "x[length] ^ 0x01u"),
    "one S-box entry wrong": ("0x63u, 0x7cu, 0x77u", "0x63u, 0x7cu, 0x76u"),
    "MixColumns without xtime's reduction": ("* 0x1Bu", "* 0x1Au"),
}


@pytest.mark.parametrize("bug", PLANTED_BUGS)
def test_a_planted_bug_fails_the_vectors(src: Path, tmp_path: Path, bug: str) -> None:
    """What the vector tests above see if the C were wrong: the harness fails and so does the Python side."""
    needs("gcc")
    good, bad = PLANTED_BUGS[bug]
    text = (src / SOURCE).read_text(encoding="utf-8")
    assert text.count(good) == 1
    mutated = tmp_path / "src"
    shutil.copytree(src, mutated)
    (mutated / SOURCE).write_text(text.replace(good, bad), encoding="utf-8")
    report = check_host(build_host_check(mutated, tmp_path))
    wrong = disagreements(report)
    assert not report.passed and any("CMAC vector" in w for w in wrong), wrong


@pytest.mark.parametrize("cpu", ["cortex-m4", "cortex-m0"])
def test_flash_ram_and_stack_on_cortex_m(src: Path, tmp_path: Path, cpu: str) -> None:
    needs("arm-none-eabi-gcc")
    sizes = object_sizes(src, tmp_path, cpu)
    assert sizes["undefined_symbols"] == [] and sizes["float_symbols"] == []  # no C library, no libgcc, no float
    assert sizes["ram_bytes"] == 0  # no globals: the key is in the caller's context
    assert sizes["object"]["rodata"] == 256  # the S-box, and no other table
    assert 0 < sizes["flash_bytes"] <= FLASH_LIMIT
    assert 0 < sizes["worst_stack_bytes"] <= 256


def test_instructions_per_operation_on_the_emulated_m4(src: Path, tmp_path: Path) -> None:
    needs("arm-none-eabi-gcc", "qemu-system-arm")
    ops = cost(src, tmp_path)["instructions"]
    block = ops["aes_block"]
    assert 500 < block < 5000
    # CMAC of one block is one encryption and a few XORs; four blocks four; a context's set-up is the key
    # schedule and one encryption (of the zero block) plus the two subkey doublings.
    assert block < ops["cmac_16"] < block * 1.1 and abs(ops["cmac_0"] - ops["cmac_16"]) < block * 0.05
    assert 4 * block < ops["cmac_64"] < 4.4 * block
    assert ops["key_schedule"] + block < ops["cmac_init"] < ops["key_schedule"] + 1.3 * block
    assert ops["cmac_16"] < ops["verify_16_tag_4"] < ops["cmac_16"] * 1.1
