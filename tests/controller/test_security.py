"""controller/security.py: AES-CMAC against RFC 4493, truncation, constant-time verification, a key that hides."""

from __future__ import annotations

import copy
import logging
import pickle

import pytest

from controller.security import KEY_BYTES, TAG_BYTES, Key, cmac, verify
from export.cmac_build import FIPS197_C1, RFC4493_EXAMPLES, RFC4493_KEY

KEY = bytes(range(0xA0, 0xA0 + KEY_BYTES))


@pytest.mark.parametrize(("message", "tag"), RFC4493_EXAMPLES, ids=["empty", "16", "40", "64"])
def test_the_rfc_4493_examples(message: bytes, tag: bytes) -> None:
    assert cmac(RFC4493_KEY, message) == tag
    assert verify(RFC4493_KEY, message, tag)


def test_cmac_of_a_16_byte_message_under_the_fips_197_key_is_aes_of_it_xor_k1() -> None:
    """A one-block message: T = AES(K, M xor K1); with the FIPS key and plaintext, an independent cross-check."""
    from cryptography.hazmat.primitives.ciphers import Cipher, algorithms, modes

    key, plaintext, ciphertext = FIPS197_C1
    encrypt = Cipher(algorithms.AES(key), modes.ECB()).encryptor()
    assert encrypt.update(plaintext) == ciphertext
    zero = Cipher(algorithms.AES(key), modes.ECB()).encryptor().update(bytes(16))
    value = int.from_bytes(zero, "big") << 1
    k1 = ((value & ((1 << 128) - 1)) ^ (0x87 if value >> 128 else 0)).to_bytes(16, "big")
    block = bytes(a ^ b for a, b in zip(plaintext, k1, strict=True))
    assert cmac(key, plaintext) == Cipher(algorithms.AES(key), modes.ECB()).encryptor().update(block)


def test_truncation_keeps_the_first_bytes() -> None:
    full = cmac(KEY, b"sonar")
    assert len(full) == TAG_BYTES
    for length in (1, 3, 4, 8, 15, 16):
        assert cmac(KEY, b"sonar", length) == full[:length]
        assert verify(KEY, b"sonar", full[:length])


@pytest.mark.parametrize("length", [0, 17, -1, True, 2.0])
def test_a_tag_length_outside_1_to_16_is_refused(length: object) -> None:
    with pytest.raises(ValueError, match=r"1\.\.16"):
        cmac(KEY, b"x", length)  # type: ignore[arg-type]


def test_verify_refuses_a_changed_message_tag_or_key_and_an_empty_or_long_tag() -> None:
    tag = cmac(KEY, b"\x01\x00payload\x00\x00\x00\x07")
    assert verify(KEY, b"\x01\x00payload\x00\x00\x00\x07", tag)
    assert not verify(KEY, b"\x01\x00payload\x00\x00\x00\x08", tag)  # replayed with another freshness value
    assert not verify(KEY, b"\x01\x00payload\x00\x00\x00\x07", bytes([tag[0] ^ 1]) + tag[1:])
    assert not verify(bytes(KEY_BYTES), b"\x01\x00payload\x00\x00\x00\x07", tag)
    assert not verify(KEY, b"", b"")  # an empty tag never passes
    assert not verify(KEY, b"", cmac(KEY, b"") + b"\x00")


@pytest.mark.parametrize("length", [12, 15, 17, 32])
def test_a_key_of_another_length_is_refused_by_its_length_only(length: int) -> None:
    key = bytes(range(0xB0, 0xB0 + length))
    with pytest.raises(ValueError, match=f"this one is {length}") as raised:
        cmac(key, b"x")
    assert key.hex() not in str(raised.value) and repr(key)[2:-1] not in str(raised.value)


def test_a_key_never_shows_its_bytes(caplog: pytest.LogCaptureFixture) -> None:
    key = Key(KEY, source="/etc/pqlf/link.key")
    shown = [repr(key), str(key), f"{key}", f"{key!r}", f"{key:>40}", repr([key]), repr({"key": key})]
    logging.getLogger("pqlf.test").warning("key %s loaded, %r", key, key)
    shown += [record.getMessage() for record in caplog.records]
    for text in shown:
        assert "/etc/pqlf/link.key" in text or "Key(" in text
        for form in (KEY.hex(), KEY.hex().upper(), repr(KEY)[2:-1], KEY.decode("latin-1"), str(list(KEY))[1:-1]):
            assert form not in text
    assert "16 bytes not shown" in repr(key)


def test_a_key_is_not_pickled_or_copied_and_compares_equal_to_the_same_bytes() -> None:
    key = Key(KEY)
    for leak in (pickle.dumps, copy.copy, copy.deepcopy):
        with pytest.raises(TypeError, match="not pickled") as raised:
            leak(key)
        assert KEY.hex() not in str(raised.value)
    assert key == Key(KEY) and key != Key(bytes(KEY_BYTES))
    with pytest.raises(TypeError):
        hash(key)
    assert key.tag(b"m", 4) == cmac(KEY, b"m", 4) and key.verify(b"m", cmac(KEY, b"m"))
    assert cmac(key, b"m") == cmac(KEY, b"m")


def test_a_key_refuses_material_that_is_not_16_bytes() -> None:
    with pytest.raises(ValueError, match="this one is 12"):
        Key(bytes(12))
    with pytest.raises(TypeError, match="not str"):
        Key("0123456789abcdef")  # type: ignore[arg-type]
