"""A real-time run of the bench: the controller's own 100 ms loop on the monotonic clock for N ticks.

A benchmark-style script, not a timed unit test. It drives one scenario for
``--ticks`` ticks (default 600 = 60 s; the run does not end at the goal, the
controller then holds ARRIVED) with the plant in a thread (CAN) or a process
(serial, MAVLink), and reports the period error (|start-to-start interval − 100 ms|)
p50 / p99 / max, the lateness, long loops (> 1.2 periods), overruns, skipped
deadlines and the per-tick compute, plus the failsafe counts (none expected without
injected faults).

    python -m hil.timing --ticks 600 --link can --json build/hil/realtime.json
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from controller.cli_args import HelpFormatter, output_file
from controller.errors import ModelError
from controller.files import write_json_atomic
from controller.policies import DEFAULT_MODEL_DIR, POLICY_NAMES, make_policy
from hil.realtime import run_realtime
from hil.trial import TrialSpec
from hil.wire.ends import LINK_KINDS
from hil.wire.faults import FaultConfig


def _ms(ns: int) -> str:
    return f"{ns / 1e6:.3f} ms"


def summary(record: dict[str, Any]) -> dict[str, Any]:
    loop = record["loop"]
    return {
        "link": record["link"],
        "scenario": record["scenario"],
        "ticks": loop["ticks"],
        "period_error_ns": loop["period_error_ns"],
        "lateness_ns": loop["lateness_ns"],
        "compute_us": record["compute_us"],
        "long_loops": loop["long_loops"],
        "overruns": loop["overruns"],
        "skipped_deadlines": loop["skipped_deadlines"],
        "failsafe": record["controller"]["failsafe"],
        "link_rejected": record["controller"]["link_rejected"],
        "robot": record["robot"],
        "faults": record["faults"]["injected"],
    }


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m hil.timing", description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter
    )
    parser.add_argument("--ticks", type=int, default=600, help="ticks of 100 ms (default 600 = 60 s)")
    parser.add_argument("--link", choices=LINK_KINDS, default="can", help="link (default can)")
    parser.add_argument("--policy", choices=POLICY_NAMES, default="fixed", help="policy (default fixed)")
    parser.add_argument("--model", type=Path, default=DEFAULT_MODEL_DIR, help="artefacts folder")
    parser.add_argument("--world", default="free", help="map type (default free)")
    parser.add_argument("--obstacles", type=int, default=50, help="obstacle elements (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="scenario seed (default 0)")
    parser.add_argument("--faults", default="", help="fault spec (see python -m hil --help); default none")
    parser.add_argument("--json", type=output_file, help="write the figures as JSON")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        faults = FaultConfig.parse(args.faults, args.seed)
        if args.ticks < 2:
            raise ValueError("--ticks must be at least 2")
        policy = make_policy(args.policy, args.model)
    except (ValueError, ModelError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2 if isinstance(error, ValueError) and not isinstance(error, ModelError) else 1
    spec = TrialSpec(args.world, args.obstacles, args.seed, args.link, args.ticks, faults, stop_at_goal=False)
    result = summary(run_realtime(spec, policy))
    pe, late = result["period_error_ns"], result["lateness_ns"]
    print(f"real time over {result['link']}: {result['ticks']} ticks of 100 ms ({result['scenario']})")
    print(f"period error: p50 {_ms(pe['p50'])}, p99 {_ms(pe['p99'])}, max {_ms(pe['max'])}")
    print(f"lateness:     p50 {_ms(late['p50'])}, p99 {_ms(late['p99'])}, max {_ms(late['max'])}")
    print(
        f"long loops {result['long_loops']}, overruns {result['overruns']}, "
        f"skipped deadlines {result['skipped_deadlines']}; compute p50 {result['compute_us']['p50']:.0f} µs, "
        f"p99 {result['compute_us']['p99']:.0f} µs"
    )
    print(
        f"failsafe {result['failsafe'] or 'none'} (without --faults: the plant's own sonar dropouts, "
        f"sent as 'no measurement'); link rejects {result['link_rejected'] or 'none'}",
        flush=True,
    )
    if args.json is not None:
        write_json_atomic(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
