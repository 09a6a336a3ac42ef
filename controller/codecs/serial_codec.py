"""Serial frames: MaxBotix-style ASCII per sonar, and the binary frame for everything else.

Pure functions and stream deframers; nothing here touches a port.

MaxBotix ASCII (one port per sonar, 9600 8N1; :mod:`controller.codecs.maxbotix_codec`, re-exported
here): ``R`` + digits + CR, in cm, inches or mm by model
(:data:`MAXBOTIX_MODELS`), converted to whole cm here, at the boundary. The binary frame (sync,
length, type, sequence number, payload, CRC-16/CCITT-FALSE) carries SONAR and POSE from the robot,
COMMAND and STATUS from the controller. Both layouts are set out in their sections below.

Rejection reasons (:class:`~controller.errors.FrameError` ``reason``): ``"garbage"``
(bytes outside any frame), ``"truncated"`` (a frame cut short), ``"length"`` (LEN too
large, wrong for its TYPE, or a MaxBotix reading with too many digits), ``"checksum"``,
``"unknown_type"``, ``"unexpected_type"`` (a frame for the other end), ``"field"`` (an
enumerated field outside its values), ``"range"`` (a number outside what it may be).
"""

from __future__ import annotations

import enum
import math
import struct
from collections import Counter
from dataclasses import dataclass
from typing import Final

from controller.codecs.common import (
    SensorBatch,
    check_range_cm,
    crc16_ccitt_false,
    sonar_readings,
    to_fixed,
    wrap_pi,
)

# the MaxBotix half lives in maxbotix_codec; re-exported so that the serial link and its callers see one codec
from controller.codecs.maxbotix_codec import DEFAULT_MAXBOTIX_MODEL as DEFAULT_MAXBOTIX_MODEL
from controller.codecs.maxbotix_codec import MAXBOTIX_MAX_CM as MAXBOTIX_MAX_CM
from controller.codecs.maxbotix_codec import MAXBOTIX_MODELS as MAXBOTIX_MODELS
from controller.codecs.maxbotix_codec import MaxbotixDeframer as MaxbotixDeframer
from controller.codecs.maxbotix_codec import MaxbotixModel as MaxbotixModel
from controller.codecs.maxbotix_codec import encode_maxbotix as encode_maxbotix
from controller.codecs.maxbotix_codec import maxbotix_model as maxbotix_model
from controller.codecs.maxbotix_codec import parse_maxbotix as parse_maxbotix
from controller.errors import FrameError
from controller.link import ControllerStatus, FaultFlag
from controller.messages import HeadingReading, Mode, PositionFix, Reading, SteeringCommand
from controller.security import Key
from controller.steering import NUM_CLASSES

# --- the binary frame ---------------------------------------------------------------------------
#
# Binary frame (little endian):
#
#     offset  size  field
#     0       2     sync 0xA5 0x5A
#     2       1     LEN, payload length (0..16)
#     3       1     TYPE
#     4       1     SEQ, per-type sequence number (wraps at 256)
#     5       LEN   payload
#     5+LEN   2     CRC-16/CCITT-FALSE over bytes 2 .. 4+LEN (LEN, TYPE, SEQ, payload)
#
#     TYPE  name     dir   LEN  payload
#     0x01  SONAR    R→C   6    left, front, right: uint16 cm (0xFFFF = no measurement)
#     0x02  POSE     R→C   11   flags uint8 (bit0 position, bit1 heading present),
#                               north int32 mm, east int32 mm, heading int16 (1e-4 rad, ±31416)
#     0x81  COMMAND  C→R   10   mode uint8, class uint8, steering int16 (0.01°, ±18000),
#                               speed int16 (mm/s), tick uint32; SEQ = tick mod 256
#     0x82  STATUS   C→R   10   mode uint8, faults uint8, rejected uint16, long loops uint16,
#                               tick uint32; SEQ = tick mod 256
#
# Secured frames (a key; docs/SECURITY.md): TYPE | 0x40 (0x41, 0x42, 0xC1, 0xC2), payload = the plain
# payload, FV bits 8..31 (uint24), then CMAC_8(LEN, TYPE, SEQ, plain payload, FV high); SEQ = FV bits
# 0..7 for every type (COMMAND and STATUS still carry the tick in their payload). LEN up to 22.

SYNC: Final = b"\xa5\x5a"
HEADER_LEN: Final = 5
CRC_LEN: Final = 2
MAX_PAYLOAD: Final = 16
SECURED_FLAG: Final = 0x40
"""TYPE bit of a secured frame."""
FV_HIGH_BYTES: Final = 3
MAC_BYTES: Final = 8
"""A secured frame's truncated MAC: 64 bits."""
SECURED_EXTRA: Final = FV_HIGH_BYTES + MAC_BYTES
MAX_SECURED_PAYLOAD: Final = 11 + SECURED_EXTRA
"""The largest payload a secured link takes (POSE_SEC)."""
FV_MODULUS: Final = 1 << 32

HEADING_SCALE: Final = 1e-4
"""Radians per count of the heading fields."""
HEADING_LIMIT: Final = 31416
"""Largest heading count (π rounded up)."""
STEERING_LIMIT: Final = 18000
"""Largest steering count (180.00°)."""
_ALL_FAULTS: Final = sum(int(flag) for flag in FaultFlag)
_MODES: Final = frozenset(int(mode) for mode in Mode)


class FrameType(enum.IntEnum):
    """The TYPE byte."""

    SONAR = 0x01
    POSE = 0x02
    COMMAND = 0x81
    STATUS = 0x82


_SONAR: Final = struct.Struct("<HHH")
_POSE: Final = struct.Struct("<Biih")
_COMMAND: Final = struct.Struct("<BBhhI")
_STATUS: Final = struct.Struct("<BBHHI")
PAYLOAD_LEN: Final = {
    FrameType.SONAR: _SONAR.size,
    FrameType.POSE: _POSE.size,
    FrameType.COMMAND: _COMMAND.size,
    FrameType.STATUS: _STATUS.size,
}
POSE_POSITION: Final = 0x01
POSE_HEADING: Final = 0x02


@dataclass(frozen=True, slots=True)
class BinaryFrame:
    """A frame whose sync, length and CRC are good; the payload is not yet checked."""

    type: int
    seq: int
    payload: bytes


def build_frame(frame_type: int, seq: int, payload: bytes, max_payload: int = MAX_PAYLOAD) -> bytes:
    """The bytes of one frame; raises ``ValueError`` for a bad type, seq or payload length."""
    if not 0 <= frame_type <= 0xFF or not 0 <= seq <= 0xFF:
        raise ValueError(f"type and seq must be bytes, got {frame_type}, {seq}")
    if len(payload) > max_payload:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {max_payload}")
    body = bytes((len(payload), frame_type, seq)) + payload
    return SYNC + body + crc16_ccitt_false(body).to_bytes(2, "little")


def build_secured_frame(key: Key, frame_type: int, fv: int, payload: bytes) -> bytes:
    """The secured frame (TYPE | 0x40) carrying plain ``payload`` with freshness value ``fv`` under ``key``."""
    fv %= FV_MODULUS
    secured_type, seq = frame_type | SECURED_FLAG, fv & 0xFF
    body = payload + (fv >> 8).to_bytes(FV_HIGH_BYTES, "little")
    header = bytes((len(body) + MAC_BYTES, secured_type, seq))
    return build_frame(secured_type, seq, body + key.tag(header + body, MAC_BYTES), MAX_SECURED_PAYLOAD)


def authenticate_frame(frame: BinaryFrame, key: Key) -> tuple[BinaryFrame, int]:
    """The plain frame a secured one carries, and its freshness value, once its MAC verifies.

    Raises :class:`FrameError`: ``"unknown_type"``, ``"unauthenticated"`` (a plain frame: no silent
    fallback), ``"length"`` (not the type's secured length), ``"mac"`` (nothing of the frame is used).
    """
    plain_type = frame.type & ~SECURED_FLAG
    kind = _frame_type(BinaryFrame(plain_type, frame.seq, b""))
    if not frame.type & SECURED_FLAG:
        raise FrameError("unauthenticated", f"{kind.name}: a plain frame on a secured link")
    if len(frame.payload) != PAYLOAD_LEN[kind] + SECURED_EXTRA:
        raise FrameError("length", f"{kind.name} secured payload of {len(frame.payload)} bytes")
    body, tag = frame.payload[:-MAC_BYTES], frame.payload[-MAC_BYTES:]
    if not key.verify(bytes((len(frame.payload), frame.type, frame.seq)) + body, tag):
        raise FrameError("mac", f"{kind.name}: the MAC does not verify")
    fv = frame.seq | int.from_bytes(body[-FV_HIGH_BYTES:], "little") << 8
    return BinaryFrame(plain_type, frame.seq, body[:-FV_HIGH_BYTES]), fv


def parse_frame(data: bytes, max_payload: int = MAX_PAYLOAD) -> BinaryFrame:
    """Check sync, length and CRC of exactly one frame.

    Raises :class:`FrameError`: ``"garbage"`` (no sync at the start), ``"truncated"``
    (shorter than its LEN says), ``"length"`` (LEN above ``max_payload``: 16, 22 on a secured
    link; or bytes after the CRC), ``"checksum"``.
    """
    if not data or not SYNC.startswith(data[:2]):
        raise FrameError("garbage", "no sync at the start of the frame")
    if len(data) < 3:
        raise FrameError("truncated", f"{len(data)} bytes, no length")
    length = data[2]
    if length > max_payload:
        raise FrameError("length", f"LEN {length} exceeds {max_payload}")
    total = HEADER_LEN + length + CRC_LEN
    if len(data) < total:
        raise FrameError("truncated", f"{len(data)} of {total} bytes")
    if len(data) > total:
        raise FrameError("length", f"{len(data)} bytes, LEN says {total}")
    body = data[2 : total - CRC_LEN]
    if crc16_ccitt_false(body) != int.from_bytes(data[total - CRC_LEN : total], "little"):
        raise FrameError("checksum", "CRC-16 mismatch")
    return BinaryFrame(data[3], data[4], bytes(data[HEADER_LEN : total - CRC_LEN]))


def _payload(frame: BinaryFrame, expected: FrameType) -> bytes:
    if len(frame.payload) != PAYLOAD_LEN[expected]:
        raise FrameError("length", f"{expected.name} payload of {len(frame.payload)} bytes")
    return frame.payload


def _frame_type(frame: BinaryFrame) -> FrameType:
    try:
        return FrameType(frame.type)
    except ValueError:
        raise FrameError("unknown_type", f"type 0x{frame.type:02x}") from None


# --- robot → controller: sonar ranges and pose ------------------------------------------------------


def _frame(frame_type: FrameType, seq: int, payload: bytes, key: Key | None) -> bytes:
    """A plain frame, or with ``key`` the secured one, where ``seq`` is the full freshness value."""
    if key is None:
        return build_frame(frame_type, seq, payload)
    return build_secured_frame(key, frame_type, seq, payload)


def encode_sonar_frame(ranges_cm: tuple[int, int, int], seq: int, key: Key | None = None) -> bytes:
    """A SONAR frame (SONAR_SEC with ``key``, ``seq`` the FV); raises ``ValueError`` for a range outside 0..65535."""
    left, front, right = (check_range_cm(r) for r in ranges_cm)
    return _frame(FrameType.SONAR, seq, _SONAR.pack(left, front, right), key)


def encode_pose_frame(
    position: PositionFix | None, heading: HeadingReading | None, seq: int, key: Key | None = None
) -> bytes:
    """A POSE frame with whichever of position and heading is given (POSE_SEC with ``key``, ``seq`` the FV).

    Raises ``ValueError`` when both are missing or a value is not finite or does not fit
    (positions beyond ±2147 km). The heading is wrapped to (-π, π] first.
    """
    if position is None and heading is None:
        raise ValueError("a POSE frame needs a position or a heading")
    flags, north, east, yaw = 0, 0, 0, 0
    if position is not None:
        flags |= POSE_POSITION
        north = to_fixed(position.north_m, 1e-3, -(2**31), 2**31 - 1, "north")
        east = to_fixed(position.east_m, 1e-3, -(2**31), 2**31 - 1, "east")
    if heading is not None:
        flags |= POSE_HEADING
        if not math.isfinite(heading.heading_rad):
            raise ValueError(f"heading must be finite, got {heading.heading_rad!r}")
        yaw = to_fixed(wrap_pi(heading.heading_rad), HEADING_SCALE, -HEADING_LIMIT, HEADING_LIMIT, "heading")
    return _frame(FrameType.POSE, seq, _POSE.pack(flags, north, east, yaw), key)


def encode_sensor_frames(batch: SensorBatch, seq_sonar: int, seq_pose: int, key: Key | None = None) -> list[bytes]:
    """The SONAR and POSE frames for ``batch`` (a missing sonar goes as 0xFFFF); may be empty."""
    frames = []
    if batch.has_ranges:
        frames.append(encode_sonar_frame(batch.ranges_or_invalid(), seq_sonar, key))
    if batch.position is not None or batch.heading is not None:
        frames.append(encode_pose_frame(batch.position, batch.heading, seq_pose, key))
    return frames


def decode_sensor_frame(frame: BinaryFrame, events: Counter[str] | None = None) -> list[Reading]:
    """The readings of a SONAR or POSE frame.

    Raises :class:`FrameError`: ``"unknown_type"``, ``"unexpected_type"`` (COMMAND or
    STATUS), ``"length"``, ``"field"`` (unknown POSE flags), ``"range"`` (heading beyond ±π).
    """
    kind = _frame_type(frame)
    if kind is FrameType.SONAR:
        return sonar_readings(_SONAR.unpack(_payload(frame, kind)), events)
    if kind is FrameType.POSE:
        return _decode_pose(_payload(frame, kind))
    raise FrameError("unexpected_type", f"{kind.name} frame sent to the controller")


def _decode_pose(payload: bytes) -> list[Reading]:
    flags, north, east, yaw = _POSE.unpack(payload)
    if flags & ~(POSE_POSITION | POSE_HEADING) or not flags:
        raise FrameError("field", f"POSE flags 0x{flags:02x}")
    if not -HEADING_LIMIT <= yaw <= HEADING_LIMIT:
        raise FrameError("range", f"heading count {yaw} beyond ±π")
    readings: list[Reading] = []
    if flags & POSE_POSITION:
        readings.append(PositionFix(north / 1000, east / 1000))
    if flags & POSE_HEADING:
        readings.append(HeadingReading(yaw / 10000))
    return readings


# --- controller → robot: command and status ---------------------------------------------------------


def encode_command_frame(command: SteeringCommand, key: Key | None = None, fv: int = 0) -> bytes:
    """The COMMAND frame of ``command`` (COMMAND_SEC with ``key`` and freshness value ``fv``).

    Raises ``ValueError`` for a value the frame cannot carry.
    """
    mode, class_id, tick = _check_header_fields(command.mode, command.class_id, command.tick)
    steering = to_fixed(command.steering_deg, 0.01, -STEERING_LIMIT, STEERING_LIMIT, "steering")
    speed = to_fixed(command.speed_mps, 1e-3, -(2**15), 2**15 - 1, "speed")
    payload = _COMMAND.pack(mode, class_id, steering, speed, tick)
    return _frame(FrameType.COMMAND, tick & 0xFF if key is None else fv, payload, key)


def encode_status_frame(status: ControllerStatus, key: Key | None = None, fv: int = 0) -> bytes:
    """The STATUS frame (STATUS_SEC with ``key`` and ``fv``); counters saturate at 65535.

    Raises ``ValueError`` for a bad mode or tick.
    """
    mode, _, tick = _check_header_fields(status.mode, 0, status.tick)
    rejected = min(max(status.rejected_frames, 0), 0xFFFF)
    long_loops = min(max(status.long_loops, 0), 0xFFFF)
    payload = _STATUS.pack(mode, int(status.faults) & 0xFF, rejected, long_loops, tick)
    return _frame(FrameType.STATUS, tick & 0xFF if key is None else fv, payload, key)


def _check_header_fields(mode: int, class_id: int, tick: int) -> tuple[int, int, int]:
    if int(mode) not in _MODES:
        raise ValueError(f"unknown mode {mode!r}")
    if not 0 <= class_id < NUM_CLASSES:
        raise ValueError(f"class id {class_id} outside 0..{NUM_CLASSES - 1}")
    if not 0 <= tick <= 0xFFFFFFFF:
        raise ValueError(f"tick {tick} outside uint32")
    return int(mode), class_id, tick


def decode_controller_frame(frame: BinaryFrame, secured: bool = False) -> SteeringCommand | ControllerStatus:
    """The command or status in a frame sent by the controller (robot side).

    Raises :class:`FrameError`: ``"unknown_type"``, ``"unexpected_type"`` (SONAR, POSE),
    ``"length"``, ``"field"`` (mode, class, fault bits, SEQ not the tick's low byte unless
    ``secured``: there SEQ is the freshness value's), ``"range"`` (steering beyond ±180°).
    """
    kind = _frame_type(frame)
    if kind is FrameType.COMMAND:
        mode, class_id, steering, speed, tick = _COMMAND.unpack(_payload(frame, kind))
        _check_wire_header(frame, mode, class_id, tick, secured)
        if not -STEERING_LIMIT <= steering <= STEERING_LIMIT:
            raise FrameError("range", f"steering count {steering} beyond ±180°")
        return SteeringCommand(tick, Mode(mode), class_id, steering / 100, speed / 1000)
    if kind is FrameType.STATUS:
        mode, faults, rejected, long_loops, tick = _STATUS.unpack(_payload(frame, kind))
        _check_wire_header(frame, mode, 0, tick, secured)
        if faults & ~_ALL_FAULTS:
            raise FrameError("field", f"fault bits 0x{faults:02x}")
        return ControllerStatus(tick, Mode(mode), FaultFlag(faults), rejected, long_loops)
    raise FrameError("unexpected_type", f"{kind.name} frame sent to the robot")


def _check_wire_header(frame: BinaryFrame, mode: int, class_id: int, tick: int, secured: bool = False) -> None:
    if mode not in _MODES:
        raise FrameError("field", f"mode {mode}")
    if not 0 <= class_id < NUM_CLASSES:
        raise FrameError("field", f"class {class_id}")
    if not secured and frame.seq != tick & 0xFF:
        raise FrameError("field", f"SEQ {frame.seq} is not the low byte of tick {tick}")


# --- the binary stream ------------------------------------------------------------------------------


class BinaryDeframer:
    """Cuts a byte stream into frames; bytes may arrive split or merged.

    :meth:`feed` returns, in stream order, good frames (as :class:`BinaryFrame`) and the
    :class:`FrameError` of everything else: ``"garbage"`` for bytes outside any frame (one
    error per run), ``"length"`` for a LEN above the largest (16; 22 secured: the sync is dropped and the search goes
    on), ``"checksum"`` for a complete frame with a bad CRC, ``"truncated"`` for a frame cut
    short — detected either because a CRC failed and a new sync starts inside it (the
    search resumes there, so the frame after a truncated one is not lost), or because a
    partial frame got no byte at all during one :meth:`feed` (an empty feed: one poll
    period with nothing new). Never raises.
    """

    def __init__(self, max_payload: int = MAX_PAYLOAD) -> None:
        self._buf = bytearray()
        self.max_payload = max_payload
        """The largest LEN taken: 16, or 22 on a secured link (:data:`MAX_SECURED_PAYLOAD`)."""

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[BinaryFrame | FrameError]:
        """Add ``data`` (possibly empty) and return what became complete; see the class docstring."""
        if not data:
            return self._flush()
        self._buf += data
        out: list[BinaryFrame | FrameError] = []
        while self._step(out):
            pass
        return out

    def _flush(self) -> list[BinaryFrame | FrameError]:
        if not self._buf:
            return []
        size = len(self._buf)
        self._buf.clear()
        return [FrameError("truncated", f"{size} bytes and then silence")]

    def _resync_on_complete_frame(self, out: list[BinaryFrame | FrameError]) -> bool:
        """While waiting for a long frame: a cut header whose LEN came from garbage must not swallow
        a complete, valid frame that starts after it. True when it resynchronised there."""
        buf = self._buf
        resync = buf.find(SYNC, 2)
        while resync > 0:
            if len(buf) - resync >= HEADER_LEN + CRC_LEN and buf[resync + 2] <= self.max_payload:
                end = resync + HEADER_LEN + buf[resync + 2] + CRC_LEN
                if end <= len(buf):
                    try:
                        parse_frame(bytes(buf[resync:end]), self.max_payload)
                    except FrameError:
                        pass
                    else:
                        out.append(FrameError("truncated", f"new sync after {resync} bytes"))
                        del buf[:resync]
                        return True
            resync = buf.find(SYNC, resync + 1)
        return False

    def _step(self, out: list[BinaryFrame | FrameError]) -> bool:
        """Consume one item from the buffer into ``out``; False when more bytes are needed."""
        buf = self._buf
        start = buf.find(SYNC)
        if start < 0:
            keep = 1 if buf.endswith(SYNC[:1]) else 0
            if len(buf) > keep:
                out.append(FrameError("garbage", f"{len(buf) - keep} bytes without sync"))
                del buf[: len(buf) - keep]
            return False
        if start > 0:
            out.append(FrameError("garbage", f"{start} bytes before sync"))
            del buf[:start]
        if len(buf) < 3:
            return False
        if buf[2] > self.max_payload:
            if buf[2] == SYNC[0] and len(buf) < 4:
                return False  # maybe a new sync: wait for its second byte
            if buf[2:4] == SYNC:
                out.append(FrameError("truncated", "a new sync right after the sync"))
            else:
                out.append(FrameError("length", f"LEN {buf[2]} exceeds {self.max_payload}"))
            del buf[:2]
            return True
        total = HEADER_LEN + buf[2] + CRC_LEN
        if len(buf) < total:
            return self._resync_on_complete_frame(out)
        try:
            out.append(parse_frame(bytes(buf[:total]), self.max_payload))
        except FrameError as error:
            resync = buf.find(SYNC, 2, total + 1)  # a sync starting inside this frame
            if resync > 0:
                out.append(FrameError("truncated", f"new sync after {resync} bytes"))
                del buf[:resync]
                return True
            out.append(error)
            if buf[total - 1] == SYNC[0] and len(buf) == total:
                del buf[: total - 1]  # its last byte may start the next sync
                return True
        del buf[:total]
        return True
