"""The serial link over real ports: ``loop://`` and pty pairs from ``os.openpty()``.

Both roles on one pty (controller on the slave path through pyserial, robot on the
master), MaxBotix ASCII written as raw bytes into four ptys, frames split across
writes and polls, and transport errors counted instead of raised.
"""

from __future__ import annotations

import select
import time

import pytest
import serial

from controller.codecs import serial_codec
from controller.errors import LinkError
from controller.link import ControllerStatus, FaultFlag
from controller.links import open_link
from controller.links.serial_link import PtyMaster, SerialLink, pty_pair
from controller.messages import HeadingReading, Mode, PositionFix, Sonar, SonarReading, SteeringCommand


def wait_readable(port, size: int, timeout_s: float = 2.0) -> None:
    """Until ``size`` bytes wait on a pyserial port (the pty's line discipline is asynchronous)."""
    deadline = time.monotonic() + timeout_s
    while port.in_waiting < size and time.monotonic() < deadline:
        time.sleep(0.0005)


def read_master(master: PtyMaster, size: int, timeout_s: float = 2.0) -> bytes:
    data = b""
    deadline = time.monotonic() + timeout_s
    while len(data) < size and time.monotonic() < deadline:
        select.select([master.fd], [], [], 0.01)
        data += master.read(4096)
    return data


@pytest.fixture
def pty_links():
    master, path = pty_pair()
    controller = open_link(f"serial:{path}")
    robot = SerialLink({"main": master}, "binary", role="robot")
    yield controller, robot
    controller.close()
    robot.close()


def test_loop_url_opens_and_reads_without_blocking():
    with open_link("serial:loop://") as link:
        assert link.poll() == []
        frame = serial_codec.encode_sonar_frame((10, 20, 30), 0)
        link.ports["main"].write(frame[:6])
        assert link.poll() == []
        link.ports["main"].write(frame[6:])
        assert link.poll() == [
            SonarReading(Sonar.LEFT, 10),
            SonarReading(Sonar.FRONT, 20),
            SonarReading(Sonar.RIGHT, 30),
        ]
        assert link.send_command(SteeringCommand(1, Mode.GOAL, 0, 0.0, 0.2))
        assert link.poll() == []  # loop:// echoes our own command: the wrong direction
        assert link.rejected["unexpected_type"] == 1


def test_both_roles_over_a_pty(pty_links):
    controller, robot = pty_links
    readings = [SonarReading(Sonar.LEFT, 5), SonarReading(Sonar.FRONT, 80), SonarReading(Sonar.RIGHT, 300)]
    readings += [PositionFix(1.25, -3.5), HeadingReading(0.5)]
    assert robot.send_readings(readings)
    wait_readable(controller.ports["main"], 13 + 18)
    assert controller.poll() == readings
    command = SteeringCommand(7, Mode.AVOID, 4, 45.0, 0.2)
    assert controller.send_command(command)
    assert controller.send_status(ControllerStatus(7, Mode.AVOID, FaultFlag.FRAME, 3, 0))
    deadline = time.monotonic() + 2
    got: list[SteeringCommand] = []
    while robot.last_status is None and time.monotonic() < deadline:
        select.select([robot.ports["main"].fd], [], [], 0.01)
        got += robot.poll_commands()
    assert got == [command]
    assert robot.last_status == ControllerStatus(7, Mode.AVOID, FaultFlag.FRAME, 3, 0)
    assert controller.rejected == {} and robot.rejected == {}


def test_a_partial_frame_waits_one_poll_then_counts_as_truncated(pty_links):
    controller, robot = pty_links
    frame = serial_codec.encode_sonar_frame((10, 20, 30), 0)
    robot.ports["main"].write(frame[:5])
    wait_readable(controller.ports["main"], 5)
    assert controller.poll() == []  # the rest may still come
    robot.ports["main"].write(frame[5:])
    wait_readable(controller.ports["main"], len(frame) - 5)
    assert len(controller.poll()) == 3
    robot.ports["main"].write(frame[:5])
    wait_readable(controller.ports["main"], 5)
    assert controller.poll() == []
    assert controller.poll() == []  # a whole poll without a byte: cut short
    assert controller.rejected["truncated"] == 1


def test_sequence_numbers_repeat_rejected_jump_counted(pty_links):
    controller, robot = pty_links
    frames = [serial_codec.encode_sonar_frame((50, 50, 50), seq) for seq in (0, 1, 1, 5)]
    robot.ports["main"].write(b"".join(frames))
    wait_readable(controller.ports["main"], 13 * 4)
    assert len(controller.poll()) == 9
    assert controller.rejected["seq_repeat"] == 1
    assert controller.events["seq_jump"] == 1


def test_maxbotix_raw_bytes_through_four_ptys():
    masters, paths = zip(*(pty_pair() for _ in range(4)), strict=True)
    left, front, right, cmd = masters
    url = "serial:maxbotix?left={}&front={}&right={}&cmd={}".format(*paths)
    with open_link(url) as controller:
        left.write(b"R015\r")
        front.write(b"R1")  # split inside a reading
        right.write(b"garbageR200\r")
        cmd.write(serial_codec.encode_pose_frame(PositionFix(2.0, 1.0), HeadingReading(0.25), 0))
        for name, size in (("left", 5), ("front", 2), ("right", 12), ("cmd", 18)):
            wait_readable(controller.ports[name], size)
        first = controller.poll()
        front.write(b"23\r")
        wait_readable(controller.ports["front"], 3)
        second = controller.poll()
        assert SonarReading(Sonar.LEFT, 15) in first and SonarReading(Sonar.RIGHT, 200) in first
        assert PositionFix(2.0, 1.0) in first and HeadingReading(0.25) in first
        assert second == [SonarReading(Sonar.FRONT, 123)]
        assert controller.rejected == {"garbage": 1}
        assert controller.send_command(SteeringCommand(3, Mode.GOAL, 0, -12.5, 0.2))
        frame = read_master(cmd, 15)
        assert serial_codec.decode_controller_frame(serial_codec.parse_frame(frame)) == SteeringCommand(
            3, Mode.GOAL, 0, -12.5, 0.2
        )
    for master in masters:
        master.close()


def test_maxbotix_robot_side_writes_ascii_per_port():
    masters, paths = zip(*(pty_pair() for _ in range(4)), strict=True)
    slaves = {
        name: serial.serial_for_url(p, timeout=0)
        for name, p in zip(("left", "front", "right", "cmd"), paths, strict=True)
    }
    robot = SerialLink(dict(zip(("left", "front", "right", "cmd"), masters, strict=True)), "maxbotix", role="robot")
    try:
        assert robot.send_readings([SonarReading(Sonar.FRONT, 42), SonarReading(Sonar.LEFT, 1000)])
        wait_readable(slaves["front"], 5)
        wait_readable(slaves["left"], 5)
        assert slaves["front"].read(100) == b"R042\r"
        assert slaves["left"].read(100) == b"R765\r"  # saturates like the sensor
        assert slaves["right"].read(100) == b""
    finally:
        robot.close()
        for port in slaves.values():
            port.close()


def test_transport_errors_are_counted_not_raised():
    master, path = pty_pair()
    controller = open_link(f"serial:{path}")
    master.close()  # the other end goes away
    try:
        assert controller.poll() == []
        assert controller.send_command(SteeringCommand(1, Mode.STOP, 0, 0.0, 0.0)) in (True, False)
        assert controller.rejected["link_error"] + controller.rejected["send_error"] >= 1
    finally:
        controller.close()


def test_unencodable_command_is_counted_not_raised(pty_links):
    controller, _ = pty_links
    assert not controller.send_command(SteeringCommand(1, Mode.GOAL, 0, float("nan"), 0.2))
    assert controller.rejected["encode_error"] == 1


def test_opening_a_missing_port_raises_link_error():
    with pytest.raises(LinkError):
        open_link("serial:/dev/does-not-exist-pqlf")


def test_wrong_port_set_is_a_value_error():
    master, _ = pty_pair()
    with pytest.raises(ValueError):
        SerialLink({"left": master}, "binary")
    master.close()
