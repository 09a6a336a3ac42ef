"""Lockstep speed of the bench: plant + CAN link + fixed-point controller, simulated ticks per second.

A benchmark, not a test: it prints the figure (for the README) and writes it as JSON.
It runs whole lockstep trials (scenario generation excluded, traces kept in memory as
in every run) until ``--ticks`` simulated ticks have passed, and also times the plant
alone, so the cost of the link and the controller can be read off.

    python -m hil.speed --ticks 5000 --json build/hil/speed.json
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

from controller.cli_args import HelpFormatter, output_file
from controller.errors import ModelError
from controller.files import write_json_atomic
from controller.policies import DEFAULT_MODEL_DIR, POLICY_NAMES, Policy, make_policy
from hil.lockstep import run_lockstep
from hil.trial import TrialSpec
from hil.wire.ends import LINK_KINDS
from sim_stub.plant import TICK_S, Plant

TARGET_TICKS_PER_S: Final = 1000.0


def plant_only(spec: TrialSpec, ticks: int) -> float:
    """Plant ticks per second with sensors read every tick and a constant command (no link, no controller)."""
    plant = Plant(spec.scenario(), spec.plant)
    started = time.perf_counter()
    for _ in range(ticks):
        plant.read_sonars()
        plant.read_position()
        plant.read_heading()
        plant.step(TICK_S, 10.0, 0.2)
    return ticks / (time.perf_counter() - started)


def bench(policy: Policy, link: str, world: str, obstacles: int, ticks: int, seed: int) -> dict[str, Any]:
    """Run lockstep trials (seeds ``seed``, ``seed + 1``, …) until ``ticks`` ticks; returns the figures."""
    total_ticks, elapsed, trials, index = 0, 0.0, 0, 0
    while total_ticks < ticks:
        spec = TrialSpec(world, obstacles, seed + index, link, step_limit=min(1500, ticks - total_ticks))
        spec.scenario()  # generated (and cached) outside the timing
        started = time.perf_counter()
        record = run_lockstep(spec, policy)
        elapsed += time.perf_counter() - started
        total_ticks += record["loop"]["ticks"]
        trials += 1
        index += 1
    rate = total_ticks / elapsed
    return {
        "link": link,
        "world": world,
        "obstacles": obstacles,
        "policy": policy.name,
        "ticks": total_ticks,
        "trials": trials,
        "seconds": elapsed,
        "ticks_per_s": rate,
        "target_ticks_per_s": TARGET_TICKS_PER_S,
        "meets_target": rate >= TARGET_TICKS_PER_S,
        "plant_only_ticks_per_s": plant_only(TrialSpec(world, obstacles, seed, link), min(ticks, 2000)),
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()},
    }


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m hil.speed", description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter
    )
    parser.add_argument("--ticks", type=int, default=5000, help="simulated ticks to run (default 5000)")
    parser.add_argument("--link", choices=LINK_KINDS, default="can", help="link (default can)")
    parser.add_argument("--policy", choices=POLICY_NAMES, default="fixed", help="policy (default fixed)")
    parser.add_argument("--model", type=Path, default=DEFAULT_MODEL_DIR, help="artefacts folder")
    parser.add_argument("--world", default="free", help="map type (default free)")
    parser.add_argument("--obstacles", type=int, default=50, help="obstacle elements (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="first scenario seed (default 0)")
    parser.add_argument("--json", type=output_file, help="write the figures as JSON")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.ticks < 1:
        print("error: --ticks must be positive", file=sys.stderr)
        return 2
    try:
        policy = make_policy(args.policy, args.model)
    except ModelError as error:
        print(f"error: {error} (build the artefacts first: make run)", file=sys.stderr)
        return 1
    result = bench(policy, args.link, args.world, args.obstacles, args.ticks, args.seed)
    print(
        f"lockstep {result['link']} + {result['policy']} controller + plant: "
        f"{result['ticks_per_s']:.0f} simulated ticks/s ({result['ticks']} ticks in {result['seconds']:.2f} s, "
        f"{result['trials']} trials; target {TARGET_TICKS_PER_S:.0f}: "
        f"{'met' if result['meets_target'] else 'NOT met'}); plant alone {result['plant_only_ticks_per_s']:.0f}/s",
        flush=True,
    )
    if args.json is not None:
        write_json_atomic(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
