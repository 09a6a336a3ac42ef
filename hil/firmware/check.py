"""The shipped network in the firmware, trial for trial: the C step (SIL) and the Cortex-M4 and M0 images (PIL).

``python -m hil.firmware.check --model DIR --json FILE [--evaluation TRIALS_CSV]`` runs every main trial
of the evaluation (the nine configurations × scenario seeds 0 … ``--trials`` − 1; ``--configs`` picks
some) in lockstep over virtual CAN with the fixed policy of ``DIR``:

* the Python controller (the model);
* the C step built with ``DIR``'s kernel (``--firmware host``, SIL), its every tick recorded;
* the recorded ticks replayed on QEMU's Cortex-M4 and Cortex-M0 (PIL, ``hil.firmware.pil_batch``:
  one boot per batch of trials, ``--workers`` QEMU processes at once), answer for answer.

Per configuration it reports the successes, and the ticks whose command differs from the model's in SIL
and on each MCU (the goal: none). With ``--evaluation`` (the ``trials.csv`` of ``python -m evaluation``)
the successes are set beside the evaluation's for ``--method``: they must agree within ``--tolerance``
trials in every configuration. ``--quick`` is the small sample instead: ``--trials`` Random100 trials in
SIL and the first ``--pil-trials`` in lockstep on the M4 over serial. Exit 1 on a differing tick or
successes further apart; the JSON (and a Markdown table beside it) say which.
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any, Final

from controller.cli_args import output_file
from controller.files import write_text_atomic
from controller.policies import Policy, make_policy
from hil.firmware.pil import PIL_TARGETS
from hil.firmware.pil_batch import RecordedTrial, differing_ticks, run_parallel
from hil.firmware.step import host_library, recording
from hil.lockstep import run_lockstep
from hil.trial import TrialSpec
from sim_stub.maps import OBSTACLE_COUNTS, MapType

CONFIGURATIONS: Final = tuple(
    (m.value, n) for m in (MapType.REGULAR, MapType.RANDOM, MapType.FREE) for n in OBSTACLE_COUNTS
)
"""The evaluation's nine configurations, in its order (``evaluation.report.tables.CONFIGS``)."""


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


def run_sample(args: argparse.Namespace) -> dict[str, Any]:
    """``--quick``: Random100 (or ``--world``, ``--obstacles``) trials in SIL, the first few in PIL lockstep."""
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


# --- every main trial: SIL recorded, then replayed on both MCUs ----------------------------------------


def differing_commands(model: list[Any], firmware: list[Any]) -> list[int]:
    """The ticks whose command differs (a tick only one side ran differs)."""
    differ = [k for k, (a, b) in enumerate(zip(model, firmware, strict=False)) if a != b]
    return differ + list(range(min(len(model), len(firmware)), max(len(model), len(firmware))))


@functools.cache
def _policy(model: Path) -> Policy:
    return make_policy("fixed", model)


def record_trial(spec: TrialSpec) -> tuple[dict[str, Any], RecordedTrial]:
    """One scenario by the model and by the C step, its ticks recorded: the row and the recording."""
    policy = _policy(spec.model_dir) if spec.model_dir is not None else make_policy("table", Path("."))
    model = run_lockstep(spec, policy)
    with recording() as recorded:
        sil = run_lockstep(replace(spec, firmware="host"), policy)
    row = {
        "config": f"{spec.world}{spec.obstacles}",
        "seed": spec.seed,
        "success": bool(model["success"]),
        "ticks": len(model["_commands"]),
        "sil_differing": differing_commands(model["_commands"], sil["_commands"]),
    }
    return row, recorded[0]


def kernel_folder(model: Path) -> Path:
    """The export folder whose kernel the images link (as ``hil.firmware.step.make_controller`` resolves it)."""
    return (model if model.is_dir() else model.parent).resolve()


def configuration_rows(rows: list[dict[str, Any]], configs: list[str]) -> dict[str, dict[str, Any]]:
    """Per configuration: trials, ticks, successes, and the differing ticks of SIL and each MCU."""
    out: dict[str, dict[str, Any]] = {}
    for name in configs:
        mine = [r for r in rows if r["config"] == name]
        out[name] = {
            "trials": len(mine),
            "ticks": sum(r["ticks"] for r in mine),
            "successes": sum(r["success"] for r in mine),
            "sil_differing_ticks": sum(len(r["sil_differing"]) for r in mine),
            **{f"{fw}_differing_ticks": sum(r[f"{fw}_differing"] for r in mine) for fw in PIL_TARGETS},
        }
    return out


def run_full(args: argparse.Namespace) -> dict[str, Any]:
    """Every trial of ``args.configs`` × seeds in SIL, then on each MCU; the summary (module docstring)."""
    configs = [c for c in CONFIGURATIONS if f"{c[0]}{c[1]}" in args.configs]
    specs = [TrialSpec(world, n, seed, "can", step_limit=args.steps, model_dir=args.model)
             for world, n in configs for seed in range(args.trials)]  # fmt: skip
    started = time.perf_counter()
    host_library(kernel_folder(args.model))  # built once, before the workers fork
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(record_trial, specs))
    rows = [row for row, _ in results]
    recorded = [trial for _, trial in results]
    seconds = {"sil": round(time.perf_counter() - started, 1)}
    for firmware in PIL_TARGETS:
        began = time.perf_counter()
        answers = run_parallel(recorded, firmware, kernel_folder(args.model), args.workers)
        for row, trial, got in zip(rows, recorded, answers, strict=True):
            row[f"{firmware}_differing"] = len(set(differing_ticks(trial, got)) | set(row["sil_differing"]))
        seconds[firmware] = round(time.perf_counter() - began, 1)
    names = [f"{w}{n}" for w, n in configs]
    summary: dict[str, Any] = {
        "model": str(args.model),
        "link": "can",
        "configurations": configuration_rows(rows, names),
        "trials": [{**r, "sil_differing": len(r["sil_differing"])} for r in rows],
        "seconds": seconds,
    }
    differing = sum(
        v for c in summary["configurations"].values() for k, v in c.items() if k.endswith("_differing_ticks")
    )
    ok = differing == 0
    if args.evaluation is not None:
        for name in names:
            evaluated = evaluation_successes(args.evaluation, args.method, name, range(args.trials))
            entry = summary["configurations"][name]
            entry["evaluation_successes"] = sum(evaluated.values())
            mine = [r for r in rows if r["config"] == name]
            entry["evaluation_differing_seeds"] = [r["seed"] for r in mine if r["success"] != evaluated[r["seed"]]]
            ok = ok and abs(entry["successes"] - entry["evaluation_successes"]) <= args.tolerance
        summary["evaluation"] = {"method": args.method, "tolerance": args.tolerance}
    summary["ok"] = ok
    summary["seconds"]["total"] = round(time.perf_counter() - started, 1)
    return summary


def markdown(summary: dict[str, Any]) -> str:
    """The per-configuration table of :func:`run_full`'s summary."""
    head = ["configuration", "trials", "ticks", "successes", "evaluation", "SIL ≠ model", "M4 ≠ model", "M0 ≠ model"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, c in summary["configurations"].items():
        cells = [name, c["trials"], c["ticks"], c["successes"], c.get("evaluation_successes", "–"),
                 c["sil_differing_ticks"], c["qemu-m4_differing_ticks"], c["qemu-m0_differing_ticks"]]  # fmt: skip
        lines.append("| " + " | ".join(str(v) for v in cells) + " |")
    s = summary["seconds"]
    lines.append(
        f"\nWall time: {s['total']} s (model + SIL {s['sil']} s, PIL M4 {s['qemu-m4']} s, M0 {s['qemu-m0']} s)."
    )
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m hil.firmware.check", description=__doc__.split("\n\n")[0])
    add = parser.add_argument
    add("--model", type=Path, required=True, help="export folder of the shipped network (fixed_point.json, kernel)")
    add("--json", type=output_file, required=True, help="summary file (checked now, written atomically)")
    add("--configs", default=",".join(f"{w}{n}" for w, n in CONFIGURATIONS),
        help="comma-separated configurations (default: all nine)")  # fmt: skip
    add("--trials", type=int, default=30, help="scenario seeds 0 … N−1 per configuration (default 30)")
    add("--workers", type=int, default=2, help="processes for the trials, QEMU instances per MCU (default 2)")
    add("--quick", action="store_true", help="the sample instead: --world/--obstacles in SIL, a few in PIL lockstep")
    add("--world", default="random", choices=("free", "regular", "random"), help="--quick: room kind (random)")
    add("--obstacles", type=int, default=100, help="--quick: obstacles (default 100)")
    add("--pil-trials", type=int, default=5, help="--quick: the first N also on QEMU's Cortex-M4 (default 5)")
    add("--steps", type=int, default=3000, help="ticks per trial at most, as the evaluation (default 3000)")
    add("--evaluation", type=Path, metavar="TRIALS_CSV", help="compare the successes with this evaluation's")
    add("--method", default="pqlf", help="the evaluation's method of this network (default pqlf)")
    add("--tolerance", type=int, default=1, help="successes the bench may differ from the evaluation by (default 1)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    known = {f"{w}{n}" for w, n in CONFIGURATIONS}
    args.configs = [c for c in args.configs.split(",") if c]
    if args.trials < 1 or args.pil_trials < 0 or args.steps < 1 or args.obstacles < 0 or args.tolerance < 0:
        print("error: --trials and --steps must be positive, the others non-negative", file=sys.stderr)
        return 2
    if args.workers < 1 or not args.configs or set(args.configs) - known:
        print(f"error: --workers must be positive, --configs some of {', '.join(sorted(known))}", file=sys.stderr)
        return 2
    try:
        summary = run_sample(args) if args.quick else run_full(args)
    except (OSError, ValueError, KeyError) as error:  # a missing model or CSV, a CSV without the trials
        print(f"error: {error}", file=sys.stderr)
        return 2
    write_text_atomic(args.json, json.dumps(summary, indent=1) + "\n")
    if not args.quick:
        table = markdown(summary)
        write_text_atomic(args.json.with_suffix(".md"), table)
        print(table, end="")
        print(f"{'OK' if summary['ok'] else 'DIFFERENCES'} -> {args.json}")
        return 0 if summary["ok"] else 1
    line = (f"{summary['config']}: {summary['successes']}/{args.trials} successes; C step identical to the model on "
            f"{args.trials - len(summary['sil_disagreeing'])}/{args.trials} trials, QEMU Cortex-M4 on "
            f"{summary['pil_trials'] - len(summary['pil_disagreeing'])}/{summary['pil_trials']}")  # fmt: skip
    if "evaluation" in summary:
        line += f"; the evaluation {summary['evaluation']['successes']}/{args.trials}"
    print(f"{line} ({summary['seconds']} s) -> {args.json}")
    return 0 if summary["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
