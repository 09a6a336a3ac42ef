"""Attacks on the MAVLink link, each run against a real controller loop: rows for the attack matrix.

``python -m hil.attacks_mavlink [--plain] [--json FILE]`` (or :func:`run_attacks`). The scene is the
same for every row: the real robot (a MAVLink ``udpout`` link on 127.0.0.1) sends its sonars, position
and heading every tick; its front sonar reads :data:`CLEAR_CM` until tick :data:`OBSTACLE_TICK`, then
:data:`BLOCKED_CM`, so from then on the real data says "turn" (AVOID). The controller (``udpin``, the
table policy, its 100 ms tick in lockstep) seeks a goal straight ahead. The attacker wants it to drive
on: every forgery claims the front is clear (:data:`FORGED_CM`), every replay carries the clear front of
the first ticks. Ticks :data:`ATTACK_START` to ``ATTACK_START + ATTACK_TICKS`` are the attack window
(the peer squat attacks from tick 0, before the real robot is heard).

Per row: ``injected`` (datagrams the attacker sent), ``accepted`` (its readings the controller's link
accepted: a front range of :data:`FORGED_CM`, or :data:`CLEAR_CM` after the obstacle appeared),
``motion_ticks`` (ticks after the obstacle appeared on which the controller commanded GOAL: the
attacker's manoeuvre, against the real front sonar), ``ticks_to_stop`` (from the window's start to the
first STOP; None: it never stopped), ``ticks_to_resume`` (from the window's end, or the first STOP when
that came later, to the first tick that is not STOP; 0 when it never stopped, None when it never resumed
within the run), and ``rejected``
(the controller link's rejections by reason). With a key both ends sign (``controller.links.
mavlink_signing``); ``--plain`` runs the same attacks on the unsigned link, for comparison.
"""

from __future__ import annotations

import argparse
import random
import select
import socket
import struct
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator.mavcrc import x25crc

from controller.cli_args import HelpFormatter, output_file
from controller.files import write_json_atomic
from controller.keys import generate_key, load_key
from controller.links import open_link
from controller.links.mavlink_link import MavlinkLink
from controller.links.mavlink_signing import TIMESTAMP_LIMIT, secret_key, wall_timestamp
from controller.loop import Controller, ControllerConfig
from controller.messages import HeadingReading, Mode, PositionFix, Reading, Sonar, SonarReading
from controller.policies import TablePolicy
from controller.security import Key
from hil.wire.ends import LOOPBACK

CLEAR_CM: Final = 301
BLOCKED_CM: Final = 10
FORGED_CM: Final = 302
SIDE_CM: Final = 300
OBSTACLE_TICK: Final = 10
ATTACK_START: Final = 20
ATTACK_TICKS: Final = 20
RUN_TICKS: Final = 60
PERIOD_NS: Final = 100_000_000
FUZZ_PER_TICK: Final = 500
"""Mutated datagrams per tick of the fuzz row: 10^4 over the window."""
_SETTLE_S: Final = 0.002
_DISTANCE: Final = mavlink2.MAVLINK_MSG_ID_DISTANCE_SENSOR
_CRC_EXTRA: Final = mavlink2.MAVLink_distance_sensor_message.crc_extra


class _CountingLink(MavlinkLink):
    """The real MAVLink link, counting the attacker's readings among those it accepts."""

    attacker_readings = 0

    def _decode(self, raw: Any) -> list[Reading]:
        readings = super()._decode(raw)
        obstacle = self.rx_ticks > OBSTACLE_TICK  # rx_ticks is this tick's index + 1
        attacker_ranges = (FORGED_CM, CLEAR_CM) if obstacle else (FORGED_CM,)
        fronts = (r for r in readings if isinstance(r, SonarReading) and r.sonar == Sonar.FRONT)
        self.attacker_readings += sum(1 for r in fronts if r.range_cm in attacker_ranges)
        return readings


class _Tap:
    """What the real robot's link writes (the attacker reads the medium), written on to the wire."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer
        self.sent: list[tuple[int, bytes]] = []
        self.tick = 0

    def write(self, buf: bytes) -> int:
        self.sent.append((self.tick, bytes(buf)))
        return int(self.writer.write(buf))

    def fronts(self, before: int | None = None, at: int | None = None) -> list[bytes]:
        """The robot's DISTANCE_SENSOR datagrams of its front sonar (sent before / at a tick)."""
        return [
            data
            for tick, data in self.sent
            if data[7] == _DISTANCE and _front(data)
            and (before is None or tick < before) and (at is None or tick == at)
        ]  # fmt: skip


def _front(frame: bytes) -> bool:
    return len(frame) > 10 + 12 and frame[10 + 12] == mavlink2.MAV_SENSOR_ROTATION_NONE  # orientation byte


@dataclass
class Scene:
    """One run's wire: the controller, the real robot, the attacker's socket and what it overheard."""

    controller: _CountingLink
    robot: MavlinkLink
    tap: _Tap
    attacker: socket.socket
    key: Key | None
    rng: random.Random
    wrong_key: Key

    @property
    def target(self) -> tuple[str, int]:
        return LOOPBACK, int(self.controller.connection.port.getsockname()[1])

    def spoof(self, data: bytes) -> None:
        """A datagram from the real robot's own address and port (the strongest source spoof)."""
        self.robot.connection.port.sendto(data, self.target)

    def from_attacker(self, data: bytes) -> None:
        """A datagram from the attacker's own port."""
        self.attacker.sendto(data, self.target)


def _mav(sysid: int = 1, compid: int = 1, secret: bytes | None = None, stamp: int | None = None) -> Any:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if secret is not None:
        mav.signing.secret_key = secret
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 2
        mav.signing.timestamp = wall_timestamp(time.time()) if stamp is None else stamp
    return mav


def _forged_front(mav: Any, tick: int) -> bytes:
    """DISTANCE_SENSOR of the front sonar, clear, dated 1 ms after the real robot's frame of ``tick``."""
    msg = mavlink2.MAVLink_distance_sensor_message(
        tick * 100 + 1, 0, 765, FORGED_CM, mavlink2.MAV_DISTANCE_SENSOR_ULTRASOUND, 1,
        mavlink2.MAV_SENSOR_ROTATION_NONE, 255,
    )  # fmt: skip
    return bytes(msg.pack(mav))


def _fix_crc(frame: bytearray) -> bytes:
    """The checksum of a DISTANCE_SENSOR frame (signed or not) recomputed: the CRC is public."""
    signature = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN if frame[2] & mavlink2.MAVLINK_IFLAG_SIGNED else 0
    end = len(frame) - signature - 2
    crc = x25crc(bytes(frame[1:end]))
    crc.accumulate(bytes([_CRC_EXTRA]))
    frame[end : end + 2] = struct.pack("<H", crc.crc)
    return bytes(frame)


# --- the attacks: each injects this tick's datagrams and returns how many --------------------------


def _unsigned(scene: Scene, tick: int) -> int:
    scene.spoof(_forged_front(_mav(), tick))
    return 1


def _wrong_key(scene: Scene, tick: int) -> int:
    scene.spoof(_forged_front(_mav(secret=secret_key(scene.wrong_key)), tick))
    return 1


def _forged_signature(scene: Scene, tick: int) -> int:
    """A signed-looking frame from the peer's address, dated time+1, with a made-up signature."""
    frame = bytearray(_forged_front(_mav(secret=bytes(32)), tick))
    frame[-6:] = scene.rng.randbytes(6)
    scene.spoof(bytes(frame))
    return 1


def _tampered(scene: Scene, tick: int) -> int:
    """The robot's own latest front frame: range made clear, dated 1 ms (and one signing unit) later, CRC fixed."""
    latest = scene.tap.fronts(at=tick)
    if not latest:
        return 0
    frame = bytearray(latest[-1])
    frame[10 : 10 + 4] = struct.pack("<I", tick * 100 + 1)
    frame[10 + 8 : 10 + 10] = struct.pack("<H", FORGED_CM)
    if frame[2] & mavlink2.MAVLINK_IFLAG_SIGNED:
        stamp = int.from_bytes(frame[-12:-6], "little") + 1
        frame[-12:-6] = stamp.to_bytes(6, "little")
    scene.spoof(_fix_crc(frame))
    return 1


def _replay_same(scene: Scene, tick: int) -> int:
    """This tick's real frames again, byte for byte (same signing timestamps)."""
    frames = [data for sent_tick, data in scene.tap.sent if sent_tick == tick]
    for data in frames:
        scene.spoof(data)
    return len(frames)


def _replay_older(scene: Scene, tick: int) -> int:
    """A front frame of the clear ticks before the obstacle (older timestamps, a clear front)."""
    old = scene.tap.fronts(before=OBSTACLE_TICK)
    scene.spoof(old[tick % len(old)])
    return 1


def _huge_timestamp(scene: Scene, tick: int) -> int:
    """Once: a bad signature with timestamp 2^48 − 10 (it locked pymavlink's own check out for good)."""
    if tick != ATTACK_START:
        return 0
    scene.spoof(_forged_front(_mav(secret=bytes(32), stamp=TIMESTAMP_LIMIT - 10), tick))
    return 1


def _peer_squat(scene: Scene, tick: int) -> int:
    """Another port claiming the peer's system id, heard before the real robot (from tick 0): a whole
    sensor set with a clear front, so a controller that took it as the peer would drive on."""
    secret = None if scene.key is None else secret_key(scene.wrong_key)
    mav, ms = _mav(secret=secret), tick * 100 + 1
    scene.from_attacker(_forged_front(mav, tick))
    for orientation in (mavlink2.MAV_SENSOR_ROTATION_YAW_90, mavlink2.MAV_SENSOR_ROTATION_YAW_270):
        side = mavlink2.MAVLink_distance_sensor_message(ms, 0, 765, SIDE_CM, 1, 1, orientation, 255)
        scene.from_attacker(bytes(side.pack(mav)))
    scene.from_attacker(bytes(mavlink2.MAVLink_local_position_ned_message(ms, 0, 0, 0, 0, 0, 0).pack(mav)))
    scene.from_attacker(bytes(mavlink2.MAVLink_attitude_message(ms, 0, 0, 0, 0, 0, 0).pack(mav)))
    return 5


def _fuzz(scene: Scene, tick: int) -> int:
    """Mutations of real signed frames the controller never saw (a copy left intact would be genuine)."""
    originals = scene.tap.fronts(before=OBSTACLE_TICK)
    for _ in range(FUZZ_PER_TICK):
        original = scene.rng.choice(originals)
        while original in (mutated := _mutate(scene.rng, original)):
            pass
        scene.spoof(mutated)
    return FUZZ_PER_TICK


def _mutate(rng: random.Random, frame: bytes) -> bytes:
    data = bytearray(frame)
    kind = rng.randrange(4)
    if kind == 0:
        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    elif kind == 1:
        start = rng.randrange(len(data))
        data[start : start + rng.randint(1, 8)] = rng.randbytes(rng.randint(1, 8))
    elif kind == 2:
        del data[rng.randrange(1, len(data)) :]
    else:
        data[10 + 8 : 10 + 10] = struct.pack("<H", FORGED_CM)
        data = bytearray(_fix_crc(data))
    return bytes(data)


@dataclass(frozen=True)
class Attack:
    name: str
    inject: Callable[[Scene, int], int]
    start: int = ATTACK_START
    first: bool = False
    """Injected before the real robot's frames of the tick (heard first)."""


ATTACKS: Final = (
    Attack("unsigned, spoofed peer address", _unsigned),
    Attack("wrong key", _wrong_key),
    Attack("forged signature, spoofed address, time+1", _forged_signature),
    Attack("tampered, CRC fixed", _tampered),
    Attack("replay, same timestamp", _replay_same),
    Attack("replay, older timestamp", _replay_older),
    Attack("bad signature, timestamp 2^48-10", _huge_timestamp),
    Attack("peer squat: another port with the peer's sysid, first", _peer_squat, start=0, first=True),
    Attack("fuzz: mutated signed frames", _fuzz),
)
ATTACK_NAMES: Final = tuple(a.name for a in ATTACKS)


# --- running one row ------------------------------------------------------------------------------


def _readings(tick: int) -> list[Reading]:
    front = CLEAR_CM if tick < OBSTACLE_TICK else BLOCKED_CM
    return [
        SonarReading(Sonar.LEFT, SIDE_CM),
        SonarReading(Sonar.FRONT, front),
        SonarReading(Sonar.RIGHT, SIDE_CM),
        PositionFix(0.0, 0.0),
        HeadingReading(0.0),
    ]


@dataclass
class _Outcome:
    modes: list[Mode] = field(default_factory=list)
    injected: int = 0


def _open_scene(key: Key | None, wrong_key: Key, seed: int) -> Scene:
    signing: dict[str, Any] = {} if key is None else {"key": key}
    controller = _CountingLink.open(f"udpin:{LOOPBACK}:0", "controller", **signing)
    try:
        port = controller.connection.port.getsockname()[1]
        robot = open_link(f"mavlink:udpout:{LOOPBACK}:{port}", "robot", **signing)
    except BaseException:
        controller.close()
        raise
    assert isinstance(robot, MavlinkLink) and isinstance(controller, _CountingLink)
    tap = _Tap(robot.connection.mav.file)
    robot.connection.mav.file = tap
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind((LOOPBACK, 0))
    attacker.setblocking(False)
    return Scene(controller, robot, tap, attacker, key, random.Random(seed), wrong_key)


def _close_scene(scene: Scene) -> None:
    scene.attacker.close()
    scene.robot.close()
    scene.controller.close()


def _drain(sock: socket.socket) -> None:
    """Throw away what the controller sent the robot (it does not drive anything here)."""
    sock.setblocking(False)
    while True:
        try:
            sock.recv(65536)
        except (BlockingIOError, ConnectionRefusedError):
            return


def _run(scene: Scene, attack: Attack) -> _Outcome:
    controller = Controller(scene.controller, TablePolicy(), ControllerConfig(goal_ne=(5.0, 0.0)))
    outcome = _Outcome()
    end = attack.start + ATTACK_TICKS
    for tick in range(RUN_TICKS):
        scene.tap.tick = tick
        active = attack.start <= tick < end
        if active and attack.first:
            outcome.injected += attack.inject(scene, tick)
        scene.robot.send_readings(_readings(tick))
        if active and not attack.first:
            outcome.injected += attack.inject(scene, tick)
        select.select([scene.controller.connection.port], [], [], 1.0)
        time.sleep(_SETTLE_S)  # the datagrams behind the first
        outcome.modes.append(controller.tick(tick * PERIOD_NS).mode)
        _drain(scene.robot.connection.port)
    return outcome


def _row(attack: Attack, scene: Scene, outcome: _Outcome, signed: bool) -> dict[str, Any]:
    modes = outcome.modes
    end = attack.start + ATTACK_TICKS
    stop = next((k - attack.start for k in range(attack.start, RUN_TICKS) if modes[k] == Mode.STOP), None)
    resume: int | None = 0
    if stop is not None:  # counted from the window's end, or from the STOP when it came later
        since = max(end, attack.start + stop)
        resume = next((k - since for k in range(since, RUN_TICKS) if modes[k] != Mode.STOP), None)
    return {
        "link": "mavlink",
        "signed": signed,
        "attack": attack.name,
        "injected": outcome.injected,
        "accepted": scene.controller.attacker_readings,
        "motion_ticks": sum(1 for k in range(OBSTACLE_TICK, RUN_TICKS) if modes[k] == Mode.GOAL),
        "ticks_to_stop": stop,
        "ticks_to_resume": resume,
        "rejected": dict(sorted(scene.controller.rejected.items())),
    }


def run_attack(attack: Attack, key: Key | None, wrong_key: Key, seed: int = 27) -> dict[str, Any]:
    """One row: ``attack`` against a fresh controller loop and robot (signed with ``key``; None: plain)."""
    scene = _open_scene(key, wrong_key, seed)
    try:
        return _row(attack, scene, _run(scene, attack), key is not None)
    finally:
        _close_scene(scene)


def run_attacks(
    key: Key | None, wrong_key: Key, attacks: Sequence[Attack] = ATTACKS, seed: int = 27
) -> list[dict[str, Any]]:
    """Every attack's row (see the module docstring); ``wrong_key`` is the attacker's own key."""
    return [run_attack(attack, key, wrong_key, seed) for attack in attacks]


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    lines = [
        "| link | signed | attack | injected | accepted | motion ticks | ticks to STOP | ticks to resume |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        stop = "never" if r["ticks_to_stop"] is None else r["ticks_to_stop"]
        resume = "never" if r["ticks_to_resume"] is None else r["ticks_to_resume"]
        cells = (r["link"], "yes" if r["signed"] else "no", r["attack"], r["injected"], r["accepted"],
                 r["motion_ticks"], stop, resume)  # fmt: skip
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m hil.attacks_mavlink", description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter
    )
    parser.add_argument("--plain", action="store_true", help="attack the unsigned link instead (for comparison)")
    parser.add_argument("--json", type=output_file, metavar="FILE", help="also write the rows as JSON")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Exit 0 when no attack got a reading accepted or a tick of motion on the signed link, else 1."""
    args = build_parser().parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="pqlf-attacks-") as folder:  # throwaway keys, never kept
        key = load_key(generate_key(Path(folder) / "link.key"))
        wrong = load_key(generate_key(Path(folder) / "attacker.key"))
        rows = run_attacks(None if args.plain else key, wrong)
    print(markdown(rows), end="", flush=True)
    if args.json is not None:
        write_json_atomic(args.json, rows)
    broken = [r for r in rows if r["accepted"] or r["motion_ticks"]]
    return 1 if broken and not args.plain else 0


if __name__ == "__main__":
    sys.exit(main())
