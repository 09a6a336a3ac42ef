"""Lockstep speed of the bench: plant + CAN link + fixed-point controller, simulated ticks per second.

A benchmark, not a test: it prints the figure (for the README) and writes it as JSON.
It runs whole lockstep trials (scenario generation excluded, traces kept in memory as
in every run) until ``--ticks`` simulated ticks have passed, and also times the plant
alone, so the cost of the link and the controller can be read off.

With ``--pil`` it measures processor in the loop instead, per QEMU instance, on the Cortex-M4 and M0:
lockstep (one UART round trip per tick, the image built beforehand) and batches (``hil.firmware.pil_batch``:
ticks recorded on the host step, then replayed in one QEMU boot, the boot included; median of
``--repeats``).

    python -m hil.speed --ticks 5000 --json build/hil/speed.json
    python -m hil.speed --pil --ticks 5000 --json build/hil/pil_speed.json
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

from controller.cli_args import HelpFormatter, output_file
from controller.errors import ModelError
from controller.files import write_json_atomic
from controller.policies import DEFAULT_MODEL_DIR, POLICY_NAMES, Policy, make_policy
from hil.firmware.pil import PIL_TARGETS, pil_image
from hil.firmware.pil_batch import RecordedTrial, batch_image, run_batch
from hil.firmware.step import recording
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
        "machine": _machine(),
    }


def _machine() -> dict[str, Any]:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (0.0, 0.0, 0.0)
    return {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform(),
            "load_average": [round(v, 2) for v in load]}  # fmt: skip


def record_host_ticks(
    policy: Policy, link: str, world: str, obstacles: int, ticks: int, seed: int
) -> list[RecordedTrial]:
    """Lockstep trials of the host step (seeds ``seed``, …) until ``ticks`` ticks, every tick recorded."""
    trials: list[RecordedTrial] = []
    while sum(len(t.ticks) for t in trials) < ticks:
        left = ticks - sum(len(t.ticks) for t in trials)
        spec = TrialSpec(world, obstacles, seed + len(trials), link, step_limit=min(1500, left), firmware="host")
        with recording() as recorded:
            run_lockstep(spec, policy)
        trials += recorded
    return trials


def pil_bench(policy: Policy, link: str, world: str, obstacles: int, ticks: int, seed: int, repeats: int,
              lockstep_ticks: int, model_dir: Path | None) -> dict[str, Any]:  # fmt: skip
    """PIL ticks per second per QEMU instance on each MCU: lockstep and batches (module docstring)."""
    kernel = None if policy.name == "table" else model_dir
    trials = record_host_ticks(policy, link, world, obstacles, ticks, seed)
    total = sum(len(t.ticks) for t in trials)
    out: dict[str, Any] = {"link": link, "world": world, "obstacles": obstacles, "policy": policy.name}
    for firmware, cpu in PIL_TARGETS.items():
        batch_image(kernel, cpu)
        pil_image(kernel, cpu)  # both built outside the timing
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            run_batch(trials, firmware, kernel)
            times.append(time.perf_counter() - started)
        spec = TrialSpec(world, obstacles, seed, link, step_limit=lockstep_ticks, stop_at_goal=False,
                         firmware=firmware, model_dir=model_dir)  # fmt: skip
        started = time.perf_counter()
        done = run_lockstep(spec, policy)["loop"]["ticks"]
        lockstep_s = time.perf_counter() - started
        out[firmware] = {
            "batch_ticks": total,
            "batch_seconds": [round(t, 3) for t in times],
            "batch_ticks_per_s": total / statistics.median(times),
            "lockstep_ticks": done,
            "lockstep_ticks_per_s": done / lockstep_s,
        }
        out[firmware]["meets_target"] = out[firmware]["batch_ticks_per_s"] >= TARGET_TICKS_PER_S
    out["target_ticks_per_s"] = TARGET_TICKS_PER_S
    out["machine"] = _machine()
    return out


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
    parser.add_argument("--pil", action="store_true", help="PIL on QEMU's Cortex-M4 and M0 instead (module docstring)")
    parser.add_argument("--repeats", type=int, default=3, help="--pil: batch runs, the median kept (default 3)")
    parser.add_argument("--lockstep-ticks", type=int, default=300, help="--pil: lockstep ticks per MCU (default 300)")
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
    if args.pil:
        return main_pil(args, policy)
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


def main_pil(args: argparse.Namespace, policy: Policy) -> int:
    if args.link not in ("can", "serial") or args.repeats < 1 or args.lockstep_ticks < 1:
        print(
            "error: --pil runs over --link can or serial, with positive --repeats and --lockstep-ticks", file=sys.stderr
        )
        return 2
    result = pil_bench(policy, args.link, args.world, args.obstacles, args.ticks, args.seed, args.repeats,
                       args.lockstep_ticks, args.model)  # fmt: skip
    for firmware in PIL_TARGETS:
        r = result[firmware]
        print(f"PIL {firmware} over {args.link}, {policy.name}: batches {r['batch_ticks_per_s']:.0f} simulated ticks/s "
              f"per QEMU instance ({r['batch_ticks']} ticks, median of {args.repeats}; target "
              f"{TARGET_TICKS_PER_S:.0f}: {'met' if r['meets_target'] else 'NOT met'}); lockstep over the UART "
              f"{r['lockstep_ticks_per_s']:.0f} ticks/s ({r['lockstep_ticks']} ticks)", flush=True)  # fmt: skip
    print(f"load average {result['machine']['load_average']} on {result['machine']['cpus']} CPUs")
    if args.json is not None:
        write_json_atomic(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
