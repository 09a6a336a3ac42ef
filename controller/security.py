"""AES-CMAC, the message authentication code the secured links are built on, and the key that holds it.

:func:`cmac` is AES-128-CMAC (NIST SP 800-38B, RFC 4493) on ``cryptography``'s
:class:`~cryptography.hazmat.primitives.cmac.CMAC`, truncated to its first bytes as AUTOSAR SecOC
truncates a MAC to its most significant bits; :func:`verify` compares a received tag in constant time
(:func:`hmac.compare_digest`). ``export/c/src/pqlf_cmac.c`` is the same function for the firmware;
``tests/firmware/test_cmac.py`` holds the two equal byte for byte.

:class:`Key` is how a key travels through the program: it shows no byte of itself in a ``repr``, a
``str``, a log line or an exception, refuses to be pickled, and compares in constant time. Keys are
made and read by :mod:`controller.keys`; the threat model is ``docs/SECURITY.md``.
"""

from __future__ import annotations

import hmac
from typing import Final, NoReturn

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

KEY_BYTES: Final = 16
"""An AES-128 key."""
TAG_BYTES: Final = 16
"""A full CMAC tag (one AES block)."""


def _key_bytes(key: bytes | Key) -> bytes:
    if isinstance(key, Key):
        return key.material()
    if not isinstance(key, bytes | bytearray | memoryview):
        raise TypeError(f"a key is bytes or a Key, not {type(key).__name__}")
    if len(key) != KEY_BYTES:
        raise ValueError(f"an AES-128 key is {KEY_BYTES} bytes, this one is {len(key)}")
    return bytes(key)


def _check_length(length: int) -> int:
    if isinstance(length, bool) or not isinstance(length, int) or not 1 <= length <= TAG_BYTES:
        raise ValueError(f"a CMAC tag is 1..{TAG_BYTES} bytes long, not {length!r}")
    return length


def cmac(key: bytes | Key, message: bytes, length: int = TAG_BYTES) -> bytes:
    """The AES-128-CMAC of ``message`` under ``key``, truncated to its first ``length`` bytes (1..16).

    Raises :class:`ValueError` for a key that is not 16 bytes or a length outside 1..16 (the message
    names the lengths, never a key byte).
    """
    _check_length(length)
    mac = CMAC(algorithms.AES(_key_bytes(key)))
    mac.update(bytes(message))
    return mac.finalize()[:length]


def verify(key: bytes | Key, message: bytes, tag: bytes) -> bool:
    """Whether ``tag`` (1..16 bytes: a truncated CMAC is its first bytes) is ``message``'s under ``key``.

    The comparison takes a time independent of where the tags differ. A tag of any other length is
    refused (``False``), so an empty tag never passes. Never raises on what a wire may bring.
    """
    if not 1 <= len(tag) <= TAG_BYTES:
        return False
    return hmac.compare_digest(cmac(key, message, len(tag)), bytes(tag))


class Key:
    """A 16-byte AES-128 key that never shows itself.

    ``repr`` and ``str`` name where the key came from (a file name, or ``"memory"``) and its length,
    never its bytes; two keys compare equal in constant time; pickling and copying into another
    process are refused (a key goes into no artefact). :meth:`material` hands the bytes to whatever
    needs them (the C step's key setter, :func:`cmac`).
    """

    __slots__ = ("_material", "_source")

    def __init__(self, material: bytes, source: str = "memory") -> None:
        self._material = _key_bytes(material)
        self._source = str(source)

    @property
    def source(self) -> str:
        """Where the key was read from: a path, or ``"memory"``."""
        return self._source

    def material(self) -> bytes:
        """The 16 key bytes. Pass them on; never print, log or store them."""
        return self._material

    def tag(self, message: bytes, length: int = TAG_BYTES) -> bytes:
        """:func:`cmac` of ``message`` under this key."""
        return cmac(self._material, message, length)

    def verify(self, message: bytes, tag: bytes) -> bool:
        """:func:`verify` of ``tag`` for ``message`` under this key."""
        return verify(self._material, message, tag)

    def __repr__(self) -> str:
        return f"Key(source={self._source!r}, {KEY_BYTES} bytes not shown)"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Key):
            return NotImplemented
        return hmac.compare_digest(self._material, other._material)

    __hash__ = None  # type: ignore[assignment]  # a hash of the key would be a function of its bytes

    def __reduce__(self) -> NoReturn:
        raise TypeError("a Key is not pickled: keys go into no file but their own key file")

    def __format__(self, spec: str) -> str:
        return repr(self)
