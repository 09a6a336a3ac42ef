"""End to end, per link: the controller driven by frames the libraries make, checked on the frames it sends.

Each bench plays the robot with the library itself, not with our robot-side link:
raw bytes through pty pairs for serial (MaxBotix ASCII on four ptys; binary frames on
one), cantools from the DBC on a plain python-can ``virtual`` bus, pymavlink messages
over UDP on 127.0.0.1. The command frames that come back are read the same way
(``struct`` on the documented layout, cantools, pymavlink fields).

For every link: every row of the table, goal seeking on both sides, and the link's
own faults — each shows STOP within 3 ticks, the matching counter, and resumption on
the first good tick, with nothing raised.
"""

from __future__ import annotations

import abc
import itertools
import math
import select
import struct
import time
from typing import ClassVar, NamedTuple

import can
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from controller import failsafe
from controller.codecs import serial_codec
from controller.codecs.common import crc8_sae_j1850
from controller.links import open_link
from controller.links.mavlink_link import connect
from controller.links.serial_link import pty_pair
from controller.loop import Controller, ControllerConfig
from controller.messages import HeadingReading, Mode, PositionFix, SteeringCommand
from controller.policies import TablePolicy
from controller.steering import STEERING_TABLE

PERIOD = 100_000_000
NEAR, FAR = 10, 100
ALL_FAR = (FAR, FAR, FAR)
TIMEOUT_S = 2.0
_channels = itertools.count()


class Got(NamedTuple):
    """A command frame as the robot's library reads it (``None``: the wire does not carry it)."""

    tick: int
    mode: int | None
    class_id: int | None
    steering_deg: float
    speed_mps: float


def _wait(fds, timeout_s=0.01):
    select.select(fds, [], [], timeout_s)


class Bench(abc.ABC):
    """The robot end of one link, built from the libraries; ``link`` is the controller's end."""

    faults: ClassVar[dict[str, tuple[str | None, str]]]
    """fault → (the link's ``rejected`` key or None, the failsafe reason it leads to)."""

    def __init__(self) -> None:
        self.link = self.open()

    @abc.abstractmethod
    def open(self): ...

    @abc.abstractmethod
    def send(self, ranges, position, heading, fault=None) -> None:
        """One tick of sensor data, with ``fault`` in place of one part; returns when it has arrived."""

    @abc.abstractmethod
    def commands(self) -> list[Got]:
        """The command frames received since the last call (waits for at least one)."""

    def close(self) -> None:
        self.link.close()


# --- serial, binary frames on one pty ------------------------------------------------------------


class SerialBinaryBench(Bench):
    faults: ClassVar[dict[str, tuple[str | None, str]]] = {
        "checksum": ("checksum", failsafe.SONAR_STALE),
        "truncated": ("truncated", failsafe.SONAR_STALE),
        "garbage": ("garbage", failsafe.SONAR_STALE),
        "range": (None, failsafe.IMPLAUSIBLE_RANGE),
    }

    def open(self):
        self.master, path = pty_pair()
        self.seq = itertools.count()
        self.deframer = serial_codec.BinaryDeframer()
        return open_link(f"serial:{path}")

    def send(self, ranges, position, heading, fault=None):
        seq = next(self.seq) & 0xFF
        sonar = serial_codec.encode_sonar_frame((ranges[0], 0xFFFF, ranges[2]) if fault == "range" else ranges, seq)
        if fault == "checksum":
            sonar = sonar[:-1] + bytes([sonar[-1] ^ 0x5A])
        elif fault == "truncated":
            sonar = sonar[:8]
        elif fault == "garbage":
            sonar = b"\x13\x37 line noise \x00\xff"
        data = sonar + serial_codec.encode_pose_frame(PositionFix(*position), HeadingReading(heading), seq)
        self.master.write(data)
        port = self.link.ports["main"]
        deadline = time.monotonic() + TIMEOUT_S
        while port.in_waiting < len(data) and time.monotonic() < deadline:
            time.sleep(0.0002)

    def commands(self):
        got: list[Got] = []
        deadline = time.monotonic() + TIMEOUT_S
        while not got and time.monotonic() < deadline:
            _wait([self.master.fd])
            data = self.master.read(4096)
            if not data:
                continue  # (an empty feed would cut a frame still arriving)
            for item in self.deframer.feed(data):
                if isinstance(item, serial_codec.BinaryFrame) and item.type == 0x81:
                    mode, class_id, steering, speed, tick = struct.unpack("<BBhhI", item.payload)
                    assert item.seq == tick & 0xFF
                    got.append(Got(tick, mode, class_id, steering / 100, speed / 1000))
        return got

    def close(self):
        super().close()
        self.master.close()


# --- serial, MaxBotix ASCII on three ptys plus a command pty ---------------------------------------


class MaxbotixBench(SerialBinaryBench):
    faults: ClassVar[dict[str, tuple[str | None, str]]] = {
        "truncated": ("truncated", failsafe.SONAR_STALE),
        "garbage": ("garbage", failsafe.SONAR_STALE),
        "range": (None, failsafe.IMPLAUSIBLE_RANGE),  # R999: above the XL-MaxSonar's 765
    }

    def open(self):
        pairs = [pty_pair() for _ in range(4)]
        self.sonars = [master for master, _ in pairs[:3]]
        self.master = pairs[3][0]
        self.seq = itertools.count()
        self.deframer = serial_codec.BinaryDeframer()
        left, front, right, cmd = (path for _, path in pairs)
        return open_link(f"serial:maxbotix?left={left}&front={front}&right={right}&cmd={cmd}")

    def send(self, ranges, position, heading, fault=None):
        writes = {name: b"R%03d\r" % value for name, value in zip(("left", "front", "right"), ranges, strict=True)}
        writes["front"] = {"truncated": b"R01", "garbage": b"#!?x~", "range": b"R999\r"}.get(fault, writes["front"])
        for master, name in zip(self.sonars, ("left", "front", "right"), strict=True):
            master.write(writes[name])
        writes["cmd"] = serial_codec.encode_pose_frame(
            PositionFix(*position), HeadingReading(heading), next(self.seq) & 0xFF
        )
        self.master.write(writes["cmd"])
        deadline = time.monotonic() + TIMEOUT_S
        for name, data in writes.items():
            port = self.link.ports[name]
            while port.in_waiting < len(data) and time.monotonic() < deadline:
                time.sleep(0.0002)

    def close(self):
        super().close()
        for master in self.sonars:
            master.close()


# --- CAN: cantools from the DBC on a plain python-can virtual bus -----------------------------------


class CanBench(Bench):
    faults: ClassVar[dict[str, tuple[str | None, str]]] = {
        "checksum": ("checksum", failsafe.SONAR_STALE),
        "dlc": ("dlc", failsafe.SONAR_STALE),
        "range": (None, failsafe.IMPLAUSIBLE_RANGE),
    }

    def open(self):
        import cantools

        from controller.codecs.can_codec import DBC_PATH

        channel = f"e2e-{next(_channels)}"
        self.db = cantools.database.load_file(str(DBC_PATH))
        self.bus = can.Bus(interface="virtual", channel=channel, rx_queue_size=1024)
        self.alive = dict.fromkeys(("SONAR_RANGES", "POSITION", "HEADING"), 0)
        return open_link(f"can:virtual:{channel}")

    def _frame(self, name, signals):
        message = self.db.get_message_by_name(name)
        alive = self.alive[name]
        self.alive[name] = (alive + 1) % 256
        data = bytearray(message.encode({**signals, "AliveCounter": alive, "Checksum": 0}))
        data[7] = crc8_sae_j1850(message.frame_id.to_bytes(2, "little") + bytes(data[:7]))
        return message.frame_id, bytes(data)

    def send(self, ranges, position, heading, fault=None):
        left, front, right = ranges
        frame_id, data = self._frame(
            "SONAR_RANGES", {"Left": left, "Front": 0xFFFF if fault == "range" else front, "Right": right}
        )
        if fault == "checksum":
            data = data[:7] + bytes([data[7] ^ 0xFF])
        elif fault == "dlc":
            data = data[:7]
        frames = [(frame_id, data)]
        frames.append(self._frame("POSITION", {"North": position[0], "East": position[1]}))
        frames.append(self._frame("HEADING", {"Heading": heading}))
        for frame_id, payload in frames:
            self.bus.send(can.Message(arbitration_id=frame_id, data=payload, is_extended_id=False), timeout=0)

    def commands(self):
        got: list[Got] = []
        command_id = self.db.get_message_by_name("STEERING_CMD").frame_id
        while (message := self.bus.recv(timeout=0)) is not None:
            if message.arbitration_id != command_id:
                continue
            data = bytes(message.data)
            assert data[7] == crc8_sae_j1850(command_id.to_bytes(2, "little") + data[:7])
            values = self.db.decode_message(command_id, data, decode_choices=False)
            fields = ("AliveCounter", "Mode", "ClassId", "Steering", "Speed")
            got.append(Got(*(values[name] for name in fields)))
        return got

    def close(self):
        super().close()
        self.bus.shutdown()


# --- MAVLink: pymavlink messages over UDP on 127.0.0.1 ----------------------------------------------


class MavlinkBench(Bench):
    faults: ClassVar[dict[str, tuple[str | None, str]]] = {
        "checksum": ("checksum", failsafe.SONAR_STALE),
        "garbage": ("garbage", failsafe.SONAR_STALE),
        "range": (None, failsafe.IMPLAUSIBLE_RANGE),
        "nan": ("non_finite", failsafe.HEADING_STALE),
        "inf": ("non_finite", failsafe.POSITION_STALE),
    }

    def open(self):
        link = open_link("mavlink:udpin:127.0.0.1:0")
        port = link.connection.port.getsockname()[1]
        self.robot = connect(f"udpout:127.0.0.1:{port}", 1, 1)
        self.ms = 0
        return link

    def _packed(self, messages) -> list[bytes]:
        mav = self.robot.mav
        packed = []
        for message in messages:
            packed.append(bytes(message.pack(mav)))
            mav.seq = (mav.seq + 1) % 256
        return packed

    def send(self, ranges, position, heading, fault=None):
        self.ms += 100
        rotation = {
            0: mavlink2.MAV_SENSOR_ROTATION_YAW_270,
            1: mavlink2.MAV_SENSOR_ROTATION_NONE,
            2: mavlink2.MAV_SENSOR_ROTATION_YAW_90,
        }
        messages = [mavlink2.MAVLink_heartbeat_message(10, 0, 0, 0, 4, 3)] if self.ms % 1000 == 100 else []
        for index, value in enumerate(ranges):
            if index == 1 and fault == "range":
                value = 0xFFFF
            messages.append(
                mavlink2.MAVLink_distance_sensor_message(self.ms, 2, 700, value, 1, index, rotation[index], 255)
            )
        north = math.inf if fault == "inf" else position[0]
        messages.append(mavlink2.MAVLink_local_position_ned_message(self.ms, north, position[1], 0, 0, 0, 0))
        yaw = math.nan if fault == "nan" else heading
        messages.append(mavlink2.MAVLink_attitude_message(self.ms, 0, 0, yaw, 0, 0, 0))
        packed = self._packed(messages)
        front = -4  # the front DISTANCE_SENSOR (before the right one, the position and the attitude)
        if fault == "checksum":
            packed[front] = packed[front][:-1] + bytes([packed[front][-1] ^ 0x55])
        elif fault == "garbage":
            packed[front] = b"\x00\x01\x02 noise"
        self.robot.write(b"".join(packed))
        _wait([self.link.connection.port], TIMEOUT_S)

    def commands(self):
        got: list[Got] = []
        deadline = time.monotonic() + TIMEOUT_S
        while not got and time.monotonic() < deadline:
            _wait([self.robot.port])
            while (msg := self.robot.recv_match(blocking=False)) is not None:
                if msg.get_type() != "SET_POSITION_TARGET_LOCAL_NED":
                    continue
                assert msg.coordinate_frame == mavlink2.MAV_FRAME_BODY_OFFSET_NED and msg.type_mask == 0x9C7
                got.append(Got(msg.time_boot_ms // 100, None, None, math.degrees(msg.yaw), msg.vx))
        return got

    def close(self):
        super().close()
        self.robot.close()


BENCHES = {"serial": SerialBinaryBench, "maxbotix": MaxbotixBench, "can": CanBench, "mavlink": MavlinkBench}


@pytest.fixture(params=list(BENCHES))
def bench(request):
    made = BENCHES[request.param]()
    yield made
    made.close()


class Driver:
    """Ticks the controller against a bench and checks every command frame against the tick's command."""

    def __init__(self, bench: Bench, goal_ne=(10.0, 0.0)) -> None:
        self.bench = bench
        self.controller = Controller(bench.link, TablePolicy(), ControllerConfig(goal_ne=goal_ne))
        self.k = 0

    def tick(self, ranges=ALL_FAR, position=(0.0, 0.0), heading=0.0, fault=None) -> SteeringCommand:
        self.bench.send(ranges, position, heading, fault)
        command = self.controller.tick(self.k * PERIOD)
        self.k += 1
        (got,) = self.bench.commands()
        assert got.tick == command.tick
        assert got.steering_deg == pytest.approx(command.steering_deg, abs=1e-3)
        assert got.speed_mps == pytest.approx(command.speed_mps, abs=1e-6)
        if got.mode is not None:
            assert (got.mode, got.class_id) == (int(command.mode), command.class_id)
        return command


def test_every_row_of_the_table(bench):
    driver = Driver(bench)
    for row in STEERING_TABLE:
        ranges = tuple(NEAR if blocked else FAR for blocked in row.blocked)
        command = driver.tick(ranges)
        if row.steering_deg is None:
            assert (command.mode, command.class_id, command.steering_deg) == (Mode.GOAL, 0, 0.0)
        else:
            assert (command.mode, command.class_id, command.steering_deg) == (
                Mode.AVOID,
                row.class_id,
                row.steering_deg,
            )
        assert command.speed_mps > 0 if not row.steering_deg else command.speed_mps == 0.0  # turns on the spot
    assert bench.link.rejected == {}
    assert driver.controller.failsafe_counts == {}


@pytest.mark.parametrize(("goal", "sign"), [((0.0, -10.0), -1), ((0.0, 10.0), +1)], ids=["left", "right"])
def test_goal_seeking_on_both_sides(bench, goal, sign):
    driver = Driver(bench, goal_ne=goal)
    steering = [driver.tick().steering_deg for _ in range(4)]
    assert all(s * sign > 0 for s in steering)
    assert steering[-1] == pytest.approx(90.0 * sign)  # goal abeam, reached by the per-tick limit
    assert bench.link.rejected == {}


FAULT_CASES = [(name, fault) for name, cls in BENCHES.items() for fault in cls.faults]


@pytest.mark.parametrize(("kind", "fault"), FAULT_CASES, ids=[f"{k}-{f}" for k, f in FAULT_CASES])
def test_link_faults_stop_within_three_ticks_and_resume(kind, fault):
    bench = BENCHES[kind]()
    try:
        driver = Driver(bench)
        assert all(driver.tick().mode is Mode.GOAL for _ in range(3))
        faulty = [driver.tick(fault=fault) for _ in range(4)]
        stops = [c.mode is Mode.STOP for c in faulty]
        assert True in stops[:3], f"no STOP within 3 ticks: {faulty}"
        assert all(stops[stops.index(True) :]), "a fault tick drove on after stopping"
        rejected_key, reason = bench.faults[fault]
        if rejected_key is not None:
            assert bench.link.rejected[rejected_key] >= 1
        assert driver.controller.failsafe_counts[reason] >= 1
        assert driver.tick().mode is Mode.GOAL  # the first good tick resumes
    finally:
        bench.close()
