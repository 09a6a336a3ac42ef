"""The fuzzer's secured targets: authenticated CAN and serial decoders and links, and MAVLink signing.

Shared parts and the plain targets: :mod:`hil.fuzz_plain`; the command line and what an escape is:
:mod:`hil.fuzz`.
"""

from __future__ import annotations

import hashlib
import random
import time
from collections import deque
from collections.abc import Iterator
from functools import partial
from typing import Any, cast

import can
from pymavlink.dialects.v20 import common as mavlink2

from controller.codecs import can_codec, serial_codec
from controller.codecs.common import CounterCheck, crc16_ccitt_false
from controller.codecs.mavlink_codec import MavlinkSensorDecoder, encode_sensor_messages
from controller.errors import FrameError
from controller.keys import random_key
from controller.links import open_link
from controller.links.mavlink_framing import MavlinkFramer
from controller.links.mavlink_signing import LINK_IDS, MavlinkSigning, frame_stream, secret_key, wall_timestamp
from controller.security import Key
from hil.fuzz_plain import (
    BATCH,
    CANTOOLS_DB,
    REPLAYS,
    SECURED_IDS,
    SECURED_LAYOUTS,
    SENSOR_IDS,
    SERIAL_MAX_SECURED_FRAME,
    Result,
    can_values,
    cantools_values,
    decode_or_count,
    mutate,
    poll_link,
    random_batch,
    reference_can,
    take,
    target_rng,
)
from hil.wire.units import can_foreign, can_garbage, foreign_mavlink, mavlink_foreign, nmea_sentence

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
    sent: deque[tuple[int, bytes]] = deque(maxlen=REPLAYS)
    while True:
        if not pool:
            pool = encoder.encode(random_batch(rng))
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
            yield _fd(*plain.encode(random_batch(rng))[0])
        elif pick < 0.95:  # a forgery: random signals, FV and MAC, a valid CRC-8
            frame_id = rng.choice(sorted(SECURED_IDS))
            data = bytearray(rng.randbytes(16))
            data[7] = SECURED_LAYOUTS[frame_id].checksum(data)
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
    damaged = bytearray(mutate(data, rng)[:16])
    if pick < 7 and len(damaged) == 16:  # past the CRC: only the MAC can tell
        damaged[7] = SECURED_LAYOUTS[frame_id].checksum(damaged)
    return _fd(frame_id, bytes(damaged))


def fuzz_can_secured(n: int, seed: int) -> Result:
    """The secured CAN decoder (``CanSensorDecoder`` with a key)."""
    key, authentic = _fuzz_key("can-sec"), set[tuple[int, bytes]]()
    result, decoder, fresh = Result("can-sec"), can_codec.CanSensorDecoder(key=key), _Fresh()
    for msg in take(can_secured_inputs(target_rng(seed, "can-sec"), key, authentic), n):
        result.inputs += 1
        decode = partial(decoder.decode, msg.arbitration_id, msg.data, is_extended=msg.is_extended_id,
                         is_remote=msg.is_remote_frame, is_error=msg.is_error_frame)  # fmt: skip
        readings = decode_or_count(result, decode, f" on {msg}")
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
    if msg.is_extended_id or msg.is_remote_frame or msg.arbitration_id not in SECURED_IDS or len(data) != 16:
        return f"accepted a frame it must not: {msg}"
    fv = data[6] | int.from_bytes(data[8:11], "little") << 8
    problem = fresh.problem(msg.arbitration_id, fv, (msg.arbitration_id, data) in authentic, str(msg))
    if problem:
        return problem
    decoded = CANTOOLS_DB.decode_message(msg.arbitration_id, data, decode_choices=False)
    if can_values(readings) != cantools_values(msg.arbitration_id, cast(dict[str, Any], decoded)):
        return f"readings {readings} differ from cantools {decoded}"
    return None


def serial_secured_stream(rng: random.Random, key: Key, authentic: set[bytes]) -> Iterator[bytes]:
    """Chunks (1–64 bytes) of authentic secured frames, mutations (most re-framed with a valid CRC-16),
    replays, plain frames, forgeries, NMEA and garbage."""
    fv = rng.randrange(1 << 24)
    sent: deque[bytes] = deque(maxlen=REPLAYS)
    pending = bytearray()
    while True:
        while len(pending) < 64:
            pick = rng.random()
            frames = serial_codec.encode_sensor_frames(random_batch(rng), fv, fv, key)  # secured: seq is the FV
            fv += 1
            authentic.update(frames)
            if pick < 0.4:
                pending += b"".join(frames)
                sent.extend(frames)
            elif pick < 0.65:
                pending += _reframe(mutate(rng.choice(frames)[3:-2], rng), rng)
            elif pick < 0.72:
                pending += mutate(rng.choice(frames), rng)
            elif pick < 0.82 and sent:
                pending += rng.choice(sent)
            elif pick < 0.9:
                pending += serial_codec.encode_sensor_frames(random_batch(rng), fv % 256, fv % 256)[0]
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
            decoded = decode_or_count(result, partial(self._accept, item))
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
    for chunk in take(serial_secured_stream(target_rng(seed, "serial-sec"), key, authentic), n):
        result.inputs += 1
        path.feed(chunk, authentic, fresh)
        result.max_buffer = max(result.max_buffer, path.deframer.pending)
        if path.deframer.pending > SERIAL_MAX_SECURED_FRAME:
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
    sent: deque[bytes] = deque(maxlen=REPLAYS)
    time_ms, pool = 0, list[Any]()
    while True:
        if not pool:
            time_ms += 100
            pool = encode_sensor_messages(random_batch(rng), time_ms)
        pick, msg = rng.random(), pool.pop(0)
        if pick < 0.35:
            packet = bytes(msg.pack(peer))
            authentic.add(packet)
            sent.append(packet)
            yield packet
        elif pick < 0.6:
            packet = bytes(msg.pack(peer))
            authentic.add(packet)  # a mutation may leave it whole (bytes added after it)
            yield mutate(packet, rng)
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
    for datagram in take(
        mavlink_signed_inputs(target_rng(seed, "mavlink-sign"), key, wall_timestamp(now), authentic), n
    ):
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
            if decode_or_count(result, partial(decoder.decode, msg)):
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
    ids = SENSOR_IDS | SECURED_IDS  # the keyed link's filter lets the plain ids in, to count them
    try:
        source = can_secured_inputs(target_rng(seed, "can-sec-link"), key, authentic)
        while result.inputs < n:
            expected = 0
            for msg in take(source, min(BATCH, n - result.inputs)):
                result.inputs += 1
                sender.send(msg, timeout=0)
                expected += reference_can(reference, msg, ids)
            readings = poll_link(link, result, expected)
            result.accepted += len(readings)
            if poll_link(link, result, None):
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
        source = serial_secured_stream(target_rng(seed, "serial-sec-link"), key, authentic)
        while result.inputs < n:
            data = bytearray()
            for chunk in take(source, min(BATCH, n - result.inputs)):
                result.inputs += 1
                data += chunk
            port.write(bytes(data))
            expected = reference.feed(bytes(data), authentic, fresh)
            readings = poll_link(link, result, expected)
            result.accepted += len(readings)
    finally:
        link.close()
    result.escapes += shadow.escapes
    result.examples += shadow.examples
    result.rejected.update(link.rejected)
    return result
