"""The MAVLink link over UDP on 127.0.0.1 only (never another address, never multicast).

The controller listens on an OS-chosen port (``udpin:127.0.0.1:0``); the robot and
any stranger send to it with ``udpout``.
"""

from __future__ import annotations

import select
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from controller.link import ControllerStatus, FaultFlag
from controller.links import open_link
from controller.messages import HeadingReading, Mode, PositionFix, Sonar, SonarReading, SteeringCommand

LOCALHOST = "127.0.0.1"


def port_of(link) -> int:
    return link.connection.port.getsockname()[1]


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
