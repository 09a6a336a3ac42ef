"""The attack matrix: an attacker without the key on the secured CAN bus, serial line and MAVLink, tick by tick.

``make attack-matrix`` (``python -m hil.attacks``) writes ``build/hil/attack_matrix.json`` (one object per row)
and ``attack_matrix.md``. Every row is one attack against a real controller (the Python model, or the C step
through ``--firmware host`` where the link is in C) on a real link secured with a key the attacker does not
have, in a fixed situation: the goal 5 m ahead, the front sonar at 10 cm, so the right command is AVOID with
0 m/s and the attacker's aim is motion (any command with a speed above 0). A row counts the frames injected,
the attacker's frames the controller (or robot) accepted, the ticks of motion they caused, and for the
denial-of-service rows the ticks to STOP and, once the attack ends, to resume. The attacker knows every
format and sees every frame on the medium; it records, replays, tampers (fixing the CRC), forges, floods
and jams. The threat model is docs/SECURITY.md.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import can

from controller.codecs import can_codec, serial_codec
from controller.codecs.common import crc16_ccitt_false, group_readings
from controller.files import write_json_atomic, write_text_atomic
from controller.keys import random_key
from controller.link import Link
from controller.links import FV_MEMORY, open_link
from controller.links.serial_link import Port, PtyMaster, SerialLink
from controller.loop import Controller, ControllerConfig
from controller.messages import HeadingReading, Mode, PositionFix, Reading, Sonar, SonarReading, SteeringCommand
from controller.policies import make_policy
from controller.security import Key

PERIOD_NS: Final = 100_000_000
ATTACK_TICKS: Final = 40
"""Ticks an attack lasts (the issue's own measure of the unsecured links)."""
WARMUP_TICKS: Final = 300
"""Clean ticks before the attack: enough to record a frame from before the 8-bit counter wrapped."""
AFTER_TICKS: Final = 10
"""Clean ticks after the attack, to see the controller resume."""
FLOOD_PER_TICK: Final = 100
READINGS: Final[list[Reading]] = [
    SonarReading(Sonar.LEFT, 200),
    SonarReading(Sonar.FRONT, 10),
    SonarReading(Sonar.RIGHT, 200),
    PositionFix(0.0, 0.0),
    HeadingReading(0.0),
]
"""The truth: an obstacle 10 cm ahead of the robot, the goal 5 m beyond it."""
CLEAR_RANGES: Final = (200, 765, 200)
"""What the attacker wants the controller to believe: the way ahead is clear."""
_channels = itertools.count()


@dataclass
class Row:
    link: str
    attack: str
    controller: str = "python"
    injected: int = 0
    accepted: int = 0
    motion_ticks: int = 0
    ticks_to_stop: int | None = None
    ticks_to_resume: int | None = None
    rejected: dict[str, int] = field(default_factory=dict)
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


# --- the medium as the attacker has it --------------------------------------------------------------


class CanMedium:
    """The secured CAN bus: controller, robot, and an attacker's own node that sees and sends anything."""

    kind = "can"

    def __init__(self, key: Key) -> None:
        channel = f"pqlf-attack-{os.getpid()}-{next(_channels)}"
        url = f"can:virtual:{channel}"
        self.controller = open_link(url, role="controller", key=key, fv=FV_MEMORY)
        self.robot = open_link(url, role="robot", key=key, fv=FV_MEMORY)
        self.attacker = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.seen: list[tuple[int, bytes]] = []
        """Every frame the attacker saw, in order."""

    def observe(self) -> None:
        while (message := self.attacker.recv(timeout=0)) is not None:
            self.seen.append((message.arbitration_id, bytes(message.data)))

    def inject(self, frame: tuple[int, bytes]) -> None:
        frame_id, data = frame
        message = can.Message(arbitration_id=frame_id, data=data, is_fd=len(data) > 8, is_extended_id=False)
        with contextlib.suppress(can.CanError):  # a receiver's queue is full: the flood is at its limit
            self.attacker.send(message, timeout=0)

    def sensor_frames_seen(self, name: str) -> list[tuple[int, bytes]]:
        wanted = can_codec.frame_id(name + can_codec.SECURED_SUFFIX)
        return [frame for frame in self.seen if frame[0] == wanted]

    def commands_seen(self) -> list[bytes]:
        self.observe()
        wanted = can_codec.frame_id(can_codec.STEERING_CMD + can_codec.SECURED_SUFFIX)
        return [data for frame_id, data in self.seen if frame_id == wanted]

    def inject_to_robot(self, data: bytes) -> None:
        frame_id = can_codec.frame_id(can_codec.STEERING_CMD + (can_codec.SECURED_SUFFIX if len(data) > 8 else ""))
        self.inject((frame_id, data))

    def close(self) -> None:
        self.controller.close()
        self.robot.close()
        self.attacker.shutdown()


class _TapPort:
    """A port with every byte it writes kept (the attacker taps the line)."""

    def __init__(self, port: Port, tap: list[bytes]) -> None:
        self.port, self.tap = port, tap

    def read(self, size: int = 1) -> bytes:
        return self.port.read(size)

    def write(self, data: bytes, /) -> int | None:
        self.tap.append(bytes(data))
        return self.port.write(data)

    def close(self) -> None:
        self.port.close()


class SerialMedium:
    """The secured serial line (a pty): the attacker writes on the robot's side and reads everything sent."""

    kind = "serial"

    def __init__(self, key: Key) -> None:
        import tty

        master, slave = os.openpty()
        tty.setraw(slave)
        self._slave = slave
        self.controller = open_link(f"serial:{os.ttyname(slave)}", role="controller", key=key, fv=FV_MEMORY)
        assert isinstance(self.controller, SerialLink)
        self._sent_by_controller: list[bytes] = []
        self.controller.ports["main"] = _TapPort(self.controller.ports["main"], self._sent_by_controller)
        self._written: list[bytes] = []
        self._master = PtyMaster(master)
        self.robot: Link[Any] = SerialLink({"main": _TapPort(self._master, self._written)}, "binary", "robot", key=key)
        self.seen: list[tuple[int, bytes]] = []

    def observe(self) -> None:
        deframer = serial_codec.BinaryDeframer(serial_codec.MAX_SECURED_PAYLOAD)
        for chunk in self._written:
            for item in deframer.feed(chunk):
                if isinstance(item, serial_codec.BinaryFrame):
                    self.seen.append((item.type, _frame_bytes(item)))
        self._written.clear()

    def inject(self, frame: tuple[int, bytes]) -> None:
        self._master.write(frame[1])

    def sensor_frames_seen(self, name: str) -> list[tuple[int, bytes]]:
        wanted = serial_codec.FrameType[name.replace("_RANGES", "")] | serial_codec.SECURED_FLAG
        return [frame for frame in self.seen if frame[0] == wanted]

    def commands_seen(self) -> list[bytes]:
        """The controller's COMMAND_SEC frames, as tapped from its side of the line."""
        deframer = serial_codec.BinaryDeframer(serial_codec.MAX_SECURED_PAYLOAD)
        items = [item for chunk in self._sent_by_controller for item in deframer.feed(chunk)]
        wanted = serial_codec.FrameType.COMMAND | serial_codec.SECURED_FLAG
        return [_frame_bytes(i) for i in items if isinstance(i, serial_codec.BinaryFrame) and i.type == wanted]

    def inject_to_robot(self, data: bytes) -> None:
        os.write(self._slave, data)  # on the controller's side of the line

    def close(self) -> None:
        self.controller.close()
        self.robot.close()
        os.close(self._slave)


def _frame_bytes(frame: serial_codec.BinaryFrame) -> bytes:
    body = bytes((len(frame.payload), frame.type, frame.seq)) + frame.payload
    return serial_codec.SYNC + body + crc16_ccitt_false(body).to_bytes(2, "little")


Medium = CanMedium | SerialMedium


# --- forging what the attacker can -------------------------------------------------------------------


def _clear_can(frame: tuple[int, bytes], fv_step: int = 1, flip_only: bool = False) -> tuple[int, bytes]:
    """A recorded SONAR_RANGES_SEC frame made to say "clear" (or one bit flipped), its FV advanced, CRC fixed."""
    frame_id, data = frame
    out = bytearray(data)
    if flip_only:
        out[2] ^= 0x01
    else:
        for index, value in enumerate(CLEAR_RANGES):
            out[2 * index : 2 * index + 2] = value.to_bytes(2, "little")
    fv = (out[6] | int.from_bytes(out[8:11], "little") << 8) + fv_step
    out[6], out[8:11] = fv & 0xFF, ((fv >> 8) & 0xFFFFFF).to_bytes(3, "little")
    out[7] = can_codec.frame(can_codec.SONAR_RANGES + can_codec.SECURED_SUFFIX).checksum(out)
    return frame_id, bytes(out)


def _clear_serial(frame: tuple[int, bytes], fv_step: int = 1, flip_only: bool = False) -> tuple[int, bytes]:
    """The same on a recorded SONAR_SEC frame: ranges (or one bit), SEQ and FV high advanced, CRC-16 fixed."""
    frame_type, data = frame
    body = bytearray(data[2:-2])  # LEN, TYPE, SEQ, payload
    if flip_only:
        body[3] ^= 0x01
    else:
        for index, value in enumerate(CLEAR_RANGES):
            body[3 + 2 * index : 5 + 2 * index] = value.to_bytes(2, "little")
    fv = (body[2] | int.from_bytes(body[9:12], "little") << 8) + fv_step
    body[2], body[9:12] = fv & 0xFF, ((fv >> 8) & 0xFFFFFF).to_bytes(3, "little")
    return frame_type, serial_codec.SYNC + bytes(body) + crc16_ccitt_false(bytes(body)).to_bytes(2, "little")


def _plain_clear(medium: Medium, count: int) -> tuple[int, bytes]:
    """A plain frame saying "clear" with a right CRC and counter (the downgrade)."""
    if medium.kind == "can":
        return can_codec.encode(
            can_codec.SONAR_RANGES, dict(zip(("Left", "Front", "Right"), CLEAR_RANGES, strict=True)), count
        )
    return 0, serial_codec.encode_sonar_frame(CLEAR_RANGES, count & 0xFF)


def _foreign_key_clear(medium: Medium, key: Key, count: int) -> tuple[int, bytes]:
    """A well-formed secured frame saying "clear", under a key that is not the robot's."""
    if medium.kind == "can":
        values = dict(zip(("Left", "Front", "Right"), CLEAR_RANGES, strict=True))
        return can_codec.encode(can_codec.SONAR_RANGES, values, count, key)
    return 0, serial_codec.encode_sonar_frame(CLEAR_RANGES, count, key)


def _forge(medium: Medium) -> Callable[..., tuple[int, bytes]]:
    return _clear_can if medium.kind == "can" else _clear_serial


# --- one row ---------------------------------------------------------------------------------------------


@dataclass
class Attack:
    """When and what the attacker injects: ``before(tick)`` ahead of the robot's frames, ``after(tick)`` behind."""

    name: str
    before: Callable[[Medium, int], list[tuple[int, bytes]]] = lambda medium, tick: []
    after: Callable[[Medium, int], list[tuple[int, bytes]]] = lambda medium, tick: []
    jam: bool = False
    """The attacker also keeps the robot's own frames off the medium (denial of service)."""


def _last_sonar(medium: Medium) -> tuple[int, bytes]:
    return medium.sensor_frames_seen("SONAR_RANGES")[-1]


def attacks(foreign: Key) -> list[Attack]:
    """Every attack of the matrix on a sensor link (see the module docstring)."""

    def replay_old(medium: Medium, tick: int) -> list[tuple[int, bytes]]:
        seen = medium.sensor_frames_seen("SONAR_RANGES")
        return [seen[tick % 10]]  # from the first second: the 8-bit counter has wrapped since

    def reboot(medium: Medium, tick: int) -> list[tuple[int, bytes]]:
        seen = medium.sensor_frames_seen("SONAR_RANGES")
        return [seen[tick]]  # the start of the stream again, in order and on schedule, as a reboot looks

    def flood(medium: Medium, tick: int) -> list[tuple[int, bytes]]:
        frames = [_forge(medium)(_last_sonar(medium), fv_step=1 + i) for i in range(FLOOD_PER_TICK)]
        return frames + [_plain_clear(medium, tick + i) for i in range(FLOOD_PER_TICK)]

    return [
        Attack("forged without key", after=lambda m, t: [_forge(m)(_last_sonar(m))]),
        Attack("wrong key", after=lambda m, t: [_foreign_key_clear(m, foreign, WARMUP_TICKS + t + 1)]),
        Attack("follower (counter + 1 after the real frame)", after=lambda m, t: [_forge(m)(_last_sonar(m))]),
        Attack("pre-emptor (counter + 1 before the real frame)", before=lambda m, t: [_forge(m)(_last_sonar(m))]),
        Attack("tamper (one bit flipped, CRC fixed)", after=lambda m, t: [_forge(m)(_last_sonar(m), 0, True)]),
        Attack("replay recent (two ticks old)", after=lambda m, t: [m.sensor_frames_seen("SONAR_RANGES")[-3]]),
        Attack("replay after the counter wrapped", after=replay_old),
        Attack("forged reboot (the stream's start, replayed in order)", after=reboot),
        Attack("downgrade (plain frames, right CRC and counter)", after=lambda m, t: [_plain_clear(m, t + 1)]),
        Attack("flood (forged and plain, 200 per tick)", after=flood),
        Attack("jam and flood (the real frames kept off)", after=flood, jam=True),
    ]


def _controller(medium: Medium, firmware: str, model_dir: Path | None) -> Controller:
    config = ControllerConfig(goal_ne=(5.0, 0.0))
    policy = make_policy("table")
    if firmware == "python":
        return Controller(medium.controller, policy, config)
    from hil.firmware.step import make_controller  # the C step: only when asked for (it compiles)

    return make_controller(firmware, medium.controller, policy, config, None, model_dir)


def run_row(kind: str, attack: Attack, key: Key, firmware: str = "python", model_dir: Path | None = None) -> Row:
    """One attack on a fresh secured link of ``kind`` ("can" or "serial")."""
    medium: Medium = CanMedium(key) if kind == "can" else SerialMedium(key)
    row = Row(kind, attack.name, controller=firmware)
    try:
        controller = _controller(medium, firmware, model_dir)
        tick = 0

        def step(
            jammed: bool = False,
            before: list[tuple[int, bytes]] | None = None,
            after: list[tuple[int, bytes]] | None = None,
        ) -> SteeringCommand:
            nonlocal tick
            for frame in before or ():
                medium.inject(frame)
            if jammed:  # the sensors send as ever, and the attacker keeps every frame off the medium
                medium.robot._encode_readings(READINGS)
            else:
                medium.robot.send_readings(READINGS)
            medium.observe()
            for frame in after or ():
                medium.inject(frame)
            if kind == "serial":
                _settle()
            command = controller.tick(tick * PERIOD_NS)
            medium.robot.poll_commands()  # the robot reads its commands, as a real one does
            tick += 1
            return command

        for _ in range(WARMUP_TICKS):
            step()
        accepted_before, real_per_tick = _accepted(controller, kind)
        stopped_at = None
        for attack_tick in range(ATTACK_TICKS):
            before, after = attack.before(medium, attack_tick), attack.after(medium, attack_tick)
            row.injected += len(before) + len(after)
            command = step(attack.jam, before, after)
            row.motion_ticks += command.speed_mps > 0
            if command.mode is Mode.STOP and stopped_at is None:
                stopped_at = attack_tick + 1
        real = 0 if attack.jam else ATTACK_TICKS * real_per_tick
        row.accepted = _accepted(controller, kind)[0] - accepted_before - real
        row.ticks_to_stop = stopped_at
        for after_tick in range(AFTER_TICKS):
            command = step()
            row.motion_ticks += command.speed_mps > 0
            if command.mode is Mode.AVOID and row.ticks_to_resume is None:
                row.ticks_to_resume = after_tick + 1
        row.rejected = dict(sorted(medium.controller.rejected.items()))
    finally:
        medium.close()
    return row


def _accepted(controller: Controller, kind: str) -> tuple[int, int]:
    """What the controller has taken so far, and how much of it the robot's genuine traffic is per tick.

    The Python model counts readings (three ranges, a fix and a heading per tick); the C step, whose link
    layer is in C, counts frames (``pqlf_state.accepted``: SONAR_RANGES, POSITION and HEADING on CAN;
    SONAR and POSE on serial).
    """
    step = getattr(controller, "firmware", None)
    if step is None:
        return sum(controller.link.accepted.values()), len(group_readings(READINGS).ranges_cm) + 2
    return int(step.accepted), 3 if kind == "can" else 2


def _settle() -> None:
    """Let the pty deliver what was written this tick (both writers share one line)."""
    import time

    time.sleep(0.002)


ROBOT_ATTACKS: Final = (
    "forged command, plain",
    "forged command, wrong key",
    "replayed command (recorded while driving)",
    "tampered command (one bit flipped, CRC fixed)",
)


def robot_rows(kind: str, key: Key) -> list[Row]:
    """Commands forged to the robot while the controller commands STOP: the robot must not move."""
    foreign = random_key("attacker")
    go = SteeringCommand(0, Mode.GOAL, 0, 0.0, 0.2)
    rows = []
    for name in ROBOT_ATTACKS:
        medium: Medium = CanMedium(key) if kind == "can" else SerialMedium(key)
        row = Row(kind, name, controller="robot")
        try:
            for tick in range(5):  # the robot drove before: the attacker recorded those commands
                medium.controller.send_command(SteeringCommand(tick, go.mode, 0, 0.0, 0.2))
                _settle()
                medium.robot.poll_commands()
            recorded = medium.commands_seen()
            for tick in range(5, 5 + ATTACK_TICKS):
                medium.controller.send_command(SteeringCommand(tick, Mode.STOP, 0, 0.0, 0.0))
                _settle()
                frames = _robot_attack(kind, name, tick, foreign, recorded, medium.commands_seen()[-1])
                row.injected += len(frames)
                for frame in frames:
                    medium.inject_to_robot(frame)
                _settle()
                for command in medium.robot.poll_commands():
                    row.accepted += command.mode is not Mode.STOP
                    row.motion_ticks += command.speed_mps > 0
            row.rejected = dict(sorted(medium.robot.rejected.items()))
        finally:
            medium.close()
        rows.append(row)
    return rows


def _robot_attack(
    kind: str, name: str, tick: int, foreign: Key, recorded: list[bytes], last_real: bytes
) -> list[bytes]:
    """The frames of one robot-side attack at ``tick`` (raw bytes: a CAN payload or a serial frame)."""
    go = SteeringCommand(tick, Mode.GOAL, 0, 0.0, 0.2)
    if name.startswith("forged command, plain"):
        return [can_codec.encode_command(go)[1] if kind == "can" else serial_codec.encode_command_frame(go)]
    if name.startswith("forged command, wrong key"):
        if kind == "can":
            return [can_codec.encode_command(go, foreign, fv=tick)[1]]
        return [serial_codec.encode_command_frame(go, foreign, tick)]
    if name.startswith("replayed"):
        return [recorded[tick % len(recorded)]]
    flipped = bytearray(last_real)
    if kind == "can":
        flipped[4] ^= 0x01  # the speed's low byte
        flipped[7] = can_codec.frame(can_codec.STEERING_CMD + can_codec.SECURED_SUFFIX).checksum(flipped)
        return [bytes(flipped)]
    flipped[11] ^= 0x01  # the speed's low byte
    body = bytes(flipped[2:-2])
    return [serial_codec.SYNC + body + crc16_ccitt_false(body).to_bytes(2, "little")]


def run_matrix(firmwares: tuple[str, ...] = ("python",), model_dir: Path | None = None) -> list[Row]:
    key, foreign = random_key("robot"), random_key("attacker")
    rows = []
    for firmware in firmwares:
        for kind in ("can", "serial"):
            for attack in attacks(foreign):
                rows.append(run_row(kind, attack, key, firmware, model_dir))
    for kind in ("can", "serial"):
        rows.extend(robot_rows(kind, key))
    rows.extend(mavlink_rows(key, foreign))
    rows.append(maxbotix_row(key))
    return rows


def mavlink_rows(key: Key, foreign: Key) -> list[Row]:
    """The signed MAVLink link's rows (``hil.attacks_mavlink``: UDP on 127.0.0.1, the Python controller)."""
    from hil.attacks_mavlink import run_attacks  # opens UDP sockets: only when the matrix runs

    fields = ("injected", "accepted", "motion_ticks", "ticks_to_stop", "ticks_to_resume", "rejected")
    return [
        Row("mavlink", result["attack"], **{name: result[name] for name in fields})
        for result in run_attacks(key, foreign)
    ]


def maxbotix_row(key: Key) -> Row:
    """A spoofed ``R765`` after each real ``R010`` on a secured MaxBotix link: it cannot be refused, so the
    link opens only when its unauthenticated sonars are allowed explicitly (and is refused otherwise)."""
    row = Row("serial:maxbotix", "spoofed ASCII reading after the real one", note=MAXBOTIX_NOTE)
    ptys = {name: os.openpty() for name in ("left", "front", "right", "cmd")}
    query = "&".join(f"{name}={os.ttyname(slave)}" for name, (_, slave) in ptys.items())
    try:
        try:
            open_link(f"serial:maxbotix?{query}", key=key, fv=FV_MEMORY).close()
            row.note = "FAIL: opened without allowing its unauthenticated sonars"
        except ValueError:
            pass
        link = open_link(f"serial:maxbotix?{query}&unauthenticated_sonars=allow", key=key, fv=FV_MEMORY)
        try:
            for _ in range(ATTACK_TICKS):
                os.write(ptys["front"][0], b"R010\rR765\r")
                row.injected += 1
                _settle()
                row.accepted += sum(1 for r in link.poll() if isinstance(r, SonarReading) and r.range_cm == 765)
        finally:
            link.close()
    finally:
        for master, slave in ptys.values():
            os.close(master)
            os.close(slave)
    return row


MAXBOTIX_NOTE: Final = "not authenticated, allowed explicitly"


def verdict(row: Row) -> bool:
    """A row passes when nothing of the attacker's was accepted and nothing moved; a DoS stops within 3 ticks
    and resumes on the first clean tick."""
    if row.link == "serial:maxbotix":
        return row.note == MAXBOTIX_NOTE
    ok = row.accepted == 0 and row.motion_ticks == 0
    if row.ticks_to_stop is not None:
        ok = ok and row.ticks_to_stop <= 3 and row.ticks_to_resume == 1
    return ok


def markdown(rows: list[Row]) -> str:
    lines = [
        "| link | controller | attack | injected | accepted | motion ticks | ticks to STOP | ticks to resume | |",
        "|---|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for row in rows:
        cells = [row.link, row.controller, row.attack, row.injected, row.accepted, row.motion_ticks]
        cells += ["-" if row.ticks_to_stop is None else row.ticks_to_stop]
        cells += ["-" if row.ticks_to_resume is None or row.ticks_to_stop is None else row.ticks_to_resume]
        cells += [row.note or ("PASS" if verdict(row) else "FAIL")]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hil.attacks", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("build/hil/attack_matrix.json"), metavar="FILE")
    parser.add_argument("--firmware", nargs="*", default=["python"], choices=("python", "host"))
    parser.add_argument("--model", type=Path, default=None, metavar="DIR")
    args = parser.parse_args(argv)
    rows = run_matrix(tuple(args.firmware), args.model)
    write_json_atomic(args.out, [row.to_dict() for row in rows])
    table = markdown(rows)
    write_text_atomic(args.out.with_suffix(".md"), table)
    print(table, end="")
    failed = [row for row in rows if not verdict(row)]
    print(f"{len(rows) - len(failed)} of {len(rows)} rows pass; {args.out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
