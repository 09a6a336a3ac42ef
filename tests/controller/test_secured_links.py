"""Secured CAN and serial links: only authentic, fresh frames are acted on (docs/SECURITY.md)."""

from __future__ import annotations

import itertools
import json
import os
import time
from collections.abc import Iterator
from pathlib import Path

import can
import cantools
import pytest

from controller.codecs import can_codec, serial_codec
from controller.codecs.common import group_readings
from controller.errors import FrameError, KeyFileError
from controller.freshness import RX_EVERY, TX_RESERVE, Freshness, FreshnessFileError
from controller.keys import generate_key, load_key
from controller.links import open_link
from controller.links.can_link import CanLink
from controller.links.serial_link import SerialLink, pty_pair
from controller.messages import HeadingReading, Mode, PositionFix, Reading, Sonar, SonarReading, SteeringCommand
from controller.security import Key

READINGS: list[Reading] = [
    SonarReading(Sonar.LEFT, 120),
    SonarReading(Sonar.FRONT, 10),
    SonarReading(Sonar.RIGHT, 200),
    PositionFix(1.5, -2.25),
    HeadingReading(0.5),
]
_channels = itertools.count()


@pytest.fixture
def key(tmp_path: Path) -> Key:
    return load_key(generate_key(tmp_path / "link.key"))


@pytest.fixture
def other_key(tmp_path: Path) -> Key:
    return load_key(generate_key(tmp_path / "other.key"))


def _sensor_frames(key: Key | None, fv: int) -> list[tuple[int, bytes]]:
    encoder = can_codec.CanSensorEncoder(key, first_fv=fv)
    return encoder.encode(group_readings(READINGS))


# --- the CAN frames ------------------------------------------------------------------------------


def test_a_secured_frame_is_fd_16_bytes_that_cantools_decodes(key: Key) -> None:
    db = cantools.database.load_file(str(can_codec.DBC_PATH))
    frame_id, data = _sensor_frames(key, 0x123456)[0]
    assert frame_id == can_codec.frame_id("SONAR_RANGES") + 0x400 and len(data) == 16
    decoded = db.decode_message(frame_id, data)
    assert (decoded["Left"], decoded["Front"], decoded["Right"]) == (120, 10, 200)
    assert decoded["AliveCounter"] | decoded["FreshnessHigh"] << 8 == 0x123456
    assert data[11:] == key.tag(frame_id.to_bytes(2, "little") + data[:11], 5)


def test_every_single_bit_flip_of_a_secured_frame_is_rejected(key: Key) -> None:
    for frame_id, data in _sensor_frames(key, 7):
        for bit in range(len(data) * 8):
            flipped = bytearray(data)
            flipped[bit // 8] ^= 1 << (bit % 8)
            decoder = can_codec.CanSensorDecoder(key=key)
            with pytest.raises(FrameError) as rejected:
                decoder.decode(frame_id, flipped)
            assert rejected.value.reason in ("checksum", "mac")
        assert can_codec.CanSensorDecoder(key=key).decode(frame_id, data)


def test_a_frame_made_with_another_key_is_rejected_for_its_mac(key: Key, other_key: Key) -> None:
    for frame_id, data in _sensor_frames(other_key, 1):
        with pytest.raises(FrameError, match="MAC"):
            can_codec.CanSensorDecoder(key=key).decode(frame_id, data)


def test_plain_frames_are_refused_by_a_keyed_receiver_and_secured_ones_unknown_without_a_key(key: Key) -> None:
    for frame_id, data in _sensor_frames(None, 1):
        with pytest.raises(FrameError) as rejected:
            can_codec.CanSensorDecoder(key=key).decode(frame_id, data)
        assert rejected.value.reason == "unauthenticated"
    for frame_id, data in _sensor_frames(key, 1):
        with pytest.raises(FrameError) as rejected:
            can_codec.CanSensorDecoder().decode(frame_id, data)
        assert rejected.value.reason == "unknown_id"


def test_a_recorded_frame_is_never_accepted_again_not_even_after_the_alive_counter_wraps(key: Key) -> None:
    decoder = can_codec.CanSensorDecoder(key=key)
    recorded = _sensor_frames(key, 5)
    for frame_id, data in recorded:
        decoder.decode(frame_id, data)
    for fv in (6, 5 + 256, 5 + 512):  # the sender goes on; 256 later the low byte is 5 again
        for frame_id, data in _sensor_frames(key, fv):
            decoder.decode(frame_id, data)
    for _ in range(20):  # a run of replays on schedule never confirms a new base
        for frame_id, data in recorded:
            with pytest.raises(FrameError) as rejected:
                decoder.decode(frame_id, data)
            assert rejected.value.reason == "alive_backwards"
    assert "reboot" not in decoder.events and "resync" not in decoder.events


def test_a_secured_command_decodes_on_the_robot_with_its_freshness_value(key: Key) -> None:
    command = SteeringCommand(3, Mode.AVOID, 1, 90.0, 0.0)
    frame_id, data = can_codec.encode_command(command, key, fv=1000)
    assert frame_id == can_codec.frame_id("STEERING_CMD_SEC")
    decoded = can_codec.CanCommandDecoder(key=key).decode(frame_id, data)
    assert decoded == SteeringCommand(1000, Mode.AVOID, 1, 90.0, 0.0)
    with pytest.raises(FrameError) as rejected:  # reflected to the controller: not a sensor frame
        can_codec.CanSensorDecoder(key=key).decode(frame_id, data)
    assert rejected.value.reason == "unexpected_type"


# --- the links, end to end ----------------------------------------------------------------------


@pytest.fixture
def can_pair(key: Key) -> Iterator[tuple[CanLink, CanLink, str]]:
    channel = f"secured-{os.getpid()}-{next(_channels)}"
    controller = CanLink.open(channel=channel, key=key)
    robot = CanLink.open(channel=channel, role="robot", key=key)
    yield controller, robot, channel
    controller.close()
    robot.close()


def test_keyed_can_links_carry_readings_and_commands_and_count_an_intruder(
    can_pair: tuple[CanLink, CanLink, str],
) -> None:
    controller, robot, channel = can_pair
    intruder = can.Bus(interface="virtual", channel=channel)
    try:
        robot.send_readings(READINGS)
        assert controller.poll() == READINGS
        for frame_id, data in _sensor_frames(None, 1):  # plain frames: the downgrade
            intruder.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
        assert controller.poll() == [] and controller.rejected["unauthenticated"] == 3
        assert controller.send_command(SteeringCommand(0, Mode.AVOID, 1, 90.0, 0.0))
        assert robot.poll_commands() == [SteeringCommand(0, Mode.AVOID, 1, 90.0, 0.0)]
        forged = can_codec.encode_command(SteeringCommand(1, Mode.GOAL, 0, 0.0, 0.2))
        intruder.send(can.Message(arbitration_id=forged[0], data=forged[1], is_extended_id=False))
        assert robot.poll_commands() == [] and robot.rejected["unauthenticated"] == 1
    finally:
        intruder.shutdown()


def test_a_keyed_serial_link_takes_only_authentic_frames(key: Key, other_key: Key) -> None:
    master, path = pty_pair()
    controller = SerialLink.open({"main": path}, key=key)
    robot = SerialLink({"main": master}, role="robot", key=key)
    try:
        robot.send_readings(READINGS)
        assert _poll_until(controller) == READINGS
        batch = group_readings(READINGS)
        master.write(b"".join(serial_codec.encode_sensor_frames(batch, 9, 9)))  # plain
        master.write(b"".join(serial_codec.encode_sensor_frames(batch, 9, 9, other_key)))  # wrong key
        replay = serial_codec.encode_sensor_frames(batch, 0, 0, key)  # what was sent first
        master.write(b"".join(replay))
        assert _poll_until(controller, rejections=6) == []
        assert controller.rejected == {"unauthenticated": 2, "mac": 2, "seq_repeat": 2}
        assert controller.send_command(SteeringCommand(4, Mode.AVOID, 1, 90.0, 0.0))
        assert _poll_until(robot) == [SteeringCommand(4, Mode.AVOID, 1, 90.0, 0.0)]
    finally:
        controller.close()
        robot.close()


def _poll_until(link: SerialLink, rejections: int = 0, timeout_s: float = 2.0) -> list[object]:
    """What the link receives once the pty delivered it (the first non-empty poll, or the rejections)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        items: list[object] = list(link.poll() if link.role == "controller" else link.poll_commands())
        if items or (rejections and sum(link.rejected.values()) >= rejections):
            return items
        time.sleep(0.005)
    return []


def test_every_bit_flip_of_a_secured_serial_frame_is_rejected(key: Key) -> None:
    for frame in serial_codec.encode_sensor_frames(group_readings(READINGS), 77, 77, key):
        for bit in range(len(frame) * 8):
            flipped = bytearray(frame)
            flipped[bit // 8] ^= 1 << (bit % 8)
            deframer = serial_codec.BinaryDeframer(serial_codec.MAX_SECURED_PAYLOAD)
            items = deframer.feed(bytes(flipped)) + deframer.feed(b"")
            for item in items:
                if isinstance(item, serial_codec.BinaryFrame):
                    with pytest.raises(FrameError):
                        serial_codec.authenticate_frame(item, key)


def test_a_secured_maxbotix_link_must_allow_its_unauthenticated_sonars(key: Key) -> None:
    ports = {name: pty_pair()[0] for name in ("left", "front", "right", "cmd")}
    with pytest.raises(ValueError, match="unauthenticated_sonars=allow"):
        SerialLink(ports, "maxbotix", key=key)
    link = SerialLink(ports, "maxbotix", key=key, unauthenticated_sonars=True)
    assert link.unauthenticated_sonars
    link.close()


# --- freshness across restarts ------------------------------------------------------------------


def test_a_restarted_sender_resumes_above_what_it_sent_and_a_reset_one_is_locked_out(tmp_path: Path, key: Key) -> None:
    decoder = can_codec.CanSensorDecoder(key=key)
    store = tmp_path / "robot.fv"
    sender = Freshness(store)
    for _ in range(5):
        for frame_id, data in _sensor_frames(key, sender.take_tx()):
            decoder.decode(frame_id, data)
    # a crash (no close): the restart resumes at the reservation, above everything sent
    restarted = Freshness(store)
    assert 5 <= restarted.next_tx <= 5 + TX_RESERVE
    for frame_id, data in _sensor_frames(key, restarted.take_tx()):
        assert decoder.decode(frame_id, data)
    restarted.close()
    assert Freshness(store).next_tx == restarted.next_tx  # a clean stop skips nothing
    for frame_id, data in _sensor_frames(key, 0):  # a sender whose state was lost: refused, forever
        with pytest.raises(FrameError):
            decoder.decode(frame_id, data)


def test_a_receiver_restarted_after_a_crash_accepts_no_frame_it_may_have_accepted_before(
    tmp_path: Path, key: Key
) -> None:
    url = f"can:virtual:fv-{os.getpid()}-{next(_channels)}?key={tmp_path / 'link.key'}&fv={tmp_path / 'ctl.fv'}"
    controller = open_link(url)
    sent = [_sensor_frames(key, fv) for fv in range(3 * RX_EVERY)]
    sender = can.Bus(interface="virtual", channel=url.split(":")[2].split("?")[0])
    try:
        for frames in sent:
            for frame_id, data in frames:
                sender.send(can.Message(arbitration_id=frame_id, data=data, is_fd=True, is_extended_id=False))
            assert controller.poll()
        controller.bus.shutdown()  # the process dies: no clean close of the link
        again = open_link(url)
        for frames in sent:  # everything recorded before the crash, replayed
            for frame_id, data in frames:
                sender.send(can.Message(arbitration_id=frame_id, data=data, is_fd=True, is_extended_id=False))
        assert again.poll() == [] and set(again.rejected) <= {"alive_backwards", "alive_repeat"}
        fresh = _sensor_frames(key, 3 * RX_EVERY + RX_EVERY + 1)
        for frame_id, data in fresh:
            sender.send(can.Message(arbitration_id=frame_id, data=data, is_fd=True, is_extended_id=False))
        assert again.poll() == READINGS
        again.close()
    finally:
        sender.shutdown()


def test_a_freshness_file_that_is_not_one_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "bad.fv"
    path.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(FreshnessFileError, match="refusing to guess"):
        Freshness(path)


# --- URLs and keys ------------------------------------------------------------------------------


def test_link_urls_take_a_key_file_and_refuse_a_key_others_can_read(tmp_path: Path) -> None:
    key_file = generate_key(tmp_path / "robot.key")
    link = open_link(f"can:virtual:url-{os.getpid()}?key={key_file}")
    assert isinstance(link, CanLink) and link.key == load_key(key_file)
    link.close()
    assert (tmp_path / "robot.key.fv-controller").exists()  # the default freshness file
    with pytest.raises(ValueError, match="needs key=FILE"):
        open_link(f"can:virtual:url-{os.getpid()}?fv=memory")
    key_file.chmod(0o644)
    with pytest.raises(KeyFileError, match="0644"):
        open_link(f"can:virtual:url-{os.getpid()}?key={key_file}")


def test_a_key_made_in_memory_keeps_its_freshness_in_memory_whatever_its_name(tmp_path, monkeypatch) -> None:
    from controller.keys import random_key

    monkeypatch.chdir(tmp_path)
    link = open_link(f"can:virtual:mem-{os.getpid()}", key=random_key("bench"))
    link.close()
    assert list(tmp_path.iterdir()) == []
