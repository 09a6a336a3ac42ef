"""MAVLink 2 signing on the MAVLink link, with real pymavlink over UDP on 127.0.0.1 only.

Keys are made under tmp_path by ``generate_key``; the attacker is a socket of its own or, for a spoofed
source address, the robot's own socket (the strongest spoof: the datagram comes from the peer's address).
Captured traffic is what the robot link really sent (a tap on its writer).
"""

from __future__ import annotations

import json
import random
import select
import socket
import struct
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from controller.keys import generate_key, load_key
from controller.links import open_link
from controller.links.mavlink_link import MavlinkLink
from controller.links.mavlink_signing import (
    LINK_IDS,
    RESUME_MARGIN,
    SAVE_EVERY_POLLS,
    TIMESTAMP_LIMIT,
    MavlinkSigning,
    frame_signature,
    frame_stream,
    secret_key,
    wall_timestamp,
)
from controller.messages import Mode, Sonar, SonarReading, SteeringCommand
from controller.security import Key

LOCALHOST = "127.0.0.1"


class Tap:
    """Records every datagram a link writes (the attacker reads the medium), and writes it on."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer
        self.sent: list[bytes] = []

    def write(self, buf: bytes) -> int:
        self.sent.append(bytes(buf))
        return int(self.writer.write(buf))


def make_key(tmp_path: Path, name: str = "link.key") -> Key:
    return load_key(generate_key(tmp_path / name))


def port_of(link: MavlinkLink) -> int:
    return int(link.connection.port.getsockname()[1])


def wait(link: MavlinkLink) -> None:
    select.select([link.connection.port], [], [], 1.0)
    time.sleep(0.002)  # the datagrams behind the first


def open_signed_pair(key: Key, tmp_path: Path | None = None) -> tuple[MavlinkLink, MavlinkLink, Tap]:
    fresh = (lambda role: None) if tmp_path is None else (lambda role: tmp_path / f"{role}.fv")
    controller = open_link(f"mavlink:udpin:{LOCALHOST}:0", key=key, freshness=fresh("controller"))
    robot = open_link(f"mavlink:udpout:{LOCALHOST}:{port_of(controller)}", "robot", key=key, freshness=fresh("robot"))
    assert isinstance(controller, MavlinkLink) and isinstance(robot, MavlinkLink)
    tap = Tap(robot.connection.mav.file)
    robot.connection.mav.file = tap
    return controller, robot, tap


@pytest.fixture
def key(tmp_path: Path) -> Key:
    return make_key(tmp_path)


@pytest.fixture
def signed(key: Key):
    controller, robot, tap = open_signed_pair(key)
    yield controller, robot, tap
    robot.close()
    controller.close()


def front(cm: int) -> list[SonarReading]:
    return [SonarReading(Sonar.FRONT, cm)]


def exchange(controller: MavlinkLink, robot: MavlinkLink, cm: int = 100) -> list[Any]:
    """One tick: the robot sends a front range, the controller polls it; what the controller got."""
    assert robot.send_readings(front(cm))
    wait(controller)
    return controller.poll()


def distance_frame(mav: Any, cm: int, time_ms: int) -> bytes:
    msg = mavlink2.MAVLink_distance_sensor_message(time_ms, 0, 765, cm, 1, 1, mavlink2.MAV_SENSOR_ROTATION_NONE, 255)
    return bytes(msg.pack(mav))


def key_holder(key: Key, sysid: int = 1, compid: int = 1, link_id: int = 2, stamp: int | None = None) -> Any:
    """A pymavlink MAVLink that signs as someone holding the key would (the real peer's bytes)."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key = secret_key(key)
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = wall_timestamp(time.time()) if stamp is None else stamp
    return mav


def with_crc(frame: bytearray, crc_extra: int) -> bytes:
    """``frame`` (a signed MAVLink 2 frame) with its checksum recomputed: the attacker knows the CRC."""
    from pymavlink.generator.mavcrc import x25crc

    end = len(frame) - 13 - 2
    crc = x25crc(bytes(frame[1:end]))
    crc.accumulate(bytes([crc_extra]))
    frame[end : end + 2] = struct.pack("<H", crc.crc)
    return bytes(frame)


def distance_datagrams(tap: Tap) -> list[bytes]:
    return [d for d in tap.sent if d[7] == mavlink2.MAVLINK_MSG_ID_DISTANCE_SENSOR]


# --- signed traffic works -------------------------------------------------------------------------


def test_signed_traffic_works_both_ways(signed) -> None:
    controller, robot, tap = signed
    for tick in range(5):
        assert exchange(controller, robot, 100 + tick) == front(100 + tick)
        assert controller.send_command(SteeringCommand(tick, Mode.GOAL, 0, 10.0, 0.2))
        wait(robot)
        (command,) = robot.poll_commands()
        assert command.tick == tick and command.steering_deg == 10.0
    assert controller.rejected == {} and robot.rejected == {}
    assert all(d[2] & mavlink2.MAVLINK_IFLAG_SIGNED for d in tap.sent)  # every frame out is signed
    streams, stamps = zip(*(frame_stream(d) for d in tap.sent), strict=True)
    assert set(streams) == {(LINK_IDS["robot"], 1, 1)}
    assert list(stamps) == sorted(set(stamps))  # strictly increasing
    assert abs(stamps[0] - wall_timestamp(time.time())) < 10 * 100_000  # the wall clock, within 10 s


def test_the_secret_is_the_documented_derivation(key: Key) -> None:
    import hashlib

    assert secret_key(key) == hashlib.sha256(b"pqlf MAVLink 2 signing key v1\x00" + key.material()).digest()
    assert len(secret_key(key)) == 32


# --- what is rejected ----------------------------------------------------------------------------


def test_unsigned_frames_are_rejected_even_from_the_peer_address(signed) -> None:
    controller, robot, _ = signed
    assert exchange(controller, robot) == front(100)
    plain = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    robot.connection.port.sendto(distance_frame(plain, 5, 10_000), robot.connection.destination_addr)
    v1 = mavlink2.MAVLink_heartbeat_message(10, 0, 0, 0, 4, 3).pack(plain, force_mavlink1=True)
    robot.connection.port.sendto(bytes(v1), robot.connection.destination_addr)
    wait(controller)
    assert controller.poll() == []
    assert controller.rejected == {"unsigned": 2}


def test_a_wrong_key_is_a_bad_signature(signed, tmp_path: Path) -> None:
    controller, robot, _ = signed
    other = key_holder(make_key(tmp_path, "other.key"))
    robot.connection.port.sendto(distance_frame(other, 5, 0), robot.connection.destination_addr)
    wait(controller)
    assert controller.poll() == []
    assert controller.rejected == {"signature": 1}
    assert controller.peer_address is None  # a frame that does not verify binds nothing


def test_a_tampered_frame_with_a_fixed_checksum_is_rejected(signed) -> None:
    controller, robot, tap = signed
    assert exchange(controller, robot, 10) == front(10)
    frame = bytearray(distance_datagrams(tap)[-1])
    frame[10 + 8 : 10 + 10] = struct.pack("<H", 300)  # current_distance: 10 cm → 300 cm
    # the signing timestamp one higher too, so that only the signature can catch it
    stamp = int.from_bytes(frame[-12:-6], "little") + 1
    frame[-12:-6] = stamp.to_bytes(6, "little")
    forged = with_crc(frame, mavlink2.MAVLink_distance_sensor_message.crc_extra)
    robot.connection.port.sendto(forged, robot.connection.destination_addr)
    wait(controller)
    assert controller.poll() == []
    assert controller.rejected == {"signature": 1}


def test_replays_with_the_same_or_an_older_timestamp_are_rejected(signed) -> None:
    controller, robot, tap = signed
    for cm in (300, 301, 302):
        assert exchange(controller, robot, cm) == front(cm)
    first, *_, latest = distance_datagrams(tap)
    for datagram in (latest, first):  # the same timestamp as the newest accepted, then an older one
        robot.connection.port.sendto(datagram, robot.connection.destination_addr)
    wait(controller)
    assert controller.poll() == []
    assert controller.rejected == {"replay": 2}
    assert exchange(controller, robot, 10) == front(10)


def test_our_own_frames_sent_back_are_reflected(signed) -> None:
    controller, robot, _ = signed
    assert exchange(controller, robot) == front(100)
    ctap = Tap(controller.connection.mav.file)
    controller.connection.mav.file = ctap
    controller.send_command(SteeringCommand(1, Mode.GOAL, 0, 0.0, 0.2))
    for datagram in ctap.sent:
        robot.connection.port.sendto(datagram, robot.connection.destination_addr)
    wait(controller)
    assert controller.poll() == []
    assert controller.rejected == {"reflected": len(ctap.sent)}


def test_a_new_stream_more_than_a_minute_old_is_rejected(signed, key: Key) -> None:
    controller, _, _ = signed
    old = key_holder(key, compid=2, stamp=wall_timestamp(time.time() - 120))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sender.sendto(distance_frame(old, 5, 0), (LOCALHOST, port_of(controller)))
        wait(controller)
        assert controller.poll() == []
        assert controller.rejected == {"old_timestamp": 1}
    finally:
        sender.close()


# --- the one-datagram permanent STOP ------------------------------------------------------------


def huge_timestamp_forgery(sysid: int = 1, compid: int = 1, link_id: int = 2) -> bytes:
    """The attack: a well-formed signed frame, a bad signature, timestamp 2^48 − 10."""
    stranger = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    stranger.signing.secret_key = bytes(32)
    stranger.signing.sign_outgoing = True
    stranger.signing.link_id = link_id
    stranger.signing.timestamp = TIMESTAMP_LIMIT - 10
    return distance_frame(stranger, 300, 0)


def test_pymavlink_alone_is_locked_out_by_the_huge_timestamp(key: Key) -> None:
    """Why our check runs first: pymavlink's own check keeps the forged timestamp (the bug this works around)."""
    receiver = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    receiver.signing.secret_key = secret_key(key)
    genuine = key_holder(key)
    assert receiver.decode(bytearray(distance_frame(genuine, 10, 0))).current_distance == 10
    with pytest.raises(mavlink2.MAVError):
        receiver.decode(bytearray(huge_timestamp_forgery()))
    with pytest.raises(mavlink2.MAVError):  # the real peer's next frame: rejected, and forever
        receiver.decode(bytearray(distance_frame(genuine, 10, 100)))


def test_the_huge_timestamp_forgery_does_not_lock_the_peer_out(signed) -> None:
    controller, robot, _ = signed
    assert exchange(controller, robot, 10) == front(10)
    robot.connection.port.sendto(huge_timestamp_forgery(), robot.connection.destination_addr)
    wait(controller)
    assert controller.poll() == []
    assert controller.rejected == {"signature": 1}
    for tick in range(3):  # the real, correctly signed peer on the next ticks
        assert exchange(controller, robot, 11 + tick) == front(11 + tick)
    assert controller.rejected == {"signature": 1}


# --- the peer binding ---------------------------------------------------------------------------


def test_a_port_claiming_the_peers_sysid_first_never_becomes_the_peer(key: Key, tmp_path: Path) -> None:
    controller = open_link(f"mavlink:udpin:{LOCALHOST}:0", key=key)
    target = (LOCALHOST, port_of(controller))
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind((LOCALHOST, 0))
    forger = key_holder(make_key(tmp_path, "attacker.key"))
    plain = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        for tick in range(3):  # heard before the real peer, signed with the wrong key and unsigned
            attacker.sendto(distance_frame(forger, 300, tick * 100), target)
            attacker.sendto(distance_frame(plain, 300, tick * 100 + 1), target)
        wait(controller)
        assert controller.poll() == [] and controller.peer_address is None
        robot = open_link(f"mavlink:udpout:{LOCALHOST}:{target[1]}", "robot", key=key)
        try:
            assert exchange(controller, robot, 10) == front(10)
            assert controller.peer_address == (LOCALHOST, robot.connection.port.getsockname()[1])
            attacker.sendto(distance_frame(forger, 300, 1000), target)
            assert exchange(controller, robot, 10) == front(10)
        finally:
            robot.close()
        assert controller.rejected == {"signature": 3, "unsigned": 3}
        assert controller.events["foreign_address"] == 1  # after the real peer was bound
    finally:
        attacker.close()
        controller.close()


# --- fuzz -----------------------------------------------------------------------------------------


def mutate(rng: random.Random, frame: bytes) -> bytes:
    """A datagram made from a signed frame by a mutation that leaves no intact copy of it inside.

    (A datagram that still holds the genuine, fresh frame, e.g. with bytes appended, carries an authentic
    frame: accepting that is right.)
    """
    while frame in (mutated := _mutation(rng, frame)):
        pass
    return mutated


def _mutation(rng: random.Random, frame: bytes) -> bytes:
    """Flipped bits, overwritten, inserted or cut bytes, a fixed CRC, or a spoiled signature block."""
    data = bytearray(frame)
    kind = rng.randrange(5)
    if kind == 0:
        for _ in range(rng.randint(1, 3)):
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    elif kind == 1:
        start = rng.randrange(len(data))
        data[start : start + rng.randint(1, 8)] = rng.randbytes(rng.randint(1, 8))
    elif kind == 2:
        del data[rng.randrange(1, len(data)) :]
    elif kind == 3:
        index = rng.randrange(10, len(data) - 13)
        data[index] ^= 1 + rng.randrange(255)
        data = bytearray(with_crc(data, mavlink2.MAVLink_distance_sensor_message.crc_extra))
    else:
        data[-rng.randint(1, 13)] ^= 1 + rng.randrange(255)  # the signature block
    return bytes(data)


def test_ten_thousand_mutated_signed_datagrams_are_never_accepted(signed) -> None:
    controller, robot, tap = signed
    assert exchange(controller, robot, 10) == front(10)
    rng = random.Random(27)
    real_writer, tap.writer = tap.writer, _Null()
    for cm in (300, 301, 302, 303):  # genuine frames the controller never sees: only a mutation can spoil them
        robot.send_readings(front(cm))
    tap.writer = real_writer
    originals = distance_datagrams(tap)
    streams = controller.signing.streams
    deadline = time.monotonic() + 60
    sent = 0
    while sent < 10_000 and time.monotonic() < deadline:
        for _ in range(64):
            robot.connection.port.sendto(mutate(rng, rng.choice(originals)), robot.connection.destination_addr)
            sent += 1
        wait(controller)
        assert controller.poll() == [], f"a mutated datagram was accepted after {sent}"
    assert sent >= 10_000  # bounded: 60 s at most, about 1 s here
    assert sum(controller.accepted.values()) == 1  # the one genuine reading before the fuzz
    assert sum(controller.rejected.values()) >= 10_000
    assert controller.rejected["signature"] > 5000  # most mutations only the signature catches
    assert controller.signing.streams == streams  # no rejected datagram moved a stream's timestamp


class _Null:
    """A writer that sends nothing: frames the robot signs but the controller never receives."""

    def write(self, buf: bytes) -> int:
        return len(buf)


# --- freshness across restarts --------------------------------------------------------------------


class FakeWallClock:
    """The wall clock a sender's board reads; it can go back (no RTC after a reboot)."""

    def __init__(self, now_s: float) -> None:
        self.now_s = now_s

    def __call__(self) -> float:
        return self.now_s


def test_the_signing_timestamp_survives_a_reboot_with_a_clock_that_went_back(key: Key, tmp_path: Path) -> None:
    path = tmp_path / "robot.fv"
    clock = FakeWallClock(1.9e9)
    first = MavlinkSigning(key, (1, 1), path, clock)
    mav = key_holder(key, stamp=first.start_timestamp())
    used = []
    for _ in range(50):
        first.before_send(mav)
        used.append(mav.signing.timestamp)
        mav.signing.timestamp += 1  # what pymavlink's sign_packet does per frame
        clock.now_s += 0.1
    # an unclean stop: no close(); the board restarts with its clock an hour back
    second = MavlinkSigning(key, (1, 1), path, FakeWallClock(1.9e9 - 3600))
    assert second.start_timestamp() > max(used)
    assert json.loads(path.read_text())["tx_reserved"] > max(used)


def test_a_receiver_restart_with_a_freshness_file_still_rejects_a_replay(key: Key, tmp_path: Path) -> None:
    controller, robot, tap = open_signed_pair(key, tmp_path)
    try:
        for cm in (300, 301):
            assert exchange(controller, robot, cm) == front(cm)
        captured = distance_datagrams(tap)[-1]
    finally:
        controller.close()  # a clean close saves the streams
    port = int(robot.connection.destination_addr[1])
    restarted = open_link(f"mavlink:udpin:{LOCALHOST}:{port}", key=key, freshness=tmp_path / "controller.fv")
    bare = None
    try:
        robot.connection.port.sendto(captured, robot.connection.destination_addr)
        wait(restarted)
        assert restarted.poll() == [] and restarted.rejected == {"replay": 1}
        assert exchange(restarted, robot, 10) == front(10)  # the real peer goes on
    finally:
        restarted.close()
    # without the file the same replay would pass once: the documented limit of a wall-clock start
    bare = open_link(f"mavlink:udpin:{LOCALHOST}:{port}", key=key, fv="memory")
    try:
        robot.connection.port.sendto(captured, robot.connection.destination_addr)
        wait(bare)
        assert bare.poll() == front(301)
    finally:
        bare.close()
        robot.close()


def test_loaded_streams_are_exact_after_a_clean_close_and_a_margin_higher_after_a_crash(
    key: Key, tmp_path: Path
) -> None:
    path = tmp_path / "controller.fv"
    receiver = MavlinkSigning(key, (1, 191), path)
    receiver.commit((2, 1, 1), 1000)
    receiver.close()
    reopened = MavlinkSigning(key, (1, 191), path)
    assert reopened.streams == {(2, 1, 1): 1000}
    for _ in range(SAVE_EVERY_POLLS):  # it accepts more, saves, then dies without close()
        reopened.commit((2, 1, 1), 5000)
        reopened.end_poll()
    assert MavlinkSigning(key, (1, 191), path).streams == {(2, 1, 1): 5000 + RESUME_MARGIN}
    crashed_at_once = MavlinkSigning(key, (1, 191), path)  # opened, and died before any save
    del crashed_at_once
    assert MavlinkSigning(key, (1, 191), path).streams == {(2, 1, 1): 5000 + 3 * RESUME_MARGIN}


def test_a_broken_freshness_file_is_refused_by_name(key: Key, tmp_path: Path) -> None:
    path = tmp_path / "controller.fv"
    path.write_text('{"schema": "pqlf-mavlink-freshness", "version": 1, "tx_reserved": -5, "streams": []}')
    with pytest.raises(ValueError, match=r"controller\.fv"):
        open_link(f"mavlink:udpin:{LOCALHOST}:0", key=key, freshness=path)
    with pytest.raises(ValueError, match="needs a key"):
        open_link(f"mavlink:udpin:{LOCALHOST}:0", freshness=tmp_path / "x.fv")


def test_no_key_byte_in_the_freshness_file_or_a_repr(key: Key, tmp_path: Path) -> None:
    controller, robot, _ = open_signed_pair(key, tmp_path)
    try:
        assert exchange(controller, robot) == front(100)
        shown = repr(controller.signing) + repr(robot.signing)
    finally:
        controller.close()
        robot.close()
    secrets = (key.material(), secret_key(key))
    for path in (tmp_path / "controller.fv", tmp_path / "robot.fv"):
        blob = path.read_bytes()
        assert not any(s in blob or s.hex().encode() in blob for s in secrets)
    assert not any(s.hex() in shown for s in secrets)
    with pytest.raises(TypeError):
        import pickle

        pickle.dumps(controller.signing)


def test_frame_signature_is_what_pymavlink_signs(key: Key) -> None:
    frame = distance_frame(key_holder(key), 42, 0)
    assert frame_signature(secret_key(key), frame) == frame[-6:]
