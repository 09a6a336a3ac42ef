"""The shipped network in the firmware, trial for trial: the C step (SIL) and the Cortex-M4 image (PIL).

``python -m hil.firmware.check --model DIR --json FILE [--evaluation TRIALS_CSV]`` runs each bench trial
(lockstep, fixed policy of ``DIR``, scenario seeds 0 … ``--trials`` − 1) three ways:

* the Python controller over virtual CAN (the model);
* the C step built with ``DIR``'s kernel over the same link (``--firmware host``);
* for the first ``--pil-trials``, the step on QEMU's Cortex-M4 over serial (``--firmware qemu-m4``),
  against the Python controller over serial.

A trial agrees when the firmware's commands equal the model's, tick for tick. With ``--evaluation`` (the
``trials.csv`` of ``python -m evaluation``) the bench's successes are compared with the evaluation's for
``--method`` on the same scenarios: they must agree within ``--tolerance`` trials (± 1 by default). Exit 1
when a trial disagrees or the success differs by more; the JSON says which.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from controller.cli_args import output_file
from controller.files import write_text_atomic
from controller.policies import Policy, make_policy
from hil.lockstep import run_lockstep
from hil.trial import TrialSpec


def check_trial(spec: TrialSpec, policy: Policy, pil: bool) -> dict[str, Any]:
    """One scenario: the model's outcome and whether the C step (and, with ``pil``, QEMU) commanded the same."""
    model = run_lockstep(spec, policy)
    sil = run_lockstep(replace(spec, firmware="host"), policy)
    row: dict[str, Any] = {
        "seed": spec.seed,
        "success": bool(model["success"]),
        "steps": model["steps"],
        "sil_identical": sil["_commands"] == model["_commands"],
    }
    if pil:
        serial = replace(spec, link="serial")
        reference = run_lockstep(serial, policy)
        target = run_lockstep(replace(serial, firmware="qemu-m4"), policy)
        row["pil_identical"] = target["_commands"] == reference["_commands"]
    return row


def evaluation_successes(path: Path, method: str, config: str, seeds: range) -> dict[int, bool]:
    """Each seed's success in an evaluation's ``trials.csv`` (main trials of ``method`` on ``config``)."""
    with path.open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["method"] == method and r["config"] == config and not r["variant"]]
    found = {int(r["seed"]): r["success"] == "True" for r in rows if int(r["seed"]) in seeds}
    missing = sorted(set(seeds) - set(found))
    if missing:
        raise ValueError(f"{path} has no {method} trial on {config} for seeds {missing}")
    return found


def run(args: argparse.Namespace) -> dict[str, Any]:
    policy = make_policy("fixed", args.model)
    started = time.perf_counter()
    rows = [
        check_trial(TrialSpec(args.world, args.obstacles, seed, "can", step_limit=args.steps, model_dir=args.model),
                    policy, seed < args.pil_trials)
        for seed in range(args.trials)
    ]  # fmt: skip
    summary: dict[str, Any] = {
        "model": str(args.model),
        "config": f"{args.world}{args.obstacles}",
        "trials": rows,
        "successes": sum(r["success"] for r in rows),
        "sil_disagreeing": [r["seed"] for r in rows if not r["sil_identical"]],
        "pil_trials": sum("pil_identical" in r for r in rows),
        "pil_disagreeing": [r["seed"] for r in rows if r.get("pil_identical") is False],
    }
    ok = not summary["sil_disagreeing"] and not summary["pil_disagreeing"]
    if args.evaluation is not None:
        evaluated = evaluation_successes(args.evaluation, args.method, summary["config"], range(args.trials))
        summary["evaluation"] = {
            "method": args.method,
            "successes": sum(evaluated.values()),
            "differing_seeds": [r["seed"] for r in rows if r["success"] != evaluated[r["seed"]]],
            "tolerance": args.tolerance,
        }
        ok = ok and abs(summary["successes"] - summary["evaluation"]["successes"]) <= args.tolerance
    summary["ok"] = ok
    summary["seconds"] = round(time.perf_counter() - started, 1)
    return summary


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m hil.firmware.check", description=__doc__.split("\n\n")[0])
    add = parser.add_argument
    add("--model", type=Path, required=True, help="export folder of the shipped network (fixed_point.json, kernel)")
    add("--json", type=output_file, required=True, help="summary file (checked now, written atomically)")
    add("--world", default="random", choices=("free", "regular", "random"), help="room kind (default random)")
    add("--obstacles", type=int, default=100, help="obstacles (default 100)")
    add("--trials", type=int, default=30, help="scenario seeds 0 … N−1 (default 30)")
    add("--pil-trials", type=int, default=5, help="of them, the first N also on QEMU's Cortex-M4 (default 5)")
    add("--steps", type=int, default=3000, help="ticks per trial at most, as the evaluation (default 3000)")
    add("--evaluation", type=Path, metavar="TRIALS_CSV", help="compare the successes with this evaluation's")
    add("--method", default="pqlf", help="the evaluation's method of this network (default pqlf)")
    add("--tolerance", type=int, default=1, help="successes the bench may differ from the evaluation by (default 1)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.trials < 1 or args.pil_trials < 0 or args.steps < 1 or args.obstacles < 0 or args.tolerance < 0:
        print("error: --trials and --steps must be positive, the others non-negative", file=sys.stderr)
        return 2
    try:
        summary = run(args)
    except (OSError, ValueError, KeyError) as error:  # a missing model or CSV, a CSV without the trials
        print(f"error: {error}", file=sys.stderr)
        return 2
    write_text_atomic(args.json, json.dumps(summary, indent=1) + "\n")
    line = (f"{summary['config']}: {summary['successes']}/{args.trials} successes; C step identical to the model on "
            f"{args.trials - len(summary['sil_disagreeing'])}/{args.trials} trials, QEMU Cortex-M4 on "
            f"{summary['pil_trials'] - len(summary['pil_disagreeing'])}/{summary['pil_trials']}")  # fmt: skip
    if "evaluation" in summary:
        line += f"; the evaluation {summary['evaluation']['successes']}/{args.trials}"
    print(f"{line} ({summary['seconds']} s) -> {args.json}")
    return 0 if summary["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
