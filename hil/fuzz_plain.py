"""The fuzzer's shared parts and its plain targets: CAN, binary serial, MaxBotix ASCII, MAVLink, and their links.

The secured targets are :mod:`hil.fuzz_secured`; ``python -m hil.fuzz`` (:mod:`hil.fuzz`) runs them all and
says what an escape is.
"""

from __future__ import annotations

import itertools
import random
import select
import socket
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Final, TypeVar, cast

import can
from pymavlink.dialects.v20 import common as mavlink2

from controller.codecs import can_codec, serial_codec
from controller.codecs.common import SensorBatch, crc8_sae_j1850, crc16_ccitt_false
from controller.codecs.mavlink_codec import MavlinkSensorDecoder, encode_sensor_messages
from controller.errors import FrameError
from controller.links import open_link
from controller.links.mavlink_framing import MavlinkFramer
from controller.messages import HeadingReading, PositionFix
from hil.wire.units import can_foreign, foreign_mavlink, mavlink_foreign, nmea_sentence

_SERIAL_MAX_FRAME: Final = serial_codec.HEADER_LEN + serial_codec.MAX_PAYLOAD + serial_codec.CRC_LEN
"""The longest binary serial frame: a deframer never needs to hold more."""
SERIAL_MAX_SECURED_FRAME: Final = serial_codec.HEADER_LEN + serial_codec.MAX_SECURED_PAYLOAD + serial_codec.CRC_LEN

BATCH: Final = 64  # inputs sent to a link between two polls
SENSOR_IDS: Final = frozenset(can_codec.frame_id(name) for name in can_codec.SENSOR_FRAMES)
SECURED_LAYOUTS: Final = {
    can_codec.frame_id(name + can_codec.SECURED_SUFFIX): can_codec.frame(name + can_codec.SECURED_SUFFIX)
    for name in can_codec.SENSOR_FRAMES
}
SECURED_IDS: Final = frozenset(SECURED_LAYOUTS)
REPLAYS: Final = 64
"""Authentic frames kept for replay: the last ones sent."""
CANTOOLS_DB: Final = can_codec.database()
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


def decode_or_count(result: Result, decode: Callable[[], T], where: str = "") -> T | None:
    """``decode()``, or None after counting its :class:`FrameError` as a rejection or anything else as an escape."""
    try:
        return decode()
    except FrameError as error:
        result.rejected[error.reason] += 1
    except Exception as error:  # an escape, whatever it is
        result.escape(f"{type(error).__name__}: {error}{where}")
    return None


def target_rng(seed: int, target: str) -> random.Random:
    return random.Random(f"{seed}:{target}")


def mutate(data: bytes, rng: random.Random) -> bytes:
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


def random_batch(rng: random.Random) -> SensorBatch:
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
            pool = encoder.encode(random_batch(rng))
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
    return can.Message(arbitration_id=frame_id, data=mutate(data, rng)[:8], is_extended_id=False)


class CanOracle:
    """The fuzzer's own checks of an accepted CAN frame (not the codec's code)."""

    def __init__(self) -> None:
        self._alive: dict[int, int] = {}

    def check(self, msg: can.Message, readings: list[Any]) -> str | None:
        data = bytes(msg.data)
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.arbitration_id not in SENSOR_IDS:
            return f"accepted a frame it must not: {msg}"
        body = msg.arbitration_id.to_bytes(2, "little") + data[:7]
        if len(data) != 8 or crc8_sae_j1850(body) != data[7]:
            return f"accepted a frame whose CRC-8 fails: {msg}"
        if self._alive.get(msg.arbitration_id) == data[6]:
            return f"accepted a repeated alive counter: {msg}"
        self._alive[msg.arbitration_id] = data[6]
        decoded = CANTOOLS_DB.decode_message(msg.arbitration_id, data, decode_choices=False)  # 0xFFFF has a value name
        if can_values(readings) != cantools_values(msg.arbitration_id, cast(dict[str, Any], decoded)):
            return f"readings {readings} differ from cantools {decoded}"
        return None


def can_values(readings: list[Any]) -> list[float]:
    fields = ("range_cm", "north_m", "east_m", "heading_rad")
    return [round(float(getattr(r, f)), 6) for r in readings for f in fields if hasattr(r, f)]


def cantools_values(frame_id: int, decoded: dict[str, Any]) -> list[float]:
    name = CANTOOLS_DB.get_message_by_frame_id(frame_id).name.removesuffix(can_codec.SECURED_SUFFIX)
    keys = {"SONAR_RANGES": ("Left", "Front", "Right"), "POSITION": ("North", "East"), "HEADING": ("Heading",)}[name]
    return [round(float(decoded[k]), 6) for k in keys]


def fuzz_can(n: int, seed: int) -> Result:
    result, decoder, oracle = Result("can"), can_codec.CanSensorDecoder(), CanOracle()
    for msg in take(can_inputs(target_rng(seed, "can")), n):
        result.inputs += 1
        decode = partial(decoder.decode, msg.arbitration_id, msg.data, is_extended=msg.is_extended_id,
                         is_remote=msg.is_remote_frame, is_error=msg.is_error_frame)  # fmt: skip
        readings = decode_or_count(result, decode, f" on {msg}")
        if readings is None:
            continue
        result.accepted += 1
        problem = oracle.check(msg, readings)
        if problem:
            result.escape(problem)
    return result


def take(source: Iterator[Any], n: int) -> Iterator[Any]:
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
            batch = random_batch(rng)
            frames = serial_codec.encode_sensor_frames(batch, seq[1] % 256, seq[2] % 256)
            seq.update((1, 2))
            for frame in frames:  # a mutation may leave a frame whole (bytes added after it)
                originals[frame] = originals.get(frame, 0) + 1
            if pick < 0.5:
                pending += b"".join(frames)
            elif pick < 0.8:
                pending += mutate(rng.choice(frames), rng)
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
    for chunk in take(serial_stream(target_rng(seed, "serial-binary"), originals), n):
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
        decoded = decode_or_count(result, partial(serial_codec.decode_sensor_frame, item))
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
            pending += token if pick < 0.6 else mutate(token, rng) if pick < 0.9 else rng.randbytes(rng.randrange(9))
        size = rng.randrange(1, 17)
        yield bytes(pending[:size])
        del pending[:size]


def fuzz_serial_ascii(n: int, seed: int) -> Result:
    result, deframer = Result("serial-ascii"), serial_codec.MaxbotixDeframer()
    for chunk in take(ascii_stream(target_rng(seed, "serial-ascii")), n):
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
            batch = random_batch(rng)
            ranges = tuple(None if r is None else r % _MAV_PEER_MAX_CM for r in batch.ranges_cm)
            batch = SensorBatch(ranges, batch.position, batch.heading)  # type: ignore[arg-type]
            pool = [bytes(msg.pack(peer)) for msg in encode_sensor_messages(batch, time_ms)]
            originals.update(pool)  # a mutation may leave a packet whole (bytes added after it)
            peer.seq = (peer.seq + 1) % 256
        pick = rng.random()
        if pick < 0.4:
            yield pool.pop(0), True
        elif pick < 0.7:
            yield mutate(pool.pop(0), rng), True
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
    for datagram, from_peer in take(mavlink_inputs(target_rng(seed, "mavlink"), originals), n):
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
        decoded = decode_or_count(result, partial(decoder.decode, msg))
        if not decoded:
            continue
        result.accepted += 1
        readings += len(decoded)
        problem = oracle.check(msg, decoded, result)
        if problem:
            result.escape(problem)
    return readings


# --- the links ------------------------------------------------------------------------------------


def poll_link(link: Any, result: Result, expected: int | None) -> list[Any]:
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
        source = can_inputs(target_rng(seed, "can-link"))
        while result.inputs < n:
            expected = 0
            for msg in take(source, min(BATCH, n - result.inputs)):
                result.inputs += 1
                try:
                    sender.send(msg, timeout=0)
                except can.CanError:  # the controller's queue is full: it does not drain what arrives
                    result.escape("the controller's receive queue filled up (frames left waiting)")
                    return result
                expected += reference_can(reference, msg)
            readings = poll_link(link, result, expected)
            result.accepted += len(readings)
            if poll_link(link, result, None):
                result.escape("frames left waiting after a poll (the queue was not drained)")
    finally:
        sender.shutdown()
        link.close()
    result.rejected.update(link.rejected)
    return result


def reference_can(decoder: can_codec.CanSensorDecoder, msg: can.Message, ids: frozenset[int] = SENSOR_IDS) -> int:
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
        source = serial_stream(target_rng(seed, "serial-link"), originals)
        while result.inputs < n:
            data = bytearray()
            for chunk in take(source, min(BATCH, n - result.inputs)):
                result.inputs += 1
                data += chunk
            port.write(bytes(data))
            expected = _feed_binary(reference.feed(bytes(data)), originals, shadow)
            readings = poll_link(link, result, expected)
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
        source = mavlink_inputs(target_rng(seed, "mavlink-link"), originals)
        while result.inputs < n:
            for datagram, from_peer in take(source, min(BATCH, n - result.inputs)):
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
        for reading in poll_link(link, result, None):
            accepted += 1
            if getattr(reading, "range_cm", 0) >= _MAV_PEER_MAX_CM and reading.range_cm != 0xFFFF:
                result.escape(f"a foreign reading accepted: {reading}")
    return accepted
