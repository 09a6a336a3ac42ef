"""Raw units on the wire: what a robot→controller unit carries, how the bench damages it, and
what does not belong on a link at all (garbage, another node's traffic). Seeded, pure.

Shared by the fault injector (:mod:`hil.wire.faults`) and the fuzzer (:mod:`hil.fuzz`). The
generators take a ``random.Random`` and return one unit of their link: a ``can.Message``
(CAN) or bytes (serial stream, one MAVLink datagram).

* **garbage** — random bytes or frames that must fail the receiver's checks: CAN frames on
  any id (ours included) whose checksum never matches; random serial bytes; random or
  truncated MAVLink datagrams (a real packet cut short, random bytes after a 0xFD start).
* **foreign** — valid traffic of someone else: CAN frames of another node's id
  (:data:`FOREIGN_CAN_IDS`); NMEA 0183 sentences on the serial line (a GPS wired to the same
  port, another protocol); MAVLink messages of another system (:data:`FOREIGN_SYSID`).
"""

from __future__ import annotations

import random
from collections.abc import Hashable
from typing import Any, Final

import can
from pymavlink.dialects.v20 import common as mavlink2

from controller.codecs import can_codec, serial_codec
from controller.codecs.mavlink_codec import SONAR_OF
from controller.errors import FrameError
from controller.freshness import Freshness
from controller.link import Link
from controller.links import CanLink, MavlinkLink, SerialLink
from controller.links.serial_link import Chunk

FOREIGN_CAN_IDS: Final = (0x123, 0x7E8, 0x0F0)
"""Ids of another node on the bus (none is in ``controller/pqlf.dbc``)."""
FOREIGN_SYSID: Final = 42
"""A MAVLink system that is not the robot."""
_OWN_CAN_IDS: Final = tuple(
    can_codec.frame_id(name) for name in (*can_codec.SENSOR_FRAMES, *can_codec.CONTROLLER_FRAMES)
)
_OWN_SECURED_CAN_IDS: Final = tuple(frame_id + can_codec.SECURED_ID_OFFSET for frame_id in _OWN_CAN_IDS)
_MAX_DATAGRAM: Final = 280
"""Longest MAVLink 2 packet (signed, 255-byte payload)."""


def _bytes(rng: random.Random, size: int) -> bytes:
    return rng.randbytes(size)


# --- CAN ---------------------------------------------------------------------------------------


def can_garbage(rng: random.Random, secured: bool = False) -> can.Message:
    """A frame on one of our ids (or any 11-bit id) with random data and a checksum that fails.

    ``secured``: our ids are the secured ones (``*_SEC``, CAN FD frames of 16 bytes), as on a secured bus.
    """
    ids, size = (_OWN_SECURED_CAN_IDS, 16) if secured else (_OWN_CAN_IDS, 8)
    frame_id = rng.choice(ids) if rng.random() < 0.75 else rng.randrange(0x800)
    data = bytearray(_bytes(rng, size if rng.random() < 0.8 else rng.randrange(size + 1)))
    try:
        spec, _ = can_codec.check_frame(frame_id, bytes(data), keyed=secured)
    except FrameError:
        pass
    else:  # 1 in 256 random frames carries a valid CRC-8: break it, garbage must be garbage
        data[spec.checksum_byte] ^= 0xFF
    return can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=False, is_fd=len(data) > 8)


def can_foreign(rng: random.Random) -> can.Message:
    """Another node's frame: one of :data:`FOREIGN_CAN_IDS`, 8 random bytes."""
    return can.Message(arbitration_id=rng.choice(FOREIGN_CAN_IDS), data=_bytes(rng, 8), is_extended_id=False)


# --- serial ------------------------------------------------------------------------------------


def serial_garbage(rng: random.Random, size: int = 32) -> bytes:
    """``size`` random bytes (a valid frame needs sync, LEN, TYPE and CRC-16 right: < 1e-9)."""
    return _bytes(rng, size)


def nmea_sentence(rng: random.Random) -> bytes:
    """One NMEA 0183 GGA sentence with its checksum: another protocol on the same wire."""
    body = (
        f"GPGGA,{rng.randrange(240000):06d}.00,{rng.randrange(9000):04d}.{rng.randrange(1000):03d},N,"
        f"{rng.randrange(18000):05d}.{rng.randrange(1000):03d},E,1,{rng.randrange(4, 13):02d},0.9,"
        f"{rng.randrange(1000)}.{rng.randrange(10)},M,46.9,M,,"
    )
    check = 0
    for char in body.encode():
        check ^= char
    return f"${body}*{check:02X}\r\n".encode()


# --- MAVLink -----------------------------------------------------------------------------------


def mavlink_garbage(rng: random.Random, mav: mavlink2.MAVLink) -> bytes:
    """One bad datagram: a real packet truncated, a 0xFD start with random bytes, or plain noise."""
    pick = rng.random()
    if pick < 0.4:
        packet = bytes(_foreign_message(rng).pack(mav))
        return packet[: rng.randrange(1, len(packet))]
    size = rng.randrange(1, _MAX_DATAGRAM + 1)
    data = _bytes(rng, size)
    return (b"\xfd" + data[1:]) if pick < 0.7 else data


def mavlink_foreign(rng: random.Random, mav: mavlink2.MAVLink) -> bytes:
    """A valid datagram of another system (``mav``'s system id, :data:`FOREIGN_SYSID` by default)."""
    return bytes(_foreign_message(rng).pack(mav))


def foreign_mavlink(sysid: int = FOREIGN_SYSID, compid: int = 1) -> mavlink2.MAVLink:
    """A MAVLink 2 encoder of system ``sysid`` (for :func:`mavlink_foreign`, :func:`mavlink_garbage`)."""
    return mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)


_FOREIGN_MAV: Final = foreign_mavlink()
_GARBAGE_MAV: Final = foreign_mavlink(1, 1)
"""Truncated packets look like the robot's own (system 1): the parser cannot skip them by sender."""


def _foreign_message(rng: random.Random) -> mavlink2.MAVLink_message:
    kind = rng.randrange(4)
    ms = rng.randrange(2**32)
    if kind == 0:
        orientation = rng.choice((0, 2, 6))  # the robot's own sonars; 400-765 cm, above what the fuzzer's peer sends
        return mavlink2.MAVLink_distance_sensor_message(ms, 0, 765, rng.randrange(400, 766), 1, 0, orientation, 255)
    if kind == 1:
        return mavlink2.MAVLink_local_position_ned_message(ms, rng.uniform(-50, 50), rng.uniform(-50, 50), 0, 0, 0, 0)
    if kind == 2:
        return mavlink2.MAVLink_attitude_message(ms, 0, 0, rng.uniform(-3.14, 3.14), 0, 0, 0)
    return mavlink2.MAVLink_heartbeat_message(10, 8, 0, 0, 4, 3)


# --- what a raw unit carries -------------------------------------------------------------------

SONAR_NAMES: Final = ("left", "front", "right")
SENSOR_NAMES: Final = (*SONAR_NAMES, "position", "heading")
_MAVLINK_SENSOR_IDS: Final = {"sonar": 132, "position": 32, "heading": 30}
"""DISTANCE_SENSOR, LOCAL_POSITION_NED, ATTITUDE."""


_CAN_GROUPS: Final = {
    can_codec.frame_id(name) + offset: group
    for name, group in zip(can_codec.SENSOR_FRAMES, ("sonar", "position", "heading"), strict=True)
    for offset in (0, can_codec.SECURED_ID_OFFSET)
}
"""Sensor frame id → group, plain and secured (``*_SEC`` = plain id + 0x400)."""
_SERIAL_GROUPS: Final = {
    int(frame_type) | flag: group
    for frame_type, group in ((serial_codec.FrameType.SONAR, "sonar"), (serial_codec.FrameType.POSE, "pose"))
    for flag in (0, serial_codec.SECURED_FLAG)
}
"""Serial TYPE → group, plain and secured (TYPE | 0x40)."""


def frame_group(raw: Any) -> str:
    """Which sensor a robot→controller raw unit carries: ``sonar``, ``position``, ``heading``, ``pose``, ``other``."""
    if isinstance(raw, can.Message):
        return _CAN_GROUPS.get(raw.arbitration_id, "other")
    if isinstance(raw, Chunk):
        data = raw.data
        if isinstance(data, bytes) and len(data) > 3 and data[:2] == serial_codec.SYNC:
            return _SERIAL_GROUPS.get(data[3], "other")
        return "sonar" if raw.port in SONAR_NAMES else "other"
    msg_id = _mavlink_id(raw)
    for group, known in _MAVLINK_SENSOR_IDS.items():
        if msg_id == known:
            return group
    return "other"


def frame_key(raw: Any) -> Hashable:
    """What tells one sender's frames apart: CAN id, serial port and TYPE, MAVLink id and orientation."""
    if isinstance(raw, can.Message):
        return ("can", raw.arbitration_id)
    if isinstance(raw, Chunk):
        data = raw.data
        kind = data[3] if isinstance(data, bytes) and len(data) > 3 and data[:2] == serial_codec.SYNC else None
        return ("serial", raw.port, kind)
    return ("mavlink", _mavlink_id(raw), getattr(raw, "orientation", None))


def _mavlink_id(raw: Any) -> int | None:
    get = getattr(raw, "get_msgId", None)
    return None if get is None else get()


def carries(raw: Any, target: str) -> bool:
    """Whether ``raw`` carries ``target`` (a serial POSE frame carries position and heading)."""
    if target == "all":
        return True
    group = frame_group(raw)
    if target in SONAR_NAMES:
        target = "sonar"
    return group == target or (group == "pose" and target in ("position", "heading"))


def sensors_of(raw: Any, sent: frozenset[str]) -> frozenset[str]:
    """The sensors (of :data:`SENSOR_NAMES`) whose reading ``raw`` carries, of those ``sent`` this tick.

    A CAN or serial sonar frame carries every sonar that had a reading (the others go as
    "no measurement"); a MAVLink DISTANCE_SENSOR carries the sonar of its orientation.
    """
    group = frame_group(raw)
    if group == "sonar":
        if isinstance(raw, Chunk) and raw.port in SONAR_NAMES:
            return sent & {raw.port}
        sonar = SONAR_OF.get(getattr(raw, "orientation", None))
        names = set(SONAR_NAMES) if sonar is None else {SONAR_NAMES[int(sonar)]}
        return sent & names
    if group == "pose":
        return sent & {"position", "heading"}
    return sent & {group}


# --- how the bench damages a unit --------------------------------------------------------------


def _flip(data: bytes, rng: random.Random) -> bytes:
    if not data:
        return data
    buf = bytearray(data)
    buf[rng.randrange(len(buf))] ^= 1 << rng.randrange(8)
    return bytes(buf)


class _CorruptMavlink:
    """A MAVLink message that packs to its own bytes with one bit flipped."""

    def __init__(self, inner: Any, rng: random.Random) -> None:
        self.inner = inner
        self._rng = rng

    def get_msgId(self) -> int:  # pymavlink's name
        return int(self.inner.get_msgId())

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        return _flip(bytes(self.inner.pack(mav, force_mavlink1=force_mavlink1)), self._rng)


class RawDatagram:
    """Bytes that a pymavlink connection sends as they are (``mav.send`` packs them to themselves)."""

    def __init__(self, data: bytes) -> None:
        self.data = data

    def get_msgId(self) -> None:  # pymavlink's name: not a message of ours
        return None

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        return self.data


def corrupt(raw: Any, rng: random.Random) -> Any:
    """``raw`` with one bit flipped in its payload bytes (CAN data, serial frame, MAVLink packet)."""
    if isinstance(raw, can.Message):
        return can.Message(
            arbitration_id=raw.arbitration_id,
            data=_flip(bytes(raw.data), rng),
            is_extended_id=raw.is_extended_id,
        )
    if isinstance(raw, Chunk) and isinstance(raw.data, bytes):
        return Chunk(raw.port, _flip(raw.data, rng))
    if hasattr(raw, "pack"):
        return _CorruptMavlink(raw, rng)
    return raw


def noise_unit(link: Link[Any], kind: str, rng: random.Random) -> Any:
    """One ``garbage`` or ``foreign`` unit for the robot end ``link``, ready for its ``_send_raw``."""
    garbage = kind == "garbage"
    if isinstance(link, CanLink):
        return can_garbage(rng, link.key is not None) if garbage else can_foreign(rng)
    if isinstance(link, SerialLink):
        port = "main" if link.format == "binary" else "cmd"
        return Chunk(port, serial_garbage(rng) if garbage else nmea_sentence(rng))
    mav = _GARBAGE_MAV if garbage else _FOREIGN_MAV
    return RawDatagram(mavlink_garbage(rng, mav) if garbage else mavlink_foreign(rng, mav))


def restarted(link: Link[Any]) -> Link[Any]:
    """The robot end after its node rebooted: the same transport, counters and clocks from 0.

    A secured end keeps its key, and its freshness values come back from its store as after a crash
    (:meth:`~controller.freshness.Freshness.after_crash`): a secured receiver never resyncs to a counter
    restarted from 0 (docs/SECURITY.md), so a node that restarts its freshness value is locked out by
    design. MAVLink signing keeps its own state (the timestamp follows the clock).
    """
    store: Freshness | None = getattr(link, "freshness", None)
    fresh = None if store is None else store.after_crash()
    if isinstance(link, CanLink):
        return CanLink(link.bus, link.role, link.key, fresh)
    if isinstance(link, SerialLink):
        return SerialLink(link.ports, link.format, link.role, link.max_range_cm, key=link.key, freshness=fresh)
    if isinstance(link, MavlinkLink):
        return MavlinkLink(
            link.connection, link.role, link.peer_sysid, link.peer_compid, link.position, link.origin,
            link.period_ms, link.heartbeat_every, link.signing,
        )  # fmt: skip
    raise ValueError(f"cannot restart a {type(link).__name__}")
