"""A bounded, seeded fuzzer of every decoder and every link's receive path: 0 escapes or it fails.

``python -m hil.fuzz --inputs 1000000 --json build/fuzz/fuzz.json`` (``make fuzz``). Targets: the decoders
(CAN, binary serial, MaxBotix ASCII, MAVLink) and the links as the controller opens them (python-can
``virtual``, pyserial ``loop://``, MAVLink ``udpin`` on 127.0.0.1). An input is one CAN frame, serial chunk
or datagram: valid frames, mutations of them, another node's traffic (:mod:`hil.wire.units`) and garbage,
interleaved; every generator is seeded by (seed, target).

An **escape** is an exception out of a decoder or a poll, an accepted frame that fails the fuzzer's own
re-check (id, DLC, CRC, counter, sender, length), readings that differ from what the accepted frame carries,
a buffer above its bound, or counters that do not add up. Lost valid frames are availability, not safety:
reported as ``lost``. docs/HIL.md describes the targets and counters in full.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import random
import select
import socket
import sys
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Final, TypeVar, cast

import can
from pymavlink.dialects.v20 import common as mavlink2

from controller.cli_args import HelpFormatter, bounded_int, output_file
from controller.codecs import can_codec, serial_codec
from controller.codecs.common import CounterCheck, SensorBatch, crc8_sae_j1850, crc16_ccitt_false
from controller.codecs.mavlink_codec import MavlinkSensorDecoder, encode_sensor_messages
from controller.errors import FrameError
from controller.files import write_json_atomic
from controller.keys import random_key
from controller.links import open_link
from controller.links.mavlink_framing import MavlinkFramer
from controller.links.mavlink_signing import LINK_IDS, MavlinkSigning, frame_stream, secret_key, wall_timestamp
from controller.messages import HeadingReading, PositionFix
from controller.security import Key
from hil.wire.units import can_foreign, can_garbage, foreign_mavlink, mavlink_foreign, nmea_sentence

_SERIAL_MAX_FRAME: Final = serial_codec.HEADER_LEN + serial_codec.MAX_PAYLOAD + serial_codec.CRC_LEN
"""The longest binary serial frame: a deframer never needs to hold more."""
_SERIAL_MAX_SECURED_FRAME: Final = serial_codec.HEADER_LEN + serial_codec.MAX_SECURED_PAYLOAD + serial_codec.CRC_LEN

DECODERS: Final = ("can", "serial-binary", "serial-ascii", "mavlink", "can-sec", "serial-sec", "mavlink-sign")
LINKS: Final = ("can-link", "serial-link", "mavlink-link", "can-sec-link", "serial-sec-link")
TARGETS: Final = (*DECODERS, *LINKS)
BATCH: Final = 64  # inputs sent to a link between two polls
_SENSOR_IDS: Final = frozenset(can_codec.frame_id(name) for name in can_codec.SENSOR_FRAMES)
_SECURED_LAYOUTS: Final = {
    can_codec.frame_id(name + can_codec.SECURED_SUFFIX): can_codec.frame(name + can_codec.SECURED_SUFFIX)
    for name in can_codec.SENSOR_FRAMES
}
_SECURED_IDS: Final = frozenset(_SECURED_LAYOUTS)
_REPLAYS: Final = 64
"""Authentic frames kept for replay: the last ones sent."""
_DB: Final = can_codec.database()
_MAV_PEER_MAX_CM: Final = 400  # peer ranges below, foreign ones above: a foreign reading shows in the values
_MAV_SENSORS: Final = frozenset({"DISTANCE_SENSOR", "LOCAL_POSITION_NED", "ATTITUDE"})


@dataclass
class Result:
    """What one target did: inputs, accepted, rejected by reason, escapes (with the first few)."""

    target: str
    inputs: int = 0
    accepted: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    escapes: int = 0
    collisions: int = 0
    lost: int = 0
    max_buffer: int = 0
    seconds: float = 0.0
    examples: list[str] = field(default_factory=list)

    def escape(self, what: str) -> None:
        self.escapes += 1
        if len(self.examples) < 5:
            self.examples.append(what)

    def to_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if k != "rejected"}
        out["rejected"] = dict(sorted(self.rejected.items()))
        out["inputs_per_s"] = round(self.inputs / self.seconds) if self.seconds else None
        return out


T = TypeVar("T")


def _decode_or_count(result: Result, decode: Callable[[], T], where: str = "") -> T | None:
    """``decode()``, or None after counting its :class:`FrameError` as a rejection or anything else as an escape."""
    try:
        return decode()
    except FrameError as error:
        result.rejected[error.reason] += 1
    except Exception as error:  # an escape, whatever it is
        result.escape(f"{type(error).__name__}: {error}{where}")
    return None


def _rng(seed: int, target: str) -> random.Random:
    return random.Random(f"{seed}:{target}")


def _mutate(data: bytes, rng: random.Random) -> bytes:
    """``data`` with one random damage: bits flipped, a byte replaced, cut, extended or shuffled."""
    buf = bytearray(data)
    pick = rng.randrange(6)
    if not buf or pick == 0:
        return bytes(buf + rng.randbytes(rng.randrange(1, 8)))
    if pick == 1:
        for _ in range(rng.randrange(1, 4)):
            buf[rng.randrange(len(buf))] ^= 1 << rng.randrange(8)
    elif pick == 2:
        buf[rng.randrange(len(buf))] = rng.randrange(256)
    elif pick == 3:
        del buf[rng.randrange(len(buf)) :]
    elif pick == 4:
        i = rng.randrange(len(buf))
        buf[i:i] = rng.randbytes(rng.randrange(1, 4))
    else:
        i, j = rng.randrange(len(buf)), rng.randrange(len(buf))
        buf[i], buf[j] = buf[j], buf[i]
    return bytes(buf)


def _batch(rng: random.Random) -> SensorBatch:
    ranges = tuple(rng.choice((rng.randrange(0, 766), 0xFFFF)) if rng.random() < 0.05 else rng.randrange(766)
                   for _ in range(3))  # fmt: skip
    position = PositionFix(round(rng.uniform(-50, 50), 3), round(rng.uniform(-50, 50), 3))
    return SensorBatch(ranges, position, HeadingReading(round(rng.uniform(-3.14, 3.14), 4)))  # type: ignore[arg-type]


# --- CAN -----------------------------------------------------------------------------------------


def can_inputs(rng: random.Random) -> Iterator[can.Message]:
    """Valid sensor frames (alive counters going on), their mutations, foreign ids and garbage."""
    encoder = can_codec.CanSensorEncoder()
    pool: list[tuple[int, bytes]] = []
    while True:
        if not pool:
            pool = encoder.encode(_batch(rng))
        pick = rng.random()
        if pick < 0.4:
            frame_id, data = pool.pop(0)
            yield can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
        elif pick < 0.75:
            frame_id, data = pool.pop(0)
            yield _mutate_can(frame_id, data, rng)
        elif pick < 0.9:
            yield can_foreign(rng)
        else:
            yield can.Message(arbitration_id=rng.randrange(0x800), data=rng.randbytes(rng.randrange(9)),
                              is_extended_id=False)  # fmt: skip


def _mutate_can(frame_id: int, data: bytes, rng: random.Random) -> can.Message:
    pick = rng.randrange(8)
    if pick == 0:
        return can.Message(arbitration_id=frame_id, data=data, is_extended_id=True)
    if pick == 1:
        return can.Message(arbitration_id=frame_id, is_remote_frame=True, dlc=8, is_extended_id=False)
    if pick == 2:
        return can.Message(arbitration_id=frame_id ^ (1 << rng.randrange(11)), data=data, is_extended_id=False)
    if pick == 3:  # the same frame again: a repeated alive counter
        return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
    return can.Message(arbitration_id=frame_id, data=_mutate(data, rng)[:8], is_extended_id=False)


class CanOracle:
    """The fuzzer's own checks of an accepted CAN frame (not the codec's code)."""

    def __init__(self) -> None:
        self._alive: dict[int, int] = {}

    def check(self, msg: can.Message, readings: list[Any]) -> str | None:
        data = bytes(msg.data)
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.arbitration_id not in _SENSOR_IDS:
            return f"accepted a frame it must not: {msg}"
        body = msg.arbitration_id.to_bytes(2, "little") + data[:7]
        if len(data) != 8 or crc8_sae_j1850(body) != data[7]:
            return f"accepted a frame whose CRC-8 fails: {msg}"
        if self._alive.get(msg.arbitration_id) == data[6]:
            return f"accepted a repeated alive counter: {msg}"
        self._alive[msg.arbitration_id] = data[6]
        decoded = _DB.decode_message(msg.arbitration_id, data, decode_choices=False)  # 0xFFFF has a value name
        if _can_values(readings) != _cantools_values(msg.arbitration_id, cast(dict[str, Any], decoded)):
            return f"readings {readings} differ from cantools {decoded}"
        return None


def _can_values(readings: list[Any]) -> list[float]:
    fields = ("range_cm", "north_m", "east_m", "heading_rad")
    return [round(float(getattr(r, f)), 6) for r in readings for f in fields if hasattr(r, f)]


def _cantools_values(frame_id: int, decoded: dict[str, Any]) -> list[float]:
    name = _DB.get_message_by_frame_id(frame_id).name.removesuffix(can_codec.SECURED_SUFFIX)
    keys = {"SONAR_RANGES": ("Left", "Front", "Right"), "POSITION": ("North", "East"), "HEADING": ("Heading",)}[name]
    return [round(float(decoded[k]), 6) for k in keys]


def fuzz_can(n: int, seed: int) -> Result:
    result, decoder, oracle = Result("can"), can_codec.CanSensorDecoder(), CanOracle()
    for msg in _take(can_inputs(_rng(seed, "can")), n):
        result.inputs += 1
        decode = partial(decoder.decode, msg.arbitration_id, msg.data, is_extended=msg.is_extended_id,
                         is_remote=msg.is_remote_frame, is_error=msg.is_error_frame)  # fmt: skip
        readings = _decode_or_count(result, decode, f" on {msg}")
        if readings is None:
            continue
        result.accepted += 1
        problem = oracle.check(msg, readings)
        if problem:
            result.escape(problem)
    return result


def _take(source: Iterator[Any], n: int) -> Iterator[Any]:
    return itertools.islice(source, n)


# --- serial ---------------------------------------------------------------------------------------


def serial_stream(rng: random.Random, originals: dict[bytes, int]) -> Iterator[bytes]:
    """Chunks (1–64 bytes) of a stream of valid frames, their mutations, NMEA sentences and garbage.

    ``originals`` collects every valid frame generated, mutated or not (bytes → its count).
    """
    seq = Counter[int]()
    pending = bytearray()
    while True:
        while len(pending) < 64:
            pick = rng.random()
            batch = _batch(rng)
            frames = serial_codec.encode_sensor_frames(batch, seq[1] % 256, seq[2] % 256)
            seq.update((1, 2))
            for frame in frames:  # a mutation may leave a frame whole (bytes added after it)
                originals[frame] = originals.get(frame, 0) + 1
            if pick < 0.5:
                pending += b"".join(frames)
            elif pick < 0.8:
                pending += _mutate(rng.choice(frames), rng)
            elif pick < 0.9:
                pending += nmea_sentence(rng)
            else:
                pending += rng.randbytes(rng.randrange(1, 24))
        size = rng.randrange(1, 65)
        yield bytes(pending[:size])
        del pending[:size]


def _check_binary(frame: serial_codec.BinaryFrame, originals: dict[bytes, int], result: Result) -> str | None:
    payload = bytes(frame.payload)
    if len(payload) != cast(dict[int, int], serial_codec.PAYLOAD_LEN).get(frame.type, -1):
        return f"accepted a frame of TYPE {frame.type} with {len(payload)} payload bytes"
    header = bytes((len(payload), frame.type, frame.seq))
    wire = serial_codec.SYNC + header + payload + crc16_ccitt_false(header + payload).to_bytes(2, "little")
    if wire not in originals:
        result.collisions += 1  # passed the CRC-16 by chance: a valid frame, not an escape
    return None


def fuzz_serial_binary(n: int, seed: int) -> Result:
    result, deframer = Result("serial-binary"), serial_codec.BinaryDeframer()
    originals: dict[bytes, int] = {}
    for chunk in _take(serial_stream(_rng(seed, "serial-binary"), originals), n):
        result.inputs += 1
        _feed_binary(deframer.feed(chunk), originals, result)
        result.max_buffer = max(result.max_buffer, deframer.pending)
        if deframer.pending > _SERIAL_MAX_FRAME:
            result.escape(f"deframer holds {deframer.pending} bytes")
    return result


def _feed_binary(items: list[Any], originals: dict[bytes, int], result: Result) -> int:
    readings = 0
    for item in items:
        if isinstance(item, FrameError):
            result.rejected[item.reason] += 1
            continue
        decoded = _decode_or_count(result, partial(serial_codec.decode_sensor_frame, item))
        if decoded is None:
            continue
        result.accepted += 1
        readings += len(decoded)
        problem = _check_binary(item, originals, result)
        if problem:
            result.escape(problem)
    return readings


def ascii_stream(rng: random.Random) -> Iterator[bytes]:
    """Chunks (1–16 bytes) of MaxBotix readings, their mutations and garbage."""
    pending = bytearray()
    while True:
        while len(pending) < 16:
            token = b"R%03d\r" % rng.randrange(766)
            pick = rng.random()
            pending += token if pick < 0.6 else _mutate(token, rng) if pick < 0.9 else rng.randbytes(rng.randrange(9))
        size = rng.randrange(1, 17)
        yield bytes(pending[:size])
        del pending[:size]


def fuzz_serial_ascii(n: int, seed: int) -> Result:
    result, deframer = Result("serial-ascii"), serial_codec.MaxbotixDeframer()
    for chunk in _take(ascii_stream(_rng(seed, "serial-ascii")), n):
        result.inputs += 1
        for item in deframer.feed(chunk):
            try:
                if isinstance(item, FrameError):
                    raise item
                value = serial_codec.parse_maxbotix(item)
            except FrameError as error:
                result.rejected[error.reason] += 1
                continue
            except Exception as error:  # an escape, whatever it is
                result.escape(f"{type(error).__name__}: {error}")
                continue
            result.accepted += 1
            token = bytes(item)
            if not (len(token) == 5 and token[:1] == b"R" and token[1:4].isdigit() and token[4:] == b"\r"):
                result.escape(f"accepted {token!r}")
            elif int(token[1:4]) != value:
                result.escape(f"{token!r} read as {value}")
        result.max_buffer = max(result.max_buffer, deframer.pending)
        if deframer.pending > 16:
            result.escape(f"deframer holds {deframer.pending} bytes")
    return result


# --- MAVLink --------------------------------------------------------------------------------------


def mavlink_inputs(rng: random.Random, originals: set[bytes]) -> Iterator[tuple[bytes, bool]]:
    """``(datagram, from_peer)``: the peer's valid messages (ranges < 400 cm), their mutations,
    truncated and joined packets, system 42's traffic (from another sender) and garbage."""
    peer, foreign = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1), foreign_mavlink()
    time_ms = 0
    pool: list[bytes] = []
    while True:
        if not pool:
            time_ms += 100
            batch = _batch(rng)
            ranges = tuple(None if r is None else r % _MAV_PEER_MAX_CM for r in batch.ranges_cm)
            batch = SensorBatch(ranges, batch.position, batch.heading)  # type: ignore[arg-type]
            pool = [bytes(msg.pack(peer)) for msg in encode_sensor_messages(batch, time_ms)]
            originals.update(pool)  # a mutation may leave a packet whole (bytes added after it)
            peer.seq = (peer.seq + 1) % 256
        pick = rng.random()
        if pick < 0.4:
            yield pool.pop(0), True
        elif pick < 0.7:
            yield _mutate(pool.pop(0), rng), True
        elif pick < 0.85:
            yield mavlink_foreign(rng, foreign), False
        else:
            yield (b"\xfd" if rng.random() < 0.5 else b"") + rng.randbytes(rng.randrange(1, 64)), True


class MavlinkOracle:
    """The fuzzer's own checks of an accepted MAVLink message."""

    def __init__(self, originals: set[bytes]) -> None:
        self.originals = originals

    def check(self, msg: Any, readings: list[Any], result: Result) -> str | None:
        if msg.get_srcSystem() != 1 or msg.get_type() not in _MAV_SENSORS:
            return f"accepted {msg.get_type()} of system {msg.get_srcSystem()}"
        if any(getattr(r, "range_cm", 0) >= _MAV_PEER_MAX_CM and r.range_cm != 0xFFFF for r in readings):
            return f"accepted a foreign range {readings}"
        if bytes(msg.get_msgbuf()) not in self.originals:
            result.collisions += 1
        return None


def fuzz_mavlink(n: int, seed: int) -> Result:
    """Datagrams through the controller's own MAVLink path: each framed on its own, then decoded."""
    result, originals = Result("mavlink"), set[bytes]()
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    framer, decoder, oracle = MavlinkFramer(mav), MavlinkSensorDecoder(1), MavlinkOracle(originals)
    valid = 0
    for datagram, from_peer in _take(mavlink_inputs(_rng(seed, "mavlink"), originals), n):
        result.inputs += 1
        valid += from_peer and datagram in originals
        try:
            messages = framer.datagram(datagram)
        except Exception as error:  # an escape, whatever it is
            result.escape(f"framer: {type(error).__name__}: {error}")
            continue
        _decode_mavlink(messages, decoder, oracle, result)
    result.lost = max(0, valid - result.accepted)
    return result


def _decode_mavlink(messages: list[Any], decoder: MavlinkSensorDecoder, oracle: MavlinkOracle, result: Result) -> int:
    readings = 0
    for msg in messages:
        decoded = _decode_or_count(result, partial(decoder.decode, msg))
        if not decoded:
            continue
        result.accepted += 1
        readings += len(decoded)
        problem = oracle.check(msg, decoded, result)
        if problem:
            result.escape(problem)
    return readings


# --- the links ------------------------------------------------------------------------------------


def _poll_link(link: Any, result: Result, expected: int | None) -> list[Any]:
    """Poll once; the readings. Checks the link's own counters add up, and (with ``expected``) the count."""
    before = sum(link.accepted.values())
    try:
        readings: list[Any] = link.poll()
    except Exception as error:  # an escape, whatever it is
        result.escape(f"poll raised {type(error).__name__}: {error}")
        return []
    if sum(link.accepted.values()) - before != len(readings):
        result.escape("link counters: accepted does not match the readings returned")
    if expected is not None and len(readings) != expected:
        result.escape(f"poll returned {len(readings)} readings, {expected} were waiting")
    return readings


def fuzz_can_link(n: int, seed: int) -> Result:
    """A second node sends the CAN inputs on ``virtual``; every poll must return what the decoder accepts."""
    result, channel = Result("can-link"), f"pqlf-fuzz-{seed}-{time.monotonic_ns()}"
    link = open_link(f"can:virtual:{channel}")
    sender = can.Bus(interface="virtual", channel=channel)
    reference = can_codec.CanSensorDecoder(clock=lambda: link.rx_ticks + 1)  # dated as the link's next poll
    try:
        source = can_inputs(_rng(seed, "can-link"))
        while result.inputs < n:
            expected = 0
            for msg in _take(source, min(BATCH, n - result.inputs)):
                result.inputs += 1
                try:
                    sender.send(msg, timeout=0)
                except can.CanError:  # the controller's queue is full: it does not drain what arrives
                    result.escape("the controller's receive queue filled up (frames left waiting)")
                    return result
                expected += _reference_can(reference, msg)
            readings = _poll_link(link, result, expected)
            result.accepted += len(readings)
            if _poll_link(link, result, None):
                result.escape("frames left waiting after a poll (the queue was not drained)")
    finally:
        sender.shutdown()
        link.close()
    result.rejected.update(link.rejected)
    return result


def _reference_can(decoder: can_codec.CanSensorDecoder, msg: can.Message, ids: frozenset[int] = _SENSOR_IDS) -> int:
    """Readings a correct link returns for ``msg`` (the bus filter passes only sensor ids: ``ids``)."""
    if msg.is_extended_id or msg.arbitration_id not in ids:
        return 0
    try:
        return len(decoder.decode(msg.arbitration_id, msg.data, is_remote=msg.is_remote_frame))
    except FrameError:
        return 0


def fuzz_serial_link(n: int, seed: int) -> Result:
    """The serial inputs written into ``loop://`` and polled by the controller's serial link."""
    result, originals = Result("serial-link"), dict[bytes, int]()
    link = open_link("serial:loop://")
    port = link.ports["main"]  # type: ignore[attr-defined]
    reference = serial_codec.BinaryDeframer()
    shadow = Result("reference")
    try:
        source = serial_stream(_rng(seed, "serial-link"), originals)
        while result.inputs < n:
            data = bytearray()
            for chunk in _take(source, min(BATCH, n - result.inputs)):
                result.inputs += 1
                data += chunk
            port.write(bytes(data))
            expected = _feed_binary(reference.feed(bytes(data)), originals, shadow)
            readings = _poll_link(link, result, expected)
            result.accepted += len(readings)
    finally:
        link.close()
    result.escapes += shadow.escapes
    result.examples += shadow.examples
    result.collisions = shadow.collisions
    result.rejected.update(link.rejected)
    return result


def fuzz_mavlink_link(n: int, seed: int) -> Result:
    """Datagrams from the peer's socket and a foreign sender's, in batches, into a ``udpin`` link.

    ``lost``: intact peer sensor packets sent minus readings accepted (a rough availability figure).
    """
    result, originals = Result("mavlink-link"), set[bytes]()
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    link = open_link(f"mavlink:udpin:127.0.0.1:{port}")
    fd = link.connection.port.fileno()  # type: ignore[attr-defined]
    senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    valid = 0
    try:
        source = mavlink_inputs(_rng(seed, "mavlink-link"), originals)
        while result.inputs < n:
            for datagram, from_peer in _take(source, min(BATCH, n - result.inputs)):
                result.inputs += 1
                valid += from_peer and datagram in originals
                senders[0 if from_peer else 1].sendto(datagram, ("127.0.0.1", port))
            result.accepted += _drain_udp(link, fd, result)
    finally:
        for sock in senders:
            sock.close()
        link.close()
    result.lost = max(0, valid - result.accepted)
    result.rejected.update(link.rejected)
    return result


def _drain_udp(link: Any, fd: int, result: Result) -> int:
    """Poll until the socket stays quiet for 2 ms; checks every reading returned."""
    accepted = 0
    while select.select([fd], [], [], 0.002)[0]:
        for reading in _poll_link(link, result, None):
            accepted += 1
            if getattr(reading, "range_cm", 0) >= _MAV_PEER_MAX_CM and reading.range_cm != 0xFFFF:
                result.escape(f"a foreign reading accepted: {reading}")
    return accepted


# --- secured decoders: authentic fresh frames only ---------------------------------------------------
#
# An input is an authentic frame (made under the target's key, freshness value going on), a mutation of one
# (its CRC made right again in most, so it reaches the MAC check), a replay of a recent authentic frame, a
# plain frame, a forgery (random bytes with a valid CRC on a secured id or TYPE) or another node's traffic.
# An escape is an accepted frame that is not byte for byte one the fuzzer made under the key, or whose
# freshness value is not newer than the last one accepted for its id or TYPE: the fuzzer's own re-check.


def _fuzz_key(target: str) -> Key:
    """A key for ``target``'s run, in memory only (never written, never printed; its links keep their
    freshness values in memory too: a key's source other than ``memory`` names a file beside it)."""
    del target  # one new key per call: every target its own
    return random_key()


class _Fresh:
    """The oracle's own freshness rule: per id, only a value above the last accepted one."""

    def __init__(self) -> None:
        self.last: dict[Any, int] = {}

    def problem(self, pdu: Any, fv: int, authentic: bool, what: str) -> str | None:
        if not authentic:
            return f"accepted a frame not made under the key: {what}"
        last = self.last.get(pdu)
        if last is not None and fv <= last:
            return f"accepted a stale frame (FV {fv} after {last}): {what}"
        self.last[pdu] = fv
        return None


def can_secured_inputs(rng: random.Random, key: Key, authentic: set[tuple[int, bytes]]) -> Iterator[can.Message]:
    """Authentic ``*_SEC`` frames, mutations of them, replays, plain frames, forgeries, foreign and garbage."""
    encoder, plain = can_codec.CanSensorEncoder(key, rng.randrange(1 << 24)), can_codec.CanSensorEncoder()
    pool: list[tuple[int, bytes]] = []
    sent: deque[tuple[int, bytes]] = deque(maxlen=_REPLAYS)
    while True:
        if not pool:
            pool = encoder.encode(_batch(rng))
            authentic.update(pool)
        pick = rng.random()
        if pick < 0.35:
            frame = pool.pop(0)
            sent.append(frame)
            yield _fd(*frame)
        elif pick < 0.65:
            yield _mutate_can_secured(*pool.pop(0), rng)
        elif pick < 0.75 and sent:
            yield _fd(*rng.choice(sent))
        elif pick < 0.85:
            yield _fd(*plain.encode(_batch(rng))[0])
        elif pick < 0.95:  # a forgery: random signals, FV and MAC, a valid CRC-8
            frame_id = rng.choice(sorted(_SECURED_IDS))
            data = bytearray(rng.randbytes(16))
            data[7] = _SECURED_LAYOUTS[frame_id].checksum(data)
            yield _fd(frame_id, bytes(data))
        else:
            yield can_garbage(rng, secured=True) if rng.random() < 0.5 else can_foreign(rng)


def _fd(frame_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, is_fd=len(data) > 8)


def _mutate_can_secured(frame_id: int, data: bytes, rng: random.Random) -> can.Message:
    pick = rng.randrange(8)
    if pick == 0:  # the secured payload under the plain id
        return _fd(frame_id - can_codec.SECURED_ID_OFFSET, data)
    if pick == 1:
        return can.Message(arbitration_id=frame_id, is_remote_frame=True, dlc=8, is_extended_id=False)
    damaged = bytearray(_mutate(data, rng)[:16])
    if pick < 7 and len(damaged) == 16:  # past the CRC: only the MAC can tell
        damaged[7] = _SECURED_LAYOUTS[frame_id].checksum(damaged)
    return _fd(frame_id, bytes(damaged))


def fuzz_can_secured(n: int, seed: int) -> Result:
    """The secured CAN decoder (``CanSensorDecoder`` with a key)."""
    key, authentic = _fuzz_key("can-sec"), set[tuple[int, bytes]]()
    result, decoder, fresh = Result("can-sec"), can_codec.CanSensorDecoder(key=key), _Fresh()
    for msg in _take(can_secured_inputs(_rng(seed, "can-sec"), key, authentic), n):
        result.inputs += 1
        decode = partial(decoder.decode, msg.arbitration_id, msg.data, is_extended=msg.is_extended_id,
                         is_remote=msg.is_remote_frame, is_error=msg.is_error_frame)  # fmt: skip
        readings = _decode_or_count(result, decode, f" on {msg}")
        if readings is None:
            continue
        result.accepted += 1
        problem = _check_can_secured(msg, readings, authentic, fresh)
        if problem:
            result.escape(problem)
    return result


def _check_can_secured(
    msg: can.Message, readings: list[Any], authentic: set[tuple[int, bytes]], fresh: _Fresh
) -> str | None:
    data = bytes(msg.data)
    if msg.is_extended_id or msg.is_remote_frame or msg.arbitration_id not in _SECURED_IDS or len(data) != 16:
        return f"accepted a frame it must not: {msg}"
    fv = data[6] | int.from_bytes(data[8:11], "little") << 8
    problem = fresh.problem(msg.arbitration_id, fv, (msg.arbitration_id, data) in authentic, str(msg))
    if problem:
        return problem
    decoded = _DB.decode_message(msg.arbitration_id, data, decode_choices=False)
    if _can_values(readings) != _cantools_values(msg.arbitration_id, cast(dict[str, Any], decoded)):
        return f"readings {readings} differ from cantools {decoded}"
    return None


def serial_secured_stream(rng: random.Random, key: Key, authentic: set[bytes]) -> Iterator[bytes]:
    """Chunks (1–64 bytes) of authentic secured frames, mutations (most re-framed with a valid CRC-16),
    replays, plain frames, forgeries, NMEA and garbage."""
    fv = rng.randrange(1 << 24)
    sent: deque[bytes] = deque(maxlen=_REPLAYS)
    pending = bytearray()
    while True:
        while len(pending) < 64:
            pick = rng.random()
            frames = serial_codec.encode_sensor_frames(_batch(rng), fv, fv, key)  # secured: seq is the FV
            fv += 1
            authentic.update(frames)
            if pick < 0.4:
                pending += b"".join(frames)
                sent.extend(frames)
            elif pick < 0.65:
                pending += _reframe(_mutate(rng.choice(frames)[3:-2], rng), rng)
            elif pick < 0.72:
                pending += _mutate(rng.choice(frames), rng)
            elif pick < 0.82 and sent:
                pending += rng.choice(sent)
            elif pick < 0.9:
                pending += serial_codec.encode_sensor_frames(_batch(rng), fv % 256, fv % 256)[0]
            elif pick < 0.96:  # a forgery: a secured TYPE, random payload, FV and MAC, a valid CRC-16
                frame_type = rng.choice((serial_codec.FrameType.SONAR, serial_codec.FrameType.POSE))
                size = serial_codec.PAYLOAD_LEN[frame_type] + serial_codec.SECURED_EXTRA
                body = bytes((frame_type | serial_codec.SECURED_FLAG, rng.randrange(256))) + rng.randbytes(size)
                pending += _reframe(body, rng)
            else:
                pending += nmea_sentence(rng) if rng.random() < 0.5 else rng.randbytes(rng.randrange(1, 24))
        size = rng.randrange(1, 65)
        yield bytes(pending[:size])
        del pending[:size]


def _reframe(body: bytes, rng: random.Random) -> bytes:
    """TYPE ‖ SEQ ‖ payload (a damaged frame's) framed again with its LEN and a valid CRC-16."""
    if len(body) < 2 or len(body) - 2 > serial_codec.MAX_SECURED_PAYLOAD:
        return rng.randbytes(len(body) % 24 + 1)
    header = bytes((len(body) - 2,)) + body[:2]
    return serial_codec.SYNC + header + body[2:] + crc16_ccitt_false(header + body[2:]).to_bytes(2, "little")


class _SerialSecured:
    """The controller's secured binary path: deframer, ``authenticate_frame``, decode, the FV rule."""

    def __init__(self, key: Key, result: Result) -> None:
        self.key, self.result = key, result
        self.deframer = serial_codec.BinaryDeframer(serial_codec.MAX_SECURED_PAYLOAD)
        self.counters: CounterCheck[int] = CounterCheck(serial_codec.FV_MODULUS, "seq", result.rejected, confirm=False)

    def feed(self, chunk: bytes, authentic: set[bytes] | None, fresh: _Fresh | None) -> int:
        """Readings accepted from ``chunk``; with ``authentic``, each accepted frame re-checked (escapes)."""
        readings, result = 0, self.result
        for item in self.deframer.feed(chunk):
            if isinstance(item, FrameError):
                result.rejected[item.reason] += 1
                continue
            decoded = _decode_or_count(result, partial(self._accept, item))
            if decoded is None:
                continue
            result.accepted += 1
            readings += len(decoded)
            if authentic is not None and fresh is not None:
                payload = bytes(item.payload)
                header = bytes((len(payload), item.type, item.seq))
                wire = serial_codec.SYNC + header + payload + crc16_ccitt_false(header + payload).to_bytes(2, "little")
                fv = (
                    item.seq
                    | int.from_bytes(payload[-serial_codec.SECURED_EXTRA : -serial_codec.MAC_BYTES], "little") << 8
                )
                problem = fresh.problem(item.type, fv, wire in authentic, wire.hex())
                if problem:
                    result.escape(problem)
        return readings

    def _accept(self, frame: serial_codec.BinaryFrame) -> list[Any]:
        plain, fv = serial_codec.authenticate_frame(frame, self.key)
        readings = serial_codec.decode_sensor_frame(plain, None)
        self.counters.check(plain.type, fv)
        return readings


def fuzz_serial_secured(n: int, seed: int) -> Result:
    """The secured binary serial path: deframer, then ``authenticate_frame`` and the freshness rule."""
    key, authentic, fresh = _fuzz_key("serial-sec"), set[bytes](), _Fresh()
    result = Result("serial-sec")
    path = _SerialSecured(key, result)
    for chunk in _take(serial_secured_stream(_rng(seed, "serial-sec"), key, authentic), n):
        result.inputs += 1
        path.feed(chunk, authentic, fresh)
        result.max_buffer = max(result.max_buffer, path.deframer.pending)
        if path.deframer.pending > _SERIAL_MAX_SECURED_FRAME:
            result.escape(f"deframer holds {path.deframer.pending} bytes")
    return result


def mavlink_signed_inputs(rng: random.Random, key: Key, start: int, authentic: set[bytes]) -> Iterator[bytes]:
    """Datagrams: the peer's signed messages (timestamps going on), mutations, replays, unsigned messages,
    messages signed under another key, another system's, and garbage."""
    peer, stranger, unsigned = (mavlink2.MAVLink(None, srcSystem=1, srcComponent=1) for _ in range(3))
    for mav, secret in ((peer, secret_key(key)), (stranger, hashlib.sha256(rng.randbytes(32)).digest())):
        mav.signing.secret_key, mav.signing.link_id = secret, LINK_IDS["robot"]
        mav.signing.sign_outgoing, mav.signing.timestamp = True, start
    foreign = foreign_mavlink()
    sent: deque[bytes] = deque(maxlen=_REPLAYS)
    time_ms, pool = 0, list[Any]()
    while True:
        if not pool:
            time_ms += 100
            pool = encode_sensor_messages(_batch(rng), time_ms)
        pick, msg = rng.random(), pool.pop(0)
        if pick < 0.35:
            packet = bytes(msg.pack(peer))
            authentic.add(packet)
            sent.append(packet)
            yield packet
        elif pick < 0.6:
            packet = bytes(msg.pack(peer))
            authentic.add(packet)  # a mutation may leave it whole (bytes added after it)
            yield _mutate(packet, rng)
        elif pick < 0.7 and sent:
            yield rng.choice(sent)
        elif pick < 0.8:
            yield bytes(msg.pack(unsigned))
        elif pick < 0.9:
            yield bytes(msg.pack(stranger))
        elif pick < 0.95:
            yield mavlink_foreign(rng, foreign)
        else:
            yield (b"\xfd" if rng.random() < 0.5 else b"") + rng.randbytes(rng.randrange(1, 64))


def fuzz_mavlink_signing(n: int, seed: int) -> Result:
    """MAVLink 2 signing's receive check (``MavlinkSigning.check``, in the link's framer), then the decoder."""
    now = 1_700_000_000.0  # a fixed receiver clock: the same inputs, the same verdicts
    key, authentic, fresh = _fuzz_key("mavlink-sign"), set[bytes](), _Fresh()
    result = Result("mavlink-sign")
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    framer = MavlinkFramer(mav, MavlinkSigning(key, (255, 190), clock=lambda: now))
    decoder = MavlinkSensorDecoder(1)
    for datagram in _take(mavlink_signed_inputs(_rng(seed, "mavlink-sign"), key, wall_timestamp(now), authentic), n):
        result.inputs += 1
        try:
            messages = framer.datagram(datagram)
        except Exception as error:  # an escape, whatever it is
            result.escape(f"framer: {type(error).__name__}: {error}")
            continue
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                result.rejected[_signing_reason(str(getattr(msg, "reason", "")))] += 1
                continue
            frame = bytes(msg.get_msgbuf())
            stream, stamp = frame_stream(frame)
            problem = fresh.problem(stream, stamp, frame in authentic, msg.get_type())
            if problem:
                result.escape(problem)
            if _decode_or_count(result, partial(decoder.decode, msg)):
                result.accepted += 1
    return result


def _signing_reason(reason: str) -> str:
    for word in ("unsigned", "signature", "reflected", "replay", "old timestamp"):
        if word in reason:
            return word.replace(" ", "_")
    return "bad_data"


def fuzz_can_secured_link(n: int, seed: int) -> Result:
    """A second node sends the secured CAN inputs on ``virtual`` to a keyed link; polls match the decoder's."""
    key, authentic = _fuzz_key("can-sec-link"), set[tuple[int, bytes]]()
    result, channel = Result("can-sec-link"), f"pqlf-fuzz-sec-{seed}-{time.monotonic_ns()}"
    link = open_link(f"can:virtual:{channel}", key=key)
    sender = can.Bus(interface="virtual", channel=channel, fd=True)
    reference = can_codec.CanSensorDecoder(clock=lambda: link.rx_ticks + 1, key=key)
    ids = _SENSOR_IDS | _SECURED_IDS  # the keyed link's filter lets the plain ids in, to count them
    try:
        source = can_secured_inputs(_rng(seed, "can-sec-link"), key, authentic)
        while result.inputs < n:
            expected = 0
            for msg in _take(source, min(BATCH, n - result.inputs)):
                result.inputs += 1
                sender.send(msg, timeout=0)
                expected += _reference_can(reference, msg, ids)
            readings = _poll_link(link, result, expected)
            result.accepted += len(readings)
            if _poll_link(link, result, None):
                result.escape("frames left waiting after a poll (the queue was not drained)")
    finally:
        sender.shutdown()
        link.close()
    result.rejected.update(link.rejected)
    return result


def fuzz_serial_secured_link(n: int, seed: int) -> Result:
    """The secured serial inputs written into ``loop://`` and polled by a keyed serial link."""
    key, authentic, fresh = _fuzz_key("serial-sec-link"), set[bytes](), _Fresh()
    result, shadow = Result("serial-sec-link"), Result("reference")
    link = open_link("serial:loop://", key=key)
    port = link.ports["main"]  # type: ignore[attr-defined]
    reference = _SerialSecured(key, shadow)
    try:
        source = serial_secured_stream(_rng(seed, "serial-sec-link"), key, authentic)
        while result.inputs < n:
            data = bytearray()
            for chunk in _take(source, min(BATCH, n - result.inputs)):
                result.inputs += 1
                data += chunk
            port.write(bytes(data))
            expected = reference.feed(bytes(data), authentic, fresh)
            readings = _poll_link(link, result, expected)
            result.accepted += len(readings)
    finally:
        link.close()
    result.escapes += shadow.escapes
    result.examples += shadow.examples
    result.rejected.update(link.rejected)
    return result


RUNNERS: Final[dict[str, Callable[[int, int], Result]]] = {
    "can": fuzz_can,
    "serial-binary": fuzz_serial_binary,
    "serial-ascii": fuzz_serial_ascii,
    "mavlink": fuzz_mavlink,
    "can-link": fuzz_can_link,
    "serial-link": fuzz_serial_link,
    "mavlink-link": fuzz_mavlink_link,
    "can-sec": fuzz_can_secured,
    "serial-sec": fuzz_serial_secured,
    "mavlink-sign": fuzz_mavlink_signing,
    "can-sec-link": fuzz_can_secured_link,
    "serial-sec-link": fuzz_serial_secured_link,
}


def run(target: str, n: int, seed: int) -> Result:
    started = time.perf_counter()
    result = RUNNERS[target](n, seed)
    result.seconds = round(time.perf_counter() - started, 2)
    return result


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m hil.fuzz", formatter_class=HelpFormatter,
                                     description=__doc__.split("\n\n")[0])  # fmt: skip
    parser.add_argument("--inputs", type=bounded_int(1), default=1_000_000, metavar="N", help="inputs per target")
    parser.add_argument("--seed", type=bounded_int(0), default=0, metavar="N", help="seed (default 0)")
    parser.add_argument("--targets", nargs="+", choices=TARGETS, default=list(TARGETS), metavar="T",
                        help=f"targets (default all: {', '.join(TARGETS)})")  # fmt: skip
    parser.add_argument("--json", type=output_file, default=Path("build/fuzz/fuzz.json"), metavar="FILE",
                        help="the report (default build/fuzz/fuzz.json)")  # fmt: skip
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Exit 0 with no escape anywhere, 1 otherwise, 2 for bad arguments."""
    args = build_parser().parse_args(argv)
    results = []
    for target in args.targets:
        result = run(target, args.inputs, args.seed)
        results.append(result)
        print(f"{target:14} {result.inputs:>9} inputs  {result.accepted:>8} accepted  escapes {result.escapes}  "
              f"collisions {result.collisions}  lost {result.lost}  {result.seconds:.1f} s", flush=True)  # fmt: skip
        for example in result.examples:
            print(f"    escape: {example}", flush=True)
    escapes = sum(r.escapes for r in results)
    report = {"seed": args.seed, "inputs_per_target": args.inputs, "escapes": escapes,
              "targets": [r.to_dict() for r in results]}  # fmt: skip
    write_json_atomic(args.json, report)
    print(f"{'0 escapes' if not escapes else f'{escapes} ESCAPES'}; wrote {args.json}", flush=True)
    return 0 if not escapes else 1


if __name__ == "__main__":
    sys.exit(main())
