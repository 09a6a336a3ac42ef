"""The equivalence oracle over the binary serial protocol: ``pqlf_step_serial`` against the Python Controller.

The model is the real :class:`~controller.links.serial_link.SerialLink` (binary format) on an
in-memory port, so its deframer, SEQ check and encoders are the ones the controller runs. Each tick
both get the same bytes; their bytes out (COMMAND, STATUS) must be identical and their rejection
counts equal. :func:`serial_traffic` makes a robot's frames with the stream's faults: frames split
across ticks, garbage (sync bytes included), bit flips, a LEN above 16, repeats, drops, SEQ jumps,
silence, and frames with a valid CRC but a wrong type, length, flag or heading.
"""

from __future__ import annotations

import random
from collections.abc import Iterable, Iterator
from pathlib import Path

from controller.codecs import serial_codec as codec
from controller.codecs.common import CounterSource, crc16_ccitt_false
from controller.firmware import FirmwareStep
from controller.keys import random_key
from controller.links.serial_link import MAIN, SerialLink
from controller.loop import Controller, ControllerConfig
from controller.policies import Policy, TablePolicy
from controller.security import Key
from hil.firmware.compare import Comparison, Robot, first_fv


class MemoryPort:
    """A port whose reads return what the tick put there, and whose writes are kept."""

    def __init__(self) -> None:
        self.incoming = b""
        self.written = bytearray()

    def read(self, size: int = 1) -> bytes:
        data, self.incoming = self.incoming[:size], self.incoming[size:]
        return data

    def write(self, data: bytes, /) -> int:
        self.written += data
        return len(data)

    def close(self) -> None:
        """Nothing to release."""


class PythonSerialStep:
    """The model: a :class:`Controller` over a binary :class:`SerialLink` on a :class:`MemoryPort`."""

    def __init__(self, config: ControllerConfig, policy: Policy | None = None, key: Key | None = None) -> None:
        self.port = MemoryPort()
        self.link = SerialLink({MAIN: self.port}, key=key)
        self.controller = Controller(self.link, policy or TablePolicy(config.threshold_cm), config)
        self._period = config.period_ns

    def step(self, data: bytes, tick: int) -> bytes:
        self.port.incoming, self.port.written = data, bytearray()
        self.controller.tick(tick * self._period)
        return bytes(self.port.written)


def compare_serial(
    ticks: Iterable[bytes], config: ControllerConfig, library: Path, key: Key | None = None
) -> Comparison:
    """Both steps on ``ticks`` (the bytes read per tick); counts the differing output bytes.

    With ``key`` both are secured under it: the Python :class:`SerialLink` and the C step (``pqlf_set_key``).
    """
    model, firmware = PythonSerialStep(config, key=key), FirmwareStep(library, config)
    if key is not None:
        firmware.set_key(key)
    result = Comparison()
    for tick, data in enumerate(ticks):
        expected, got = model.step(data, tick), firmware.step_serial(data, tick)
        result.ticks += 1
        result.frames += 1 + (len(expected) > 17)
        differing = 10 * abs(len(expected) - len(got)) + sum(a != b for a, b in zip(expected, got, strict=False))
        if not differing and dict(model.link.rejected) != firmware.rejected:
            differing = 1
        if differing and result.first_difference is None:
            result.first_difference = (
                f"tick {tick}: python {expected.hex()} {dict(model.link.rejected)}, "
                f"C {got.hex()} {firmware.rejected}; bytes in {data.hex()}"
            )
        result.differing_bytes += differing
    result.rejected = firmware.rejected
    return result


def _odd_frame(rng: random.Random) -> bytes:
    """A frame with a good CRC that the controller must still reject (or an odd but valid one)."""
    kind = rng.randrange(6)
    seq = rng.randrange(256)
    if kind == 0:
        return codec.build_frame(rng.choice((0x03, 0x7F, 0x81, 0x82, 0xFF)), seq, rng.randbytes(rng.randrange(17)))
    if kind == 1:
        return codec.build_frame(codec.FrameType.SONAR, seq, rng.randbytes(rng.choice((0, 5, 7, 16))))
    if kind == 2:
        flags = rng.choice((0, 4, 7, 0x80))
        return codec.build_frame(codec.FrameType.POSE, seq, bytes([flags]) + rng.randbytes(10))
    if kind == 3:
        heading = rng.choice((31417, -31417, 32767, -32768)).to_bytes(2, "little", signed=True)
        return codec.build_frame(codec.FrameType.POSE, seq, bytes([rng.choice((1, 2, 3))]) + rng.randbytes(8) + heading)
    if kind == 4:
        north = rng.choice((-(2**31), 2**31 - 1, 8_388_608, -8_388_607)).to_bytes(4, "little", signed=True)
        return codec.build_frame(codec.FrameType.POSE, seq, b"\x01" + north + bytes(6))
    return bytes(rng.choice((b"\xa5\x5a", b"\xa5", b"\x5a\xa5", b"\xa5\x5a\x30", b"\xa5\x5a\xa5\x5a")))


def _mangle(rng: random.Random, frame: bytes) -> bytes:
    data = bytearray(frame)
    roll = rng.randrange(3)
    if roll == 0:
        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    elif roll == 1:
        data = data[: rng.randrange(1, len(data))]
    else:
        data[2] = rng.randrange(17, 256)
    return bytes(data)


def serial_traffic(
    rng: random.Random, config: ControllerConfig, ticks: int, fault_rate: float = 0.15
) -> Iterator[bytes]:
    """``ticks`` ticks of a robot's serial bytes with faults mixed in (see the module docstring)."""
    robot, seq, carry = Robot(rng, config), CounterSource[int](256), b""
    for _ in range(ticks):
        batch = robot.batch()
        sonar, pose = seq.next(codec.FrameType.SONAR), seq.next(codec.FrameType.POSE)
        if rng.random() < fault_rate * 0.1:
            seq.next(codec.FrameType.SONAR)  # a SEQ jump
        frames = codec.encode_sensor_frames(batch, sonar, pose)
        stream = bytearray(carry)
        for frame in frames:
            roll = rng.random()
            if roll >= fault_rate:
                stream += frame
            elif roll < fault_rate * 0.25:
                continue  # dropped
            elif roll < fault_rate * 0.5:
                stream += frame + frame
            elif roll < fault_rate * 0.75:
                stream += _mangle(rng, frame)
            else:
                stream += rng.randbytes(rng.randrange(1, 12)) + frame
        if rng.random() < fault_rate * 0.4:
            at = rng.randrange(len(stream) + 1)
            stream[at:at] = _odd_frame(rng)
        silent = rng.random() < 0.02
        cut = rng.randrange(len(stream) + 1) if stream and rng.random() < fault_rate * 0.5 else len(stream)
        carry = b"" if silent else bytes(stream[cut:])
        yield b"" if silent else bytes(stream[:cut])


def serial_run(rng: random.Random, config: ControllerConfig, ticks: int, rate: float, library: Path) -> Comparison:
    """One run of :func:`hil.firmware.oracle.run_oracle` over the serial protocol."""
    return compare_serial(serial_traffic(rng, config, ticks, rate), config, library)


# --- seeded secured traffic: a keyed robot with an attacker on the line --------------------------------

_HISTORY = 256
"""Genuine frames kept for replays."""


def _fix_crc(frame: bytes | bytearray) -> bytes:
    """``frame`` with its CRC-16 made right again over LEN..payload."""
    body = bytes(frame[2:-2])
    return codec.SYNC + body + crc16_ccitt_false(body).to_bytes(2, "little")


def _plain_payload(frame: bytes) -> bytes:
    """The plain payload a secured frame carries."""
    return frame[codec.HEADER_LEN : -codec.CRC_LEN - codec.SECURED_EXTRA]


def _fv_of(frame: bytes) -> int:
    high = frame[-codec.CRC_LEN - codec.MAC_BYTES - codec.FV_HIGH_BYTES : -codec.CRC_LEN - codec.MAC_BYTES]
    return frame[4] | int.from_bytes(high, "little") << 8


def _serial_attack(rng: random.Random, genuine: bytes, history: list[bytes], other_key: Key, key: Key) -> bytes:
    """One attacker's frame made from this tick's ``genuine`` secured frame (or from the history)."""
    plain_type, fv = genuine[3] & ~codec.SECURED_FLAG, _fv_of(genuine)
    kind = rng.randrange(8)
    if kind == 0:  # forged under another key, at a freshness value the receiver would take
        return codec.build_secured_frame(
            other_key, plain_type, fv + rng.choice((0, 1, 2, 1000, 1 << 20)), _plain_payload(genuine)
        )
    data = bytearray(genuine)
    if kind == 1:  # a guessed MAC
        data[-codec.CRC_LEN - codec.MAC_BYTES : -codec.CRC_LEN] = rng.randbytes(codec.MAC_BYTES)
        return _fix_crc(data)
    if kind == 2:  # a bit flipped in TYPE, SEQ, the payload, the FV or the MAC, and the CRC made right again
        data[rng.randrange(3, len(data) - codec.CRC_LEN)] ^= 1 << rng.randrange(8)
        return _fix_crc(data)
    if kind == 3:  # a replay of an earlier genuine frame
        return rng.choice(history) if history else genuine
    if kind == 4:  # the plain frame of the same payload and SEQ (no MAC)
        return codec.build_frame(plain_type, fv & 0xFF, _plain_payload(genuine))
    if kind == 5:  # the controller's own secured frames reflected back (authentic, but not a sensor's)
        frame_type = rng.choice((codec.FrameType.COMMAND, codec.FrameType.STATUS))
        payload = bytes([rng.randrange(4), 0]) + rng.randbytes(8)
        return codec.build_secured_frame(key, frame_type, fv + 1, payload)
    if kind == 6:  # the other sensor type's genuine frame relabelled (the MAC covers TYPE)
        data[3] ^= int(codec.FrameType.SONAR) ^ int(codec.FrameType.POSE)
        return _fix_crc(data)
    return _mangle(rng, genuine)  # truncated, a bit flipped under a bad CRC, or a LEN the link cannot take


def secured_serial_traffic(
    rng: random.Random, config: ControllerConfig, ticks: int, key: Key, other_key: Key, fault_rate: float = 0.15
) -> Iterator[bytes]:
    """``ticks`` ticks of a keyed robot's secured frames (one FV per cycle, from
    :func:`~hil.firmware.compare.first_fv`) with the faults of :func:`serial_traffic` and an attacker's frames
    (:func:`_serial_attack`) mixed in."""
    robot, fv, carry, history = Robot(rng, config), first_fv(rng), b"", list[bytes]()
    for _ in range(ticks):
        batch = robot.batch()
        cycle, fv = fv, (fv + 1 + (rng.random() < fault_rate * 0.1)) % codec.FV_MODULUS  # sometimes a jump
        frames = codec.encode_sensor_frames(batch, cycle, cycle, key)
        stream = bytearray(carry)
        for frame in frames:
            roll = rng.random()
            if roll >= fault_rate:
                stream += frame
            elif roll < fault_rate * 0.15:
                continue  # dropped
            elif roll < fault_rate * 0.3:
                stream += frame + frame
            elif roll < fault_rate * 0.4:
                stream += rng.randbytes(rng.randrange(1, 12)) + frame
            elif roll < fault_rate * 0.75:  # the attacker's frame before the genuine one (or instead of it)
                stream += _serial_attack(rng, frame, history, other_key, key)
                if rng.random() < 0.7:
                    stream += frame
            else:
                stream += frame + _serial_attack(rng, frame, history, other_key, key)
        history += frames
        del history[:-_HISTORY]
        if rng.random() < fault_rate * 0.3:
            at = rng.randrange(len(stream) + 1)
            stream[at:at] = _odd_frame(rng)
        silent = rng.random() < 0.02
        cut = rng.randrange(len(stream) + 1) if stream and rng.random() < fault_rate * 0.5 else len(stream)
        carry = b"" if silent else bytes(stream[cut:])
        yield b"" if silent else bytes(stream[:cut])


def secured_serial_run(
    rng: random.Random, config: ControllerConfig, ticks: int, rate: float, library: Path
) -> Comparison:
    """One keyed run: a new key (in memory only) for both sides, and another one for the attacker."""
    key, other_key = random_key("oracle"), random_key("attacker")
    return compare_serial(secured_serial_traffic(rng, config, ticks, key, other_key, rate), config, library, key)
