"""``python -m hil.robot``: the simulated robot alone, serving its sensors on a pty or UDP, for a controller
started by hand in another terminal.

Examples::

    python -m hil.robot --link serial                 # prints the controller's command line, e.g.
    python -m controller --link serial:/dev/pts/7 --goal 8.50,7.25
    python -m hil.robot --link mavlink --port 14551   # then, in another terminal:
    python -m controller --link "mavlink:udpin:127.0.0.1:14551?peer=1" --goal 8.50,7.25
    python -m hil.robot --link mavlink --key robot.key   # MAVLink 2 signing: the controller needs the key too

Every 100 ms (absolute deadlines) it sends the sonars, the position fix and the heading; the latest command
drives it. Until the first command arrives the world stands still and unread pty bytes are thrown away, so
a controller that opens the port late sees only fresh data. It ends at the goal, after ``--ticks``, or on
SIGINT/SIGTERM. Exit status 0, 1 when the link cannot be opened, 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import termios
import time
import tty
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from controller.artifacts import FIXED_POINT_FILENAME
from controller.cli_args import HelpFormatter, add_verbosity, bounded_int, output_file, setup_logging
from controller.errors import LinkError
from controller.files import write_json_atomic
from controller.keys import load_key
from controller.link import Link
from controller.links import SerialLink, open_link
from controller.links.serial_link import PtyMaster
from controller.policies import DEFAULT_MODEL_DIR
from controller.security import Key
from hil.wire.ends import LOOPBACK
from hil.wire.faults import FaultConfig, FaultInjector, FaultyLink
from hil.wire.plant_end import RobotSide
from sim_stub.maps import MapType, Scenario
from sim_stub.plant import Plant

log = logging.getLogger("hil")  # not __name__: that is "__main__" under python -m
PERIOD_NS: Final = 100_000_000
DEFAULT_UDP_PORT: Final = 14551
STATUS_EVERY_TICKS: Final = 50


@dataclass
class Served:
    """The robot end of the wire, what a controller passes as ``--link``, and the pty slave we hold."""

    link: Link[Any]
    controller_url: str
    slave_fd: int | None = None

    def discard_unread(self) -> None:
        """Throw away sensor bytes no controller has read yet (pty only)."""
        if self.slave_fd is not None:
            termios.tcflush(self.slave_fd, termios.TCIFLUSH)

    def close(self) -> None:
        self.link.close()
        if self.slave_fd is not None:
            os.close(self.slave_fd)


def serve(kind: str, port: int, key: Key | None = None, freshness: Path | None = None) -> Served:
    """Open the robot end: a pty pair (serial, binary frames) or MAVLink to ``127.0.0.1:port``.

    ``key`` (MAVLink only): sign every frame and accept only signed ones; ``freshness`` keeps the signing
    timestamps across restarts. Raises :class:`LinkError` when it cannot be opened.
    """
    if kind == "serial" and key is not None:
        raise LinkError("a key signs the MAVLink link only; the serial robot is not secured yet")
    if kind == "serial":
        master, slave = os.openpty()
        tty.setraw(slave)  # the controller opens the slave as a raw serial port
        link = SerialLink({"main": PtyMaster(master)}, "binary", "robot")
        return Served(link, f"serial:{os.ttyname(slave)}", slave)
    signing: dict[str, Any] = {} if key is None else {"key": key, "freshness": freshness}
    try:
        mavlink = open_link(f"mavlink:udpout:{LOOPBACK}:{port}", role="robot", **signing)
    except ValueError as error:
        raise LinkError(str(error)) from error
    return Served(mavlink, f'"mavlink:udpin:{LOOPBACK}:{port}?peer=1"')


def controller_command(url: str, scenario: Scenario, key_file: Path | None = None) -> str:
    """The controller's command line for this robot; ``--policy table`` when no artefacts are built yet."""
    goal_n, goal_e = (float(v) for v in scenario.goal)
    built = (DEFAULT_MODEL_DIR / FIXED_POINT_FILENAME).is_file()
    key = "" if key_file is None else f" --key {key_file}"
    policy = "" if built else " --policy table"
    return f"python -m controller --link {url}{key} --goal {goal_n:.2f},{goal_e:.2f}{policy}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m hil.robot", description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter
    )
    add = parser.add_argument
    add("--link", choices=("serial", "mavlink"), required=True,
        help="serial: a pty (binary frames; its path is printed); mavlink: UDP to 127.0.0.1:PORT")  # fmt: skip
    add("--port", type=bounded_int(1, 65535), default=DEFAULT_UDP_PORT, help="UDP port of the controller (mavlink)")
    add("--world", choices=[m.value for m in MapType], default="free", help="map type")
    add("--obstacles", type=bounded_int(0, 1000), default=50, metavar="N", help="obstacle elements")
    add("--seed", type=bounded_int(0), default=0, metavar="N", help="scenario seed (start, goal, obstacles)")
    add("--ticks", type=bounded_int(1), default=6000, metavar="N", help="stop after N ticks of 100 ms once driving")
    add("--faults", default="", metavar="SPEC", help="fault injection, as python -m hil --faults")
    add("--json", type=output_file, metavar="FILE", help="also write the outcome as JSON")
    add("--key", type=Path, metavar="FILE", help="mavlink: sign with this link key (pqlf keygen FILE)")
    add("--freshness", type=Path, metavar="FILE", help="mavlink with --key: keep the signing timestamps here")
    add_verbosity(parser)
    return parser


class _Stop:
    """Set by SIGINT/SIGTERM; the loop checks it between ticks."""

    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, frame: Any) -> None:
        self.requested = True


def run(robot: RobotSide, served: Served, max_ticks: int, stop: _Stop) -> bool:
    """Tick on absolute deadlines until the goal, ``max_ticks`` driving ticks or ``stop``; True at the goal."""
    deadline = time.monotonic_ns()
    driving = False
    while not stop.requested and robot.tick < max_ticks:
        if driving:
            robot.actuate(expect_command=False)
            if robot.tick % STATUS_EVERY_TICKS == 0:
                north, east = robot.plant.read_position()
                log.info(
                    "tick %d: at N %.2f m, E %.2f m, %d commands", robot.tick, north, east, robot.commands_received
                )
            if robot.plant.at_goal():
                return True
        elif commands := robot.link.poll_commands():
            driving = True
            robot.commands_received += len(commands)
            log.info("first command received: driving")
        else:
            served.discard_unread()
        robot.sense()
        deadline += PERIOD_NS
        while (remaining := deadline - time.monotonic_ns()) > 0 and not stop.requested:
            time.sleep(min(remaining / 1e9, 0.05))
    return False


def outcome(robot: RobotSide, reached: bool, scenario: Scenario) -> dict[str, Any]:
    plant = robot.plant
    north, east = plant.read_position()
    return {
        "scenario": scenario.name,
        "reached_goal": reached,
        "ticks": robot.tick,
        "commands_received": robot.commands_received,
        "watchdog_stops": robot.watchdog_stops,
        "collisions": plant.collisions,
        "distance_m": round(plant.distance_m, 3),
        "position_ne_m": [round(north, 3), round(east, 3)],
        "link_rejected": dict(sorted(robot.link.rejected.items())),
    }


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbosity)
    try:
        faults = FaultConfig.parse(args.faults, args.seed)
    except ValueError as error:
        log.error("--faults: %s", error)
        return 2
    if args.freshness is not None and args.key is None:
        log.error("--freshness needs --key")
        return 2
    scenario = Scenario.generate(args.world, args.obstacles, args.seed)
    try:
        key = None if args.key is None else load_key(args.key)
        served = serve(args.link, args.port, key, args.freshness)
    except (OSError, ValueError) as error:  # LinkError, an unusable key or freshness file
        log.error("%s", error)
        return 1
    stop = _Stop()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    print(f"robot {scenario.name} waiting; in another terminal run:", flush=True)
    print(f"  {controller_command(served.controller_url, scenario, args.key)}", flush=True)
    robot = RobotSide(Plant(scenario), FaultyLink(served.link, FaultInjector(faults)))
    try:
        reached = run(robot, served, args.ticks, stop)
    finally:
        served.close()
    result = outcome(robot, reached, scenario)
    print(
        f"robot {scenario.name}: {'reached the goal' if reached else 'stopped'} after {result['ticks']} ticks, "
        f"{result['commands_received']} commands, {result['distance_m']:.2f} m travelled",
        flush=True,
    )
    if args.json is not None:
        write_json_atomic(Path(args.json), result)
        log.info("wrote %s", args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
