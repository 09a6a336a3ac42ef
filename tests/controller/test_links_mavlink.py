"""The MAVLink link over UDP on 127.0.0.1 only (never another address, never multicast).

The controller listens on an OS-chosen port (``udpin:127.0.0.1:0``); the robot and
any stranger send to it with ``udpout``.
"""

from __future__ import annotations

import random
import select
import socket
import time
import tracemalloc

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from controller.link import ControllerStatus, FaultFlag
from controller.links import open_link
from controller.links.serial_link import pty_pair
from controller.messages import HeadingReading, Mode, PositionFix, Sonar, SonarReading, SteeringCommand

LOCALHOST = "127.0.0.1"


def port_of(link) -> int:
    return link.connection.port.getsockname()[1]


def robot_address(link) -> tuple[str, int]:
    """Where the controller sees ``link``'s datagrams come from."""
    return LOCALHOST, link.connection.port.getsockname()[1]


def poll_until(poll, count: int, sock, timeout_s: float = 2.0) -> list:
    items: list = []
    deadline = time.monotonic() + timeout_s
    while len(items) < count and time.monotonic() < deadline:
        select.select([sock], [], [], 0.01)
        items += poll()
    return items


@pytest.fixture
def udp_pair():
    controller = open_link(f"mavlink:udpin:{LOCALHOST}:0")
    robot = open_link(f"mavlink:udpout:{LOCALHOST}:{port_of(controller)}", "robot")
    yield controller, robot
    robot.close()
    controller.close()


def test_both_roles_round_trip_with_heartbeats(udp_pair):
    controller, robot = udp_pair
    readings = [SonarReading(Sonar.LEFT, 12), SonarReading(Sonar.FRONT, 300), SonarReading(Sonar.RIGHT, 55)]
    readings += [PositionFix(2.5, -1.0), HeadingReading(0.75)]
    assert robot.send_readings(readings)
    got = poll_until(controller.poll, 5, controller.connection.port)
    assert got == readings
    assert controller.events["heartbeat"] == 1  # the robot's first output carries one
    command = SteeringCommand(5, Mode.AVOID, 1, 90.0, 0.2)
    controller.send_status(ControllerStatus(5, Mode.AVOID, FaultFlag.SONAR, 0, 0))
    assert controller.send_command(command)
    (decoded,) = poll_until(robot.poll_commands, 1, robot.connection.port)
    assert decoded.steering_deg == 90.0 and decoded.speed_mps == pytest.approx(0.2) and decoded.tick == 5
    assert robot.events["heartbeat"] == 1
    assert robot.controller_mode == int(Mode.AVOID) | 1 << 8
    assert controller.rejected == {} and robot.rejected == {}


def test_heartbeat_once_per_ten_outputs(udp_pair):
    controller, robot = udp_pair
    for _ in range(25):
        robot.send_readings([SonarReading(Sonar.FRONT, 100)])
    got = poll_until(controller.poll, 25, controller.connection.port)
    assert len(got) == 25
    assert controller.events["heartbeat"] == 3


def test_foreign_system_ids_are_ignored_and_counted(udp_pair):
    controller, robot = udp_pair
    stranger = open_link(f"mavlink:udpout:{LOCALHOST}:{port_of(controller)}", "robot", sysid=42)
    try:
        stranger.send_readings([SonarReading(Sonar.FRONT, 5)])
        robot.send_readings([SonarReading(Sonar.FRONT, 100)])
        got = poll_until(controller.poll, 1, controller.connection.port)
        time.sleep(0.01)
        got += controller.poll()
        assert got == [SonarReading(Sonar.FRONT, 100)]
        assert controller.rejected["foreign_sysid"] == 2  # its heartbeat and its reading
    finally:
        stranger.close()


def test_raw_bytes_written_by_pymavlink(udp_pair):
    controller, robot = udp_pair
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    good = mavlink2.MAVLink_distance_sensor_message(0, 2, 700, 33, 1, 0, mavlink2.MAV_SENSOR_ROTATION_YAW_90, 255)
    nan = mavlink2.MAVLink_attitude_message(0, 0, 0, float("nan"), 0, 0, 0)
    data = good.pack(mav)
    robot.connection.write(bytes(data[:-1]) + bytes([data[-1] ^ 0x55]))
    robot.connection.write(b"\x00\x01\x02 not mavlink")
    robot.connection.write(bytes(nan.pack(mav)))
    robot.connection.write(bytes(good.pack(mav)))
    got = poll_until(controller.poll, 1, controller.connection.port)
    assert got == [SonarReading(Sonar.RIGHT, 33)]
    assert controller.rejected == {"checksum": 1, "garbage": 1, "non_finite": 1}


def test_url_options_reach_the_link():
    link = open_link(f"mavlink:udpin:{LOCALHOST}:0?sysid=3&compid=7&peer=9&position=global&origin=47.1,8.2")
    try:
        assert link.connection.mav.srcSystem == 3 and link.connection.mav.srcComponent == 7
        assert link.peer_sysid == 9 and link.position == "global"
        assert link.origin is not None and link.origin.lat_deg == 47.1
    finally:
        link.close()


def _garbage_datagrams(rng: random.Random, mav) -> list[bytes]:
    """One tick of hostile datagrams: noise full of frame markers with bogus lengths, and truncated frames."""
    good = bytes(mavlink2.MAVLink_distance_sensor_message(0, 2, 765, 765, 1, 0, 0, 255).pack(mav))  # 765 = 0x02FD
    noise = bytearray(rng.randbytes(rng.randrange(8, 200)))
    for index in rng.sample(range(len(noise)), 4):
        noise[index] = 0xFD
    return [bytes(noise), b"\xfd\xff\x00", good[: rng.randrange(1, len(good) - 1)], good[:-1] + b"\x00" + good[-1:]]


def test_a_garbage_burst_never_blinds_the_link(udp_pair):
    """Every datagram is parsed on its own, so garbage never swallows good traffic.

    The garbage comes from the robot's own address (a corrupting radio) and from a stranger.
    """
    controller, robot = udp_pair
    rng = random.Random(15)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target = (LOCALHOST, port_of(controller))
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        for tick in range(25):
            reading = SonarReading(Sonar.FRONT, 100 + tick)
            if tick < 20:
                for data in _garbage_datagrams(rng, mav):
                    robot.connection.write(data)
                    stranger.sendto(data, target)
            robot.send_readings([reading])
            if tick < 20:
                robot.connection.write(_garbage_datagrams(rng, mav)[0])
            select.select([controller.connection.port], [], [], 1.0)
            assert controller.poll() == [reading], f"tick {tick}: the robot's reading was not decoded"
        lost = controller.rejected
        assert lost["garbage"] >= 20 and lost["truncated"] >= 20 and lost["length"] + lost["checksum"] >= 20
        assert controller.events["dropped_bytes"] > 0
        assert controller.events["foreign_address"] == 76  # tick 0's 4 came before the robot was heard
        assert controller.peer_address == robot_address(robot)
    finally:
        stranger.close()


def test_a_serial_stream_resyncs_inside_a_bogus_frame():
    """A start marker with a bogus length (255) in front of good frames costs one rejection, not the frames."""
    master, path = pty_pair()
    link = open_link(f"mavlink:{path}")
    try:
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        sent = [SonarReading(Sonar.RIGHT, 30 + i) for i in range(12)]
        frames = [
            bytes(mavlink2.MAVLink_distance_sensor_message(i, 2, 765, r.range_cm, 1, 0, 2, 255).pack(mav))
            for i, r in enumerate(sent)
        ]
        assert sum(map(len, frames)) > 3 + 267  # the good frames fill the bogus one and more
        master.write(b"\xfd\xff\x00" + b"".join(frames))
        got = poll_until(link.poll, len(sent), link.connection.port)
        assert got == sent
        assert sum(link.rejected.values()) == 1
    finally:
        link.close()
        master.close()


def test_a_corrupted_message_id_is_bad_msgid_not_foreign_sysid(udp_pair):
    controller, robot = udp_pair
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = bytearray(mavlink2.MAVLink_attitude_message(0, 0, 0, 0.5, 0, 0, 0).pack(mav))
    frame[9] = 0x7F  # the message id's high byte: an id no dialect has
    robot.connection.write(bytes(frame))
    robot.send_readings([SonarReading(Sonar.FRONT, 100)])
    assert poll_until(controller.poll, 1, controller.connection.port) == [SonarReading(Sonar.FRONT, 100)]
    assert controller.rejected == {"bad_msgid": 1}


def _exchange(controller, robot, ticks: int = 60) -> None:
    """``ticks`` ticks of readings in and commands out (the robot becomes the controller's peer)."""
    for k in range(ticks):
        robot.send_readings([SonarReading(Sonar.FRONT, 100)])
        select.select([controller.connection.port], [], [], 1.0)
        assert controller.poll() == [SonarReading(Sonar.FRONT, 100)]
        controller.send_command(SteeringCommand(k, Mode.GOAL, 0, 0.0, 0.2))


def test_ten_thousand_sender_ports_leave_the_tick_and_memory_flat(udp_pair):
    """One peer address is remembered and answered; strangers are counted, not answered."""
    # The tick stays flat because nothing grows per stranger: the memory kept and pymavlink's client list are
    # asserted (deterministic); the tick's time itself is the latency benchmark's, not a timed unit test's.
    controller, robot = udp_pair
    _exchange(controller, robot)
    hello = bytes(mavlink2.MAVLink_heartbeat_message(10, 0, 0, 0, 4, 3).pack(mavlink2.MAVLink(None, 1, 1)))
    target = (LOCALHOST, port_of(controller))
    tracemalloc.start()
    try:
        for _ in range(100):  # polled every 100 senders: the socket's receive buffer holds a few hundred
            for _ in range(100):
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
                    stranger.sendto(hello, target)  # a valid heartbeat from the peer's system id, even
            robot.send_readings([SonarReading(Sonar.FRONT, 100)])  # the robot is alive all along
            select.select([controller.connection.port], [], [], 1.0)
            assert controller.poll() == [SonarReading(Sonar.FRONT, 100)]
        grown, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    _exchange(controller, robot)
    assert controller.events["foreign_address"] == 10_000
    assert controller.peer_address == robot_address(robot)
    assert not controller.connection.clients  # pymavlink's unbounded list is never fed
    assert grown < 200_000, f"{grown} bytes kept for 10,000 strangers"
    commands = poll_until(robot.poll_commands, 120, robot.connection.port)
    assert len(commands) == 120  # the robot still got every command
