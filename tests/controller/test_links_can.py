"""The CAN link on python-can's ``virtual`` interface (one process, no kernel module).

A fixture hands out uniquely named channels and fails the test if a bus is left open.
"""

from __future__ import annotations

import itertools

import can
import pytest

from controller.codecs import can_codec
from controller.link import ControllerStatus, FaultFlag
from controller.links import open_link
from controller.links.can_link import CanLink
from controller.messages import HeadingReading, Mode, PositionFix, Sonar, SonarReading, SteeringCommand

_channels = itertools.count()


@pytest.fixture
def buses():
    """Open links/buses through ``open(...)``; every one must be closed by the end of the test."""
    opened: list = []
    channel = f"pqlf-test-{next(_channels)}"

    def open_(kind: str, role: str = "controller", **options):
        if kind == "link":
            item = open_link(f"can:virtual:{channel}", role, **options)
        else:
            item = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        opened.append(item)
        return item

    yield open_
    leaked = []
    for item in opened:
        bus = item.bus if isinstance(item, CanLink) else item
        if bus._is_shutdown is False:
            leaked.append(item)
            bus.shutdown()
    assert not leaked, f"buses left open: {leaked}"


def test_both_roles_round_trip(buses):
    with buses("link") as controller, buses("link", "robot") as robot:
        readings = [SonarReading(Sonar.LEFT, 15), SonarReading(Sonar.FRONT, 400), SonarReading(Sonar.RIGHT, 0xFFFF)]
        readings += [PositionFix(1.5, -0.75), HeadingReading(-2.5)]
        assert robot.send_readings(readings)
        assert controller.poll() == readings
        assert controller.events["range_invalid"] == 1
        command = SteeringCommand(41, Mode.AVOID, 6, -90.0, 0.2)
        assert controller.send_command(command)
        assert controller.send_status(ControllerStatus(41, Mode.AVOID, FaultFlag.NONE, 0, 2))
        assert robot.poll_commands() == [command]
        assert robot.last_status == ControllerStatus(41, Mode.AVOID, FaultFlag.NONE, 0, 2)
        assert controller.rejected == {} and robot.rejected == {}


def test_frames_sent_by_plain_python_can_and_cantools(buses):
    with buses("link") as controller:
        raw = buses("bus")
        db = can_codec.database()
        message = db.get_message_by_name("SONAR_RANGES")
        data = bytearray(message.encode({"Left": 30, "Front": 40, "Right": 50, "AliveCounter": 9, "Checksum": 0}))
        data[7] = can_codec.checksum(message.frame_id, data)
        raw.send(can.Message(arbitration_id=message.frame_id, data=bytes(data), is_extended_id=False))
        raw.send(can.Message(arbitration_id=message.frame_id, data=bytes(data[:7]), is_extended_id=False))
        raw.send(can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False))  # filtered out
        assert controller.poll() == [
            SonarReading(Sonar.LEFT, 30),
            SonarReading(Sonar.FRONT, 40),
            SonarReading(Sonar.RIGHT, 50),
        ]
        assert controller.rejected == {"dlc": 1}
        raw.shutdown()


def test_poll_drains_everything_waiting(buses):
    with buses("link") as controller, buses("link", "robot") as robot:
        for value in range(50):
            robot.send_readings([SonarReading(Sonar.FRONT, value)])
        readings = controller.poll()
        assert len(readings) == 150 and readings[-2] == SonarReading(Sonar.FRONT, 49)
        assert controller.poll() == []


def test_a_full_receive_queue_is_counted_not_raised(buses):
    with buses("link", rx_queue_size=4) as controller, buses("link", "robot") as robot:
        results = [robot.send_readings([SonarReading(Sonar.FRONT, 100)]) for _ in range(6)]
        assert results == [True] * 4 + [False] * 2
        assert robot.rejected["send_error"] == 2
        assert len(controller.poll()) == 12
        assert robot.send_readings([SonarReading(Sonar.FRONT, 100)])


def test_unencodable_command_is_counted_not_raised(buses):
    with buses("link") as controller:
        assert not controller.send_command(SteeringCommand(1, Mode.GOAL, 0, 500.0, 0.2))
        assert controller.rejected["encode_error"] == 1


def test_bus_open_failure_is_a_link_error():
    from controller.errors import LinkError

    with pytest.raises(LinkError):
        open_link("can:no_such_interface_pqlf:x")


def test_foreign_traffic_never_delays_our_frames(buses):
    """Another node's frames (2 of id 0x123 per tick) must not leave our frames queued.

    python-can's ``recv(timeout=0)`` answers None also when its software filter drops a frame; a drain
    that stops there reads half a tick's frames per tick and drives on a growing backlog.
    """
    from controller.loop import Controller, ControllerConfig
    from controller.policies import TablePolicy

    with buses("link") as link, buses("link", "robot") as robot:
        other = buses("bus")
        controller = Controller(link, TablePolicy(), ControllerConfig(goal_ne=(10.0, 0.0)))
        foreign = can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False)
        for k in range(60):
            other.send(foreign)
            robot.send_readings([SonarReading(s, 100 + k) for s in Sonar] + [PositionFix(0.0, 0.0), HeadingReading(0)])
            other.send(foreign)
            assert controller.tick(k * 100_000_000).mode is Mode.GOAL
            assert controller.state.raw_ranges_cm() == (100 + k,) * 3, f"tick {k} acted on an old frame"
            assert all(age is not None and age <= 1 for age in controller.state.ages(k))
        silent = []
        for k in range(60, 66):
            other.send(foreign)
            other.send(foreign)
            silent.append(controller.tick(k * 100_000_000).mode)
        assert Mode.STOP in silent[:3] and all(mode is Mode.STOP for mode in silent[silent.index(Mode.STOP) :])
        assert link.events["foreign_id"] == 132
        assert link.rejected == {}
        other.shutdown()
