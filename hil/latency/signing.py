"""What MAVLink 2 signing costs the controller per tick: ``python -m hil.latency.signing [--ticks N]``.

Per tick the robot end sends one sensor set (three DISTANCE_SENSOR, LOCAL_POSITION_NED, ATTITUDE, and a
HEARTBEAT every tenth) over UDP on 127.0.0.1; once it is readable, the controller's link is timed
(``perf_counter_ns``) over ``poll()`` plus ``send_command()``: the link's share of a tick. Three links:
plain, signed, and signed with a freshness file (a stream save every 10 polls). Keys are throwaway ones
in a temporary folder. A benchmark, not a test: the figures go to docs/RESULTS.md with the commit.
"""

from __future__ import annotations

import argparse
import json
import select
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from controller.keys import generate_key, load_key
from controller.links import open_link
from controller.links.mavlink_link import MavlinkLink
from controller.loop import Percentiles
from controller.messages import HeadingReading, Mode, PositionFix, Reading, Sonar, SonarReading, SteeringCommand
from hil.wire.ends import LOOPBACK

READINGS: list[Reading] = [
    SonarReading(Sonar.LEFT, 120),
    SonarReading(Sonar.FRONT, 300),
    SonarReading(Sonar.RIGHT, 80),
    PositionFix(1.0, 2.0),
    HeadingReading(0.5),
]


def link_tick_ns(options: dict[str, Any], ticks: int) -> list[int]:
    """The controller link's poll + send per tick, ns, over ``ticks`` ticks (after 20 of warm-up)."""
    controller = open_link(f"mavlink:udpin:{LOOPBACK}:0", **options.get("controller", {}))
    assert isinstance(controller, MavlinkLink)
    port = controller.connection.port.getsockname()[1]
    robot = open_link(f"mavlink:udpout:{LOOPBACK}:{port}", "robot", **options.get("robot", {}))
    samples: list[int] = []
    try:
        for tick in range(ticks + 20):
            robot.send_readings(READINGS)
            select.select([controller.connection.port], [], [], 1.0)
            time.sleep(0.0005)  # the datagrams behind the first
            started = time.perf_counter_ns()
            got = controller.poll()
            controller.send_command(SteeringCommand(tick, Mode.GOAL, 0, 5.0, 0.2))
            elapsed = time.perf_counter_ns() - started
            if len(got) != len(READINGS):
                raise RuntimeError(f"tick {tick}: {len(got)} readings, rejected {dict(controller.rejected)}")
            if tick >= 20:
                samples.append(elapsed)
            robot.poll_commands()
    finally:
        robot.close()
        controller.close()
    return samples


def measure(ticks: int) -> dict[str, dict[str, float]]:
    with tempfile.TemporaryDirectory(prefix="pqlf-signing-bench-") as folder:
        key = load_key(generate_key(Path(folder) / "link.key"))
        variants: dict[str, dict[str, Any]] = {
            "plain": {},
            "signed": {"controller": {"key": key}, "robot": {"key": key}},
            "signed + freshness file": {
                "controller": {"key": key, "freshness": Path(folder) / "controller.fv"},
                "robot": {"key": key, "freshness": Path(folder) / "robot.fv"},
            },
        }
        report = {}
        for name, options in variants.items():
            p = Percentiles.of(link_tick_ns(options, ticks))
            report[name] = {"p50_us": p.p50 / 1e3, "p99_us": p.p99 / 1e3, "max_us": p.max / 1e3}
    return report


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hil.latency.signing", description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=2000, help="timed ticks per link (default 2000)")
    args = parser.parse_args(argv)
    if args.ticks < 1:
        print("error: --ticks must be positive", file=sys.stderr)
        return 2
    print(json.dumps(measure(args.ticks), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
