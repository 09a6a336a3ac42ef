"""``python -m evaluation.floors --models DIR --out DIR``: what the sonar floor rule costs (docs/EVALUATION.md).

A MaxBotix sonar reports anything nearer than its floor as the floor (XL 20 cm, HRLV 30 cm), and the controller
takes a reading at the floor as blocked (``ControllerConfig.sonar_floor_cm``). That keeps the robot off an
obstacle it cannot see closer, and makes it avoid earlier than the 20 cm threshold: with the HRLV from 30 cm.
This runs the shipped PQLF (``pqlf``: the fixed-point network through the controller, as deployed) and the
table-only controller on the main trials (the nine configurations × evaluation seeds, as
:func:`evaluation.trials.build_trials` builds them) with the ideal sensor, the XL floor and the HRLV floor
(each in the plant and in the controller), and writes ``floors.md`` and ``floors.json``: success and the mean
time to goal (of the successful trials) per configuration and floor.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Final

from controller.cli_args import HelpFormatter, bounded_int
from controller.files import write_json_atomic, write_text_atomic
from evaluation.progress import Progress
from evaluation.report import stats
from evaluation.report.tables import CONFIG_NAMES, compare_proportions, proportion
from evaluation.training_jobs import FULL, Budget
from evaluation.trials import NETWORK_FOLDERS, Trial, TrialResult, build_trials, run_trials
from hil.trial import SONAR_MODELS, sonar_floor_cm
from sim_stub import TICK_S

FLOOR_METHODS: Final = ("pqlf", "table")
"""The shipped PQLF and the table-only controller it is measured against."""
FLOOR_SONARS: Final = ("ideal", "xl", "hrlv")
"""The ideal sensor (no floor), and the two models whose floor is at or above the 20 cm threshold."""
ALL: Final = "all"
"""The row over the nine configurations."""
FLOORS_HELP: Final = (
    "What the sonar floor costs: the shipped PQLF and the table-only controller on the main trials (nine "
    "configurations x evaluation seeds) with the ideal sensor, the XL floor (20 cm) and the HRLV floor (30 cm), "
    "in the plant and in the controller; success and mean time to goal per configuration and floor into "
    "floors.md and floors.json."
)
_MODEL_FOLDERS: Final = {"ql": "ql", **NETWORK_FOLDERS}


def floor_trials(models: Path, budget: Budget, methods: Sequence[str] = FLOOR_METHODS,
                 sonars: Sequence[str] = FLOOR_SONARS) -> list[Trial]:  # fmt: skip
    """The main trials of ``methods`` (nine configurations × evaluation seeds ``0 .. budget.trials - 1``), once per
    sonar: the evaluation's own trials (:func:`build_trials`) with :attr:`Trial.sonar` set."""
    main = [t for t in build_trials(methods, models, budget, ()) if t.variant == "" and
            f"{t.map_type}{t.n_obstacles}" in CONFIG_NAMES]  # fmt: skip
    return [replace(trial, sonar=sonar) for sonar in sonars for trial in main]


def _cell(rows: Sequence[TrialResult]) -> dict[str, Any]:
    """Successes, the Wilson interval, the mean time to goal of the successes (s) and the failures by cause."""
    won = [r for r in rows if r.success]
    share = proportion(len(won), len(rows))
    causes = Counter(stats.cause(r) for r in rows if not r.success)
    return {"n": len(rows), "successes": len(won), "success_pct": 100 * share["rate"],
            "wilson_pct": [100 * v for v in share["wilson"]],
            "mean_time_s": sum(r.ticks for r in won) * TICK_S / len(won) if won else math.nan,
            "failures": dict(sorted(causes.items()))}  # fmt: skip


def summarise(trials: Sequence[Trial], results: Sequence[TrialResult]) -> dict[str, Any]:
    """``{method: {sonar: {"floor_cm": .., "configs": {config or "all": cell}}}}``; per method and sonar after the
    first (the reference, the ideal sensor by default), Fisher's p of its successes against the reference's
    over all configurations."""
    by: dict[tuple[str, str, str], list[TrialResult]] = {}
    for trial, result in zip(trials, results, strict=True):
        for config in (result.config, ALL):
            by.setdefault((trial.method, trial.sonar, config), []).append(result)
    methods = list(dict.fromkeys(t.method for t in trials))
    sonars = list(dict.fromkeys(t.sonar for t in trials))
    reference = sonars[0] if sonars else ""
    table: dict[str, Any] = {}
    for method in methods:
        table[method] = {}
        for sonar in sonars:
            cells = {c: _cell(by.get((method, sonar, c), [])) for c in (*CONFIG_NAMES, ALL)}
            table[method][sonar] = {"floor_cm": sonar_floor_cm(sonar), "configs": cells}
            base = by.get((method, reference, ALL), [])
            if sonar != reference:
                mine = by.get((method, sonar, ALL), [])
                cells[ALL]["fisher_p_vs_reference"] = compare_proportions(
                    sum(r.success for r in mine), len(mine), sum(r.success for r in base), len(base)
                )["fisher_p"]
    return table


def _fmt_time(value: float) -> str:
    return "–" if math.isnan(value) else f"{value:.1f}"


def markdown(summary: dict[str, Any], header: dict[str, Any]) -> str:
    """One table per method: per configuration, success (k/n) and mean time to goal per floor."""
    lines = [
        "# What the sonar floor costs",
        "",
        f"Main trials: nine configurations × evaluation seeds 0–{header['trials'] - 1}, at most "
        f"{header['max_ticks']} ticks. Floors in the plant (anything nearer reads as the floor) and in the "
        "controller (a reading at the floor is blocked). Success: k/n; time: mean time to goal of the "
        "successful trials, seconds.",
        "",
    ]
    for method, by_sonar in summary.items():
        sonars = list(by_sonar)
        names = [f"{s} ({by_sonar[s]['floor_cm']} cm)" if s != "ideal" else "ideal" for s in sonars]
        lines += [f"## {method}", ""]
        lines.append("| configuration | " + " | ".join(f"{n} success | {n} time s" for n in names) + " |")
        lines.append("|---|" + "---:|---:|" * len(sonars))
        for config in (*CONFIG_NAMES, ALL):
            cells = [by_sonar[s]["configs"][config] for s in sonars]
            row = " | ".join(f"{c['successes']}/{c['n']} | {_fmt_time(c['mean_time_s'])}" for c in cells)
            lines.append(f"| {'**all**' if config == ALL else config} | {row} |")
        lines.append("")
        for sonar in sonars:
            cell = by_sonar[sonar]["configs"][ALL]
            causes = ", ".join(f"{k} {v}" for k, v in cell["failures"].items()) or "none"
            p = cell.get("fisher_p_vs_reference")
            vs = "" if p is None else f"; against {sonars[0]}: Fisher p = {p:.3g}"
            lines.append(f"- {sonar}: {cell['success_pct']:.1f} % [{cell['wilson_pct'][0]:.1f}, "
                         f"{cell['wilson_pct'][1]:.1f}] success, failures: {causes}{vs}")  # fmt: skip
        lines.append("")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m evaluation.floors", description=FLOORS_HELP, formatter_class=HelpFormatter
    )
    add = parser.add_argument
    add("--models", type=Path, required=True, metavar="DIR",
        help="a models folder of python -m evaluation (pqlf/model.json; read, never written)")  # fmt: skip
    add("--out", type=Path, required=True, metavar="DIR", help="where floors.md and floors.json go")
    add("--trials", type=bounded_int(1, 10_000), default=FULL.trials, metavar="N",
        help=f"evaluation seeds 0..N-1 per configuration (default {FULL.trials})")  # fmt: skip
    add("--max-ticks", type=bounded_int(1), default=FULL.max_ticks, metavar="N",
        help=f"ticks per trial before a timeout (default {FULL.max_ticks}, the evaluation's)")  # fmt: skip
    add("--methods", nargs="+", choices=("table", *_MODEL_FOLDERS), default=list(FLOOR_METHODS),
        help=f"class methods to run (default {' '.join(FLOOR_METHODS)})")  # fmt: skip
    add("--sonars", nargs="+", choices=SONAR_MODELS, default=list(FLOOR_SONARS),
        help=f"sensors, the first the reference (default {' '.join(FLOOR_SONARS)})")  # fmt: skip
    add("--workers", type=bounded_int(1, 256), default=min(2, os.cpu_count() or 1), metavar="N",
        help="worker processes (default 2)")  # fmt: skip
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    for method in args.methods:
        folder = _MODEL_FOLDERS.get(method)
        if folder is not None and not (args.models / folder).is_dir():
            print(f"error: {args.models / folder} is missing (python -m evaluation trains it)", file=sys.stderr)
            return 2
    budget = replace(FULL, trials=args.trials, max_ticks=args.max_ticks)
    trials = floor_trials(args.models.resolve(), budget, args.methods, args.sonars)
    started = time.monotonic()
    progress = Progress(len(trials), "floors")
    results = run_trials(trials, workers=args.workers, progress=progress)
    progress.close()
    header = {"trials": args.trials, "max_ticks": args.max_ticks, "methods": args.methods, "sonars": args.sonars,
              "models": str(args.models), "seconds": round(time.monotonic() - started, 1)}  # fmt: skip
    summary = summarise(trials, results)
    outcomes = [[t.method, t.sonar, r.config, r.seed, r.success, r.ticks, stats.cause(r)]
                for t, r in zip(trials, results, strict=True)]  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "floors.json", stats.json_safe(
        {**header, "summary": summary, "columns": ["method", "sonar", "config", "seed", "success", "ticks", "cause"],
         "trials_run": outcomes}))  # fmt: skip
    text = markdown(summary, header)
    write_text_atomic(args.out / "floors.md", text + "\n")
    print(text)
    print(f"{len(trials)} trials in {header['seconds']} s -> {args.out / 'floors.md'}, {args.out / 'floors.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
