"""The secured C step (docs/SECURITY.md, "The secured frames"): frames crafted here from the spec with the
Python CMAC (``controller.security.cmac``) are taken, every forgery, bit flip, wrong key, plain frame and
replay is rejected without moving the robot, the FVs survive a reboot, and what the step sends verifies
in Python. Also: the goal clamp at the int32 extremes against the Python controller, and the ctypes
mirror of ``pqlf_state`` against the C layout. Keys are made per test with ``generate_key``."""

from __future__ import annotations

import binascii
import ctypes
import random
import subprocess
import sys
from pathlib import Path

import pytest

from controller import goal
from controller.codecs import can_codec, serial_codec
from controller.codecs.common import SensorBatch
from controller.firmware import FirmwareStep, Frame, integer_config, split_frames
from controller.keys import generate_key, load_key
from controller.loop import ControllerConfig
from controller.messages import HeadingReading, Mode, PositionFix
from controller.security import Key, cmac
from export.controller_sil import build_library
from hil.firmware.oracle import PythonStep
from tests.firmware.conftest import sanitizer_env

SECURED_OFFSET = 0x400
CAN_MAC, SERIAL_MAC = 5, 8
SECURED_BIT = 0x40
CONFIG = ControllerConfig(goal_ne=(5.0, 3.0))


@pytest.fixture
def key(tmp_path: Path) -> Key:
    return load_key(generate_key(tmp_path / "link.key"))


@pytest.fixture
def other_key(tmp_path: Path) -> Key:
    return load_key(generate_key(tmp_path / "other.key"))


# --- the wire format, from docs/SECURITY.md ------------------------------------------------------


def secure_can(frame_id: int, data: bytes, fv: int, key: Key) -> Frame:
    """A plain frame's secured CAN FD frame: signals, FV low, CRC over the secured id, FV high, CMAC_5."""
    secured_id = frame_id + SECURED_OFFSET
    out = bytearray(16)
    out[:6] = data[:6]
    out[6] = fv & 0xFF
    out[8:11] = (fv >> 8).to_bytes(3, "little")
    out[7] = can_codec.checksum(secured_id, bytes(out[:8]))
    out[11:16] = cmac(key, secured_id.to_bytes(2, "little") + bytes(out[:11]), CAN_MAC)
    return Frame(secured_id, bytes(out))


def open_can(frame_id: int, data: bytes, key: Key) -> int:
    """The FV of a secured CAN frame the step sent; AssertionError unless its DLC, CRC and MAC are right."""
    assert len(data) == 16 and frame_id >= SECURED_OFFSET
    assert data[7] == can_codec.checksum(frame_id, data[:8])
    assert data[11:16] == cmac(key, frame_id.to_bytes(2, "little") + data[:11], CAN_MAC)
    return data[6] | int.from_bytes(data[8:11], "little") << 8


def serial_frame(body: bytes) -> bytes:
    """SYNC, then LEN..payload, then CRC-16/CCITT-FALSE over them."""
    return serial_codec.SYNC + body + binascii.crc_hqx(body, 0xFFFF).to_bytes(2, "little")


def secure_serial(plain: bytes, fv: int, key: Key) -> bytes:
    """A plain binary frame's secured frame: TYPE|0x40, SEQ = FV low, payload ‖ FV high ‖ CMAC_8(LEN..FV high)."""
    payload = plain[5:-2]
    body = bytes([len(payload) + 3 + SERIAL_MAC, plain[3] | SECURED_BIT, fv & 0xFF]) + payload
    body += (fv >> 8).to_bytes(3, "little")
    return serial_frame(body + cmac(key, body, SERIAL_MAC))


def open_serial(frame: bytes, key: Key) -> tuple[int, bytes, int]:
    """(plain type, plain payload, FV) of a secured frame the step sent; AssertionError unless CRC and MAC are right."""
    body, crc = frame[2:-2], frame[-2:]
    assert frame[:2] == serial_codec.SYNC and binascii.crc_hqx(body, 0xFFFF).to_bytes(2, "little") == crc
    assert body[0] == len(body) - 3 and body[1] & SECURED_BIT
    signed, tag = body[:-SERIAL_MAC], body[-SERIAL_MAC:]
    assert tag == cmac(key, signed, SERIAL_MAC)
    return body[1] & ~SECURED_BIT, signed[3:-3], body[2] | int.from_bytes(signed[-3:], "little") << 8


def batch(rng: random.Random) -> SensorBatch:
    ranges = tuple(rng.choice((300, 300, 150, 12)) for _ in range(3))
    return SensorBatch(ranges, PositionFix(rng.uniform(0, 0.4), rng.uniform(0, 0.4)), HeadingReading(0.1))


def can_ticks(n: int, seed: int = 3) -> list[list[tuple[int, bytes]]]:
    rng, encoder = random.Random(seed), can_codec.CanSensorEncoder()
    return [encoder.encode(batch(rng)) for _ in range(n)]


def keyed(library: Path, key: Key) -> FirmwareStep:
    step = FirmwareStep(library, CONFIG)
    step.set_key(key)
    return step


# --- CAN ----------------------------------------------------------------------------------------


def test_secured_can_steers_as_the_plain_step_and_sends_frames_that_verify(library: Path, key: Key) -> None:
    plain, secured = FirmwareStep(library, CONFIG), keyed(library, key)
    modes = set()
    for tick, frames in enumerate(can_ticks(60)):
        out_plain = plain.step([Frame(*f) for f in frames], tick)
        out_secured = secured.step([secure_can(i, d, 1000 + tick, key) for i, d in frames], tick)
        assert (secured.decision.mode, secured.decision.steering_cdeg) == (
            plain.decision.mode,
            plain.decision.steering_cdeg,
        )
        assert [i - SECURED_OFFSET for i, _ in out_secured] == [i for i, _ in out_plain]
        for (frame_id, data), (_, plain_data) in zip(out_secured, out_plain, strict=True):
            assert open_can(frame_id, data, key) == tick  # the step's own FV: one per step from 0
            assert data[:7] == plain_data[:7]  # signals and counter byte (= tick & 0xFF here) unchanged
        modes.add(Mode(secured.decision.mode))
    assert secured.rejected == {} and {Mode.GOAL, Mode.AVOID} <= modes


def _taken(step: FirmwareStep, frame: Frame, tick: int) -> bool:
    before = sum(step.rejected.values())
    step.step([frame], tick)
    return sum(step.rejected.values()) == before


def test_one_flipped_bit_anywhere_is_rejected_and_moves_nothing(library: Path, key: Key) -> None:
    """Every bit of the 16 bytes and of the id: a flip is never taken (checksum, mac or id); the FV stays."""
    frames = can_ticks(2)
    (sonar_id, sonar), *_ = frames[1]
    good = secure_can(sonar_id, sonar, 7, key)
    reasons: set[str] = set()
    for bit in range(16 * 8 + 11):
        step = keyed(library, key)
        assert _taken(step, secure_can(sonar_id, frames[0][0][1], 6, key), 0)
        data, frame_id = bytearray(good.data), good.arbitration_id
        if bit < 128:
            data[bit // 8] ^= 1 << (bit % 8)
        else:
            frame_id ^= 1 << (bit - 128)
        assert not _taken(step, Frame(frame_id, bytes(data)), 1), bit
        reasons |= set(step.rejected)
        assert step.get_freshness().can_rx[0] == 6  # the rejected frame moved no FV
        assert _taken(step, good, 2)  # and the genuine frame is still taken after it
    assert {"checksum", "mac", "unknown_id"} <= reasons <= {"checksum", "mac", "unknown_id", "dlc"}


def test_wrong_key_plain_frames_and_replays_are_rejected_by_reason(library: Path, key: Key, other_key: Key) -> None:
    (sonar_id, sonar), (position_id, position), _ = can_ticks(1)[0]
    step = keyed(library, key)
    step.step([secure_can(sonar_id, sonar, 5, other_key)], 0)
    step.step([Frame(position_id, position)], 1)  # a plain frame with a good CRC
    assert step.rejected == {"mac": 1, "unauthenticated": 1}
    assert step.decision.mode == Mode.STOP
    step.step([secure_can(sonar_id, sonar, 5, key)], 2)
    step.step([secure_can(sonar_id, sonar, 5, key)], 3)  # the same frame again
    step.step([secure_can(sonar_id, sonar, 4, key)], 4)  # an older one
    assert step.rejected == {"mac": 1, "unauthenticated": 1, "alive_repeat": 1, "alive_backwards": 1}
    assert _taken(step, secure_can(sonar_id, sonar, 5 + 300, key), 5)  # frames lost: a jump ahead is taken
    assert not _taken(step, secure_can(sonar_id, sonar, 306 + 2**31, key), 6)  # half the FV space on: backwards
    for tick in range(7, 20):
        step.step([], tick)
    assert not _taken(step, secure_can(sonar_id, sonar, 306, key), 20)  # one count on, 15 ticks later: late
    assert step.rejected == {"mac": 1, "unauthenticated": 1, "alive_repeat": 1, "alive_backwards": 2, "alive_late": 1}


def test_there_is_no_resync_a_backwards_sender_stays_rejected(library: Path, key: Key) -> None:
    """The plain counter adopts a new base after a run of frames; the secured FV never does."""
    ticks = can_ticks(40)
    step = keyed(library, key)
    for tick in range(10):
        step.step([secure_can(i, d, 5000 + tick, key) for i, d in ticks[tick]], tick)
    assert step.rejected == {}
    for tick in range(10, 40):  # a rebooted sender counting from 0 again, in perfect sequence
        step.step([secure_can(i, d, tick - 10, key) for i, d in ticks[tick]], tick)
        assert not step.rejected.keys() - {"alive_backwards"}
    assert step.rejected["alive_backwards"] == 30 * 3 and step.decision.mode == Mode.STOP


def test_secured_frames_without_a_key_are_unknown_ids_as_before(library: Path, key: Key) -> None:
    (sonar_id, sonar), *_ = can_ticks(1)[0]
    step = FirmwareStep(library, CONFIG)
    step.step([secure_can(sonar_id, sonar, 1, key)], 0)
    assert step.rejected == {"unknown_id": 1}


def test_the_freshness_survives_a_reboot(library: Path, key: Key) -> None:
    ticks = can_ticks(30)
    first = keyed(library, key)
    for tick in range(20):
        first.step([secure_can(i, d, 100 + tick, key) for i, d in ticks[tick]], tick)
    stored = first.get_freshness()
    assert stored.tx_next == 20 and list(stored.can_rx) == [119] * 3 and list(stored.can_rx_accepted) == [1] * 3
    stored.tx_next += 1024  # the recipe: the sender's reservation
    rebooted = keyed(library, key)
    rebooted.set_freshness(stored)
    recorded = [secure_can(i, d, 119, key) for i, d in ticks[19]]
    out = rebooted.step(recorded, 0)  # the last frames before the reboot, replayed
    assert rebooted.rejected == {"alive_repeat": 3}
    assert open_can(*out[0], key) == 20 + 1024  # the restored tx FV, then one per step
    out = rebooted.step([secure_can(i, d, 125, key) for i, d in ticks[20]], 1)
    assert rebooted.rejected == {"alive_repeat": 3} and open_can(*out[0], key) == 20 + 1025


def test_clearing_the_key_wipes_it_and_returns_to_plain_frames(library: Path, key: Key) -> None:
    step = keyed(library, key)
    assert any(step.state.mac.round_keys)
    step.clear_key()
    assert not any(step.state.mac.round_keys) and not any(step.state.mac.k1) and not any(step.state.mac.k2)
    (frame_id, data), *_ = can_ticks(1)[0]
    out = step.step([Frame(frame_id, data)], 0)
    assert step.rejected == {} and all(len(d) == 8 and i < SECURED_OFFSET for i, d in out)


# --- binary serial --------------------------------------------------------------------------------


def serial_ticks(n: int, seed: int = 4) -> list[list[bytes]]:
    rng = random.Random(seed)
    return [serial_codec.encode_sensor_frames(batch(rng), k & 0xFF, k & 0xFF) for k in range(n)]


def test_secured_serial_steers_as_the_plain_step_and_sends_frames_that_verify(library: Path, key: Key) -> None:
    plain, secured = FirmwareStep(library, CONFIG), keyed(library, key)
    for tick, frames in enumerate(serial_ticks(40)):
        out_plain = split_frames(plain.step_serial(b"".join(frames), tick))
        stream = b"".join(secure_serial(f, 70_000 + tick, key) for f in frames)
        out_secured = split_frames(secured.step_serial(stream, tick))
        assert (secured.decision.mode, secured.decision.steering_cdeg) == (
            plain.decision.mode,
            plain.decision.steering_cdeg,
        )
        assert len(out_secured) == len(out_plain)
        for frame, plain_frame in zip(out_secured, out_plain, strict=True):
            frame_type, payload, fv = open_serial(frame, key)
            assert frame_type == plain_frame[3] and payload == plain_frame[5:-2] and fv == tick
    assert secured.rejected == {}


def test_secured_serial_rejects_flips_plain_frames_wrong_keys_and_replays(
    library: Path, key: Key, other_key: Key
) -> None:
    sonar, pose = serial_ticks(2)[1]
    good = secure_serial(sonar, 9, key)
    reasons: set[str] = set()
    forgeries: set[str] = set()
    for bit in range(8 * 2, 8 * len(good)):  # every bit after the sync
        step = keyed(library, key)
        step.step_serial(secure_serial(sonar, 8, key), 0)
        flipped = bytearray(good)
        flipped[bit // 8] ^= 1 << (bit % 8)
        step.step_serial(bytes(flipped), 1)
        step.step_serial(b"", 2)  # a silent period flushes whatever is held
        assert step.rejected, bit
        assert step.get_freshness().serial_rx[0] == 8, bit
        reasons |= set(step.rejected)
        forged = serial_frame(bytes(flipped[2:-2]))  # the same flip with the CRC made right again
        if bit < 8 * (len(good) - 2):
            step.step_serial(forged, 3)
            step.step_serial(b"", 4)
            assert step.get_freshness().serial_rx[0] == 8, bit
            forgeries |= set(step.rejected) - reasons
    assert "checksum" in reasons and "mac" in forgeries
    step = keyed(library, key)
    step.step_serial(secure_serial(sonar, 9, other_key) + pose, 0)
    step.step_serial(good + good + secure_serial(sonar, 8, key), 1)
    assert step.rejected == {"mac": 1, "unauthenticated": 1, "seq_repeat": 1, "seq_backwards": 1}


def test_the_serial_freshness_survives_a_reboot(library: Path, key: Key) -> None:
    first = keyed(library, key)
    for tick, frames in enumerate(serial_ticks(12)):
        first.step_serial(b"".join(secure_serial(f, 300 + tick, key) for f in frames), tick)
    stored = first.get_freshness()
    assert list(stored.serial_rx) == [311, 311] and stored.tx_next == 12
    stored.serial_rx[0] += 10  # the recipe after an unclean stop: the interval added
    rebooted = keyed(library, key)
    rebooted.set_freshness(stored)
    sonar, pose = serial_ticks(13)[12]
    rebooted.step_serial(secure_serial(sonar, 315, key) + secure_serial(pose, 311, key), 0)
    assert rebooted.rejected == {"seq_backwards": 1, "seq_repeat": 1}
    rebooted.step_serial(secure_serial(sonar, 322, key) + secure_serial(pose, 312, key), 1)
    assert rebooted.rejected == {"seq_backwards": 1, "seq_repeat": 1}


# --- sanitizers -----------------------------------------------------------------------------------


def exercise(library: Path, key_file: Path) -> None:
    """Secured traffic with forgeries and bit flips, both protocols, and the goal extremes (ASan/UBSan run)."""
    key = load_key(key_file)
    rng = random.Random(5)
    step = keyed(library, key)
    for tick, frames in enumerate(can_ticks(300)):
        secured = [secure_can(i, d, tick, key) for i, d in frames]
        noisy = [Frame(f.arbitration_id, bytes(b ^ (rng.random() < 0.02) for b in f.data)) for f in secured]
        step.step([*noisy, Frame(*frames[0])], tick)
    serial = keyed(library, key)
    for tick, frames in enumerate(serial_ticks(300)):
        stream = bytearray(b"".join(secure_serial(f, tick, key) for f in frames))
        stream[rng.randrange(len(stream))] ^= rng.randrange(256) if rng.random() < 0.3 else 0
        serial.step_serial(bytes(stream[: rng.randrange(len(stream) + 1)]), tick)
    extreme = FirmwareStep(library, WIDE)
    extreme.set_goal(2**31 - 1, -(2**31))
    for tick, frames in enumerate(_limit_ticks(-goal.POSITION_LIMIT_MM, goal.POSITION_LIMIT_MM, 5)):
        extreme.step(frames, tick)
    assert extreme.decision.distance_mm > 0


def test_the_secured_step_is_clean_under_asan_and_ubsan(tmp_path: Path) -> None:
    sanitized = build_library(tmp_path / "asan", sanitize=True)
    key_file = generate_key(tmp_path / "asan.key")
    code = (
        "from pathlib import Path; from tests.firmware.test_secoc import exercise; "
        f"exercise(Path({str(sanitized)!r}), Path({str(key_file)!r}))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=sanitizer_env(), timeout=300, check=False
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "runtime error" not in done.stderr


# --- the goal at the int32 extremes ---------------------------------------------------------------


def _limit_ticks(north_mm: int, east_mm: int, n: int) -> list[list[Frame]]:
    fix = PositionFix(north_mm / goal.MM_PER_M, east_mm / goal.MM_PER_M)
    encoder = can_codec.CanSensorEncoder()
    return [
        [Frame(*f) for f in encoder.encode(SensorBatch((300, 300, 300), fix, HeadingReading(0.5)))] for _ in range(n)
    ]


LIMIT = goal.POSITION_LIMIT_MM
WIDE = ControllerConfig(goal_ne=(0.0, 0.0), workspace_ne_m=(-LIMIT / 1000, LIMIT / 1000, -LIMIT / 1000, LIMIT / 1000))
EXTREMES = [
    ((2**31 - 1, 2**31 - 1), (-LIMIT, -LIMIT)),
    ((-(2**31), -(2**31)), (LIMIT, LIMIT)),
    ((2**31 - 1, -(2**31)), (-LIMIT, LIMIT)),
    ((1_600_000_000, 1_600_000_000), (0, 0)),  # the report: a negative distance latched ARRIVED
    ((LIMIT, -LIMIT), (-LIMIT, LIMIT)),
]


@pytest.mark.parametrize(("goal_mm", "position_mm"), EXTREMES)
def test_a_goal_beyond_the_limits_is_clamped_as_the_python_controller_takes_it(
    library: Path, goal_mm: tuple[int, int], position_mm: tuple[int, int]
) -> None:
    wide = WIDE
    clamped = tuple(max(-LIMIT, min(LIMIT, v)) for v in goal_mm)
    step = FirmwareStep(library, wide)
    assert step.set_goal(*goal_mm) is (clamped == goal_mm)
    assert tuple(step.state.config.goal_mm) == clamped
    model = PythonStep(wide)
    model.controller.set_goal((clamped[0] / goal.MM_PER_M, clamped[1] / goal.MM_PER_M))
    for tick, frames in enumerate(_limit_ticks(*position_mm, 8)):
        assert step.step(frames, tick) == model.step(frames, tick)
        assert step.decision.distance_mm == round(model.controller.last_distance_m * goal.MM_PER_M)
    assert step.decision.mode == Mode.GOAL and step.decision.distance_mm > 0


def test_init_clamps_a_config_goal_beyond_the_limits(library: Path) -> None:
    step = FirmwareStep(library, CONFIG)
    config = integer_config(CONFIG)
    config.goal_mm[0], config.goal_mm[1] = 2**31 - 1, -(2**31)
    ctypes.CDLL(str(library)).pqlf_init(ctypes.byref(step.state), ctypes.byref(config))
    assert tuple(step.state.config.goal_mm) == (LIMIT, -LIMIT)


# --- the ctypes mirror ------------------------------------------------------------------------------


def test_the_ctypes_state_is_the_c_layout(library: Path, tmp_path: Path) -> None:
    """controller/firmware.py's State, CanFrame and Freshness have the C structs' sizes and offsets."""
    from controller.firmware import CanFrame, Freshness, State

    fields = {"pqlf_state": State, "pqlf_can_frame": CanFrame, "pqlf_freshness": Freshness}
    lines = ["#include <stddef.h>", "#include <stdio.h>", '#include "pqlf_controller.h"', "int main(void) {"]
    for c_name, py in fields.items():
        lines.append(f'    printf("{c_name} %zu\\n", sizeof({c_name}));')
        for name, *_ in py._fields_:
            lines.append(f'    printf("{c_name}.{name} %zu\\n", offsetof({c_name}, {name}));')
    (tmp_path / "layout.c").write_text("\n".join([*lines, "    return 0;", "}", ""]))
    binary = tmp_path / "layout"
    subprocess.run(
        ["gcc", "-std=c99", f"-I{library.parent}", str(tmp_path / "layout.c"), "-o", str(binary)], check=True
    )
    got = dict(
        line.split()
        for line in subprocess.run([str(binary)], capture_output=True, text=True, check=True).stdout.splitlines()
    )
    for c_name, py in fields.items():
        assert int(got[c_name]) == ctypes.sizeof(py), c_name
        for name, *_ in py._fields_:
            assert int(got[f"{c_name}.{name}"]) == getattr(py, name).offset, f"{c_name}.{name}"


def test_the_python_models_secured_frames_are_taken_and_the_ones_crafted_here_are_its(library: Path, key: Key) -> None:
    """The lead's encoders (controller/codecs) and this file's spec reading give the same bytes; the C takes them."""
    rng, encoder = random.Random(8), can_codec.CanSensorEncoder(key=key, first_fv=40)
    plain_encoder = can_codec.CanSensorEncoder()
    step = keyed(library, key)
    for tick in range(30):
        readings = batch(rng)
        secured, plain = encoder.encode(readings), plain_encoder.encode(readings)
        assert [Frame(*f) for f in secured] == [secure_can(i, d, 40 + tick, key) for i, d in plain]
        step.step([Frame(*f) for f in secured], tick)
        sonar, _pose = serial_codec.encode_sensor_frames(readings, tick, tick)
        fv = 900 + tick
        assert serial_codec.build_secured_frame(key, sonar[3], fv, sonar[5:-2]) == secure_serial(sonar, fv, key)
    assert step.rejected == {} and step.decision.mode != Mode.STOP
