"""MAVLink framing owned by the link: UDP datagrams as message boundaries, bounded resync on streams.

pymavlink's parser is one byte stream per connection: a garbage byte 0xFD (a MAVLink 2
start marker, also the low byte of 765 cm) makes it wait for the bogus length that
follows, across datagrams and senders, and a checksum failure then skips the whole bogus
frame, good frames inside it included. Here each candidate frame is cut out by its
header and handed to pymavlink's ``MAVLink.decode`` (CRC, signature, payload); a frame
that fails (or has a message id the dialect does not know, so its checksum cannot be
checked) is reported once, as a ``BAD_DATA`` (or ``UNKNOWN_<id>``) message, and the search
resumes one byte after its start marker, so a good frame behind or inside garbage is
still found. Work per call is bounded (:data:`MAX_FAILED_FRAMES`).

On a signed link (a :class:`~controller.links.mavlink_signing.MavlinkSigning` given) every candidate frame
is checked by it before pymavlink sees it, and a frame that fails is a ``BAD_DATA`` with the check's reason
(``unsigned``, ``signature``, ``reflected``, ``replay``, ``old_timestamp``); a stream's timestamp moves only
when its frame verified and decoded.
"""

from __future__ import annotations

from typing import Any, Final

from pymavlink.dialects.v20 import common as mavlink2

from controller.links.mavlink_signing import MavlinkSigning

Message = Any
"""A pymavlink message object (``BAD_DATA`` included)."""

MAX_FRAME_LEN: Final = mavlink2.HEADER_LEN_V2 + 255 + 2 + mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN
"""280 bytes: the longest MAVLink 2 frame (signed, 255-byte payload)."""
MAX_FAILED_FRAMES: Final = 64
"""Failed candidate frames per datagram or feed before the rest of the input is dropped."""
_V1: Final = mavlink2.PROTOCOL_MARKER_V1
_V2: Final = mavlink2.PROTOCOL_MARKER_V2
_SIGNED: Final = mavlink2.MAVLINK_IFLAG_SIGNED
_HEADER_V1: Final[int] = mavlink2.HEADER_LEN_V1
_HEADER_V2: Final[int] = mavlink2.HEADER_LEN_V2
_SIGNATURE: Final[int] = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN
_NOT_A_FRAME: Final = (mavlink2.MAVLink_bad_data, mavlink2.MAVLink_unknown)
"""A failed candidate, or an unknown message id (no CRC extra to check it by): resync inside it."""


def _bad(data: bytes | bytearray, reason: str) -> Message:
    return mavlink2.MAVLink_bad_data(bytearray(data), reason)


class _Markers:
    """The next start marker at or after a position, each marker searched for once per occurrence (O(n) in all)."""

    def __init__(self, data: bytes) -> None:
        self._data = data
        self._next = {_V1: -1, _V2: -1}

    def after(self, pos: int) -> int:
        """Index of the next start marker at or after ``pos`` (``len(data)`` when there is none)."""
        for marker, index in self._next.items():
            if index < pos:
                found = self._data.find(marker, pos)
                self._next[marker] = found if found >= 0 else len(self._data)
        return min(self._next.values())


def _frame_length(data: bytes, start: int) -> int | None:
    """Length of the frame whose header starts at ``start``; None while the header is incomplete."""
    if data[start] == _V1:
        return _HEADER_V1 + data[start + 1] + 2 if start + 1 < len(data) else None
    if start + 2 >= len(data):
        return None
    signature = _SIGNATURE if data[start + 2] & _SIGNED else 0
    return _HEADER_V2 + data[start + 1] + 2 + signature


class MavlinkFramer:
    """Cuts frames out of datagrams or a byte stream and decodes them with ``mav`` (see the module docstring).

    * :meth:`datagram`: one UDP datagram on its own; nothing carries over to the next one, and a frame
      cut off by the datagram's end is ``"truncated"``.
    * :meth:`feed`: stream bytes (serial, TCP); an incomplete frame at the end waits for the next call,
      at most :data:`MAX_FRAME_LEN` bytes.

    After :data:`MAX_FAILED_FRAMES` failed candidates the rest of the input is dropped as one
    ``BAD_DATA``. BAD_DATA reasons are those :func:`controller.codecs.mavlink_codec.check_bad_data`
    classifies (``garbage``, ``checksum``, ``length``, ``truncated``, ``signature``, ``bad_data``, and on a
    signed link ``unsigned``, ``reflected``, ``replay``, ``old_timestamp``).
    """

    def __init__(self, mav: Any, signing: MavlinkSigning | None = None) -> None:
        """``mav``: a ``MAVLink`` object whose dialect decodes (without a secret key when ``signing`` checks)."""
        self._mav = mav
        self._signing = signing
        self._pending = b""

    def datagram(self, data: bytes) -> list[Message]:
        """Every message in one datagram, and a ``BAD_DATA`` for each piece that is not one."""
        out: list[Message] = []
        self._split(data, out, final=True)
        return out

    def feed(self, data: bytes) -> list[Message]:
        """Every message completed by ``data``; an incomplete frame at the end waits for more bytes."""
        buffered = self._pending + data
        out: list[Message] = []
        self._pending = buffered[self._split(buffered, out, final=False) :]
        return out

    def _split(self, data: bytes, out: list[Message], final: bool) -> int:
        """Append the messages of ``data`` to ``out``; return where an incomplete frame starts (or the end)."""
        pos, counted_until, failures, end = 0, 0, 0, len(data)
        markers = _Markers(data)
        while pos < end:
            start = markers.after(pos)
            if start > max(pos, counted_until):  # bytes inside a frame already reported are not garbage again
                out.append(_bad(data[max(pos, counted_until) : start], "Bad prefix"))
            if start == end:
                break
            length = _frame_length(data, start)
            if length is None or start + length > end:
                if not final:
                    return start
                message, length = _bad(data[start:], "truncated frame"), end - start
            else:
                message = self._decode(data[start : start + length])
            if not isinstance(message, _NOT_A_FRAME):
                out.append(message)
                pos = counted_until = start + length
                continue
            if start >= counted_until:  # a spurious header inside a reported frame is not counted twice
                out.append(message)
                failures += 1
                counted_until = start + length
            if failures >= MAX_FAILED_FRAMES:
                if counted_until < end:
                    out.append(_bad(data[counted_until:], "Bad prefix: resync limit"))
                break
            pos = start + 1
        return end

    def _decode(self, frame: bytes) -> Message:
        """The message in one candidate frame, or its ``BAD_DATA``."""
        if frame[0] == _V2 and frame[2] & ~_SIGNED:
            return _bad(frame, f"invalid incompat_flags 0x{frame[2]:x}")
        signing = self._signing
        if signing is None:
            return self._parse(frame)
        reason, stream, stamp = signing.check(frame)
        if reason is not None:
            return _bad(frame, reason)
        message = self._parse(frame)
        if not isinstance(message, _NOT_A_FRAME):
            signing.commit(stream, stamp)
        return message

    def _parse(self, frame: bytes) -> Message:
        try:
            return self._mav.decode(bytearray(frame))
        except mavlink2.MAVError as error:
            return _bad(frame, str(error.message))
