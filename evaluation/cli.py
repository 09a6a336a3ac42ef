"""``python -m evaluation --trials 30 --out DIR``: every method on the nine configurations, beside the paper.

Steps: (1) train what is learned (the perceptron unless ``--models`` holds one, tabular Q-learning, PQLF and
the variants of the sensitivity table) in parallel jobs; (2) run every trial (:mod:`evaluation.trials`);
(3) write the tables (Markdown in ``report.md``, CSV beside it), the figures (``figures/``), ``trials.csv``,
``done_when.json`` and ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import time
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import cast

import numpy as np

from controller.cli_args import HelpFormatter
from controller.files import write_json_atomic, write_text_atomic
from controller.steering import NUM_CLASSES
from evaluation.executors import PROCESS, check_spec, open_executor
from evaluation.progress import Progress
from evaluation.report import stats, tables
from evaluation.report.claims import claim_lines, evidence_section, report
from evaluation.report.figures import write_figures
from evaluation.report.published import TABLE2_MOVING_COST, TABLE3_DETOUR_PCT, TABLE4_TIME_S, TABLE5_SUCCESS_PCT
from evaluation.report.stats import done_when
from evaluation.report.tables import METHODS, metric_table
from evaluation.report.targets import TargetSpec, assess, target_section
from evaluation.training_jobs import (
    CURVE_ALGOS,
    FULL,
    QUICK,
    REGULAR100,
    r100_folder,
    table12_defaults,
    train_models,
    training_jobs,
)
from evaluation.trials import (
    ABLATED,
    CLASS_METHODS,
    CONFIRM_METHODS,
    NETWORK_FOLDERS,
    SEED_RANGES,
    SENSITIVITY_PREFIX,
    UNSEEN,
    TrialResult,
    build_trials,
    fixed_point_model,
    prepare_fixed_point,
    results_csv,
    run_trials,
)


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True, check=True)
        return out.stdout.strip() + (" (working tree has uncommitted changes)" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def paper_tables(results: Sequence[TrialResult], out: Path, sensitivity: Sequence[str]) -> list[str]:
    """Tables 2–6, 11, 12 and the outcome breakdown: Markdown sections, CSVs written into ``out``."""
    sections = [tables.failure_table(results)]
    present = [m for m in METHODS if tables.select(results, m, tables.CONFIG_NAMES)]
    failed = stats.failures(results, present)
    write_text_atomic(out / "failures.csv", tables.rows_csv(failed))
    sections.append(stats.failure_section(failed, present))
    for name, metric, paper, fmt, note in (
        ("Table 2 — moving cost, grid (4-connected steps / Manhattan cells; the paper's)", "moving_cost_grid",
         TABLE2_MOVING_COST, ".2f", "Mean over successful trials; the robot's cell sequence on the scenario's "
         "0.2 m grid, a diagonal cell change counting two steps."),
        ("Table 2b — moving cost, continuous (travelled m / Manhattan m)", "moving_cost", TABLE2_MOVING_COST, ".2f",
         "Mean over successful trials. In continuous space travelled / Manhattan can fall below 1."),
        ("Table 3 — detour %, grid ((steps − A* steps) / A* steps; the paper's)", "detour_grid_pct",
         TABLE3_DETOUR_PCT, ".1f", "Mean over successful trials; 4-connected A* on the grid inflated by the robot "
         "radius, to the nearest cell touching the goal circle (a run ends on entering it)."),
        ("Table 3b — detour %, continuous (vs the shortest path to the goal circle)", "detour_pct",
         TABLE3_DETOUR_PCT, ".1f", "Mean over successful trials; the bench's function (`hil.trial.detour_pct`)."),
        ("Table 4 — computation time per step (s)", "mean_decide_s", TABLE4_TIME_S, ".2e",
         "Mean decision time per 100 ms tick, Python on this machine (the paper: MATLAB); for the class methods "
         "the controller's whole tick (poll, decide, send)."),
        ("Table 5 — success rate (%) per configuration", "success", None, ".1f",
         f"The paper reports success per map type only: {TABLE5_SUCCESS_PCT}."),
    ):  # fmt: skip
        table = metric_table(results, metric)
        write_text_atomic(out / f"{metric}.csv", tables.table_csv(table))
        sections.append(tables.markdown_table(name, table, paper, fmt, note))
    same_observations = [m for m in present if m in CLASS_METHODS]
    sections.append(
        stats.upper_bound_section(stats.upper_bound(results, present), stats.upper_bound(results, same_observations))
    )
    sections.append(stats.override_section(results, present))
    text6, rows6 = tables.table6(results)
    write_text_atomic(out / "table6.json", json.dumps(rows6, indent=1, default=float) + "\n")
    text11, rows11 = tables.table11(results)
    write_text_atomic(out / "table11.csv", tables.table_csv(rows11))
    sections += [text6, text11]
    rows12 = {}
    for algo in sensitivity:
        text12, rows12[algo] = tables.table12(results, REGULAR100, table12_defaults(algo), algo,
                                              SENSITIVITY_PREFIX[algo], "s0")  # fmt: skip
        sections.append(text12)
    if rows12:
        write_text_atomic(out / "table12.json", json.dumps(rows12, indent=1, default=float) + "\n")
    return sections


def recorded_agreement(results: Sequence[TrialResult]) -> dict[str, dict[str, float]]:
    """Per network method (as deployed and ablated, main trials): decisions taken by the fixed-point network,
    those on which the float network would have answered otherwise, and the agreement %."""
    out = {}
    for method in NETWORK_FOLDERS:
        rows = [r for r in results if r.variant == "" and r.method in (method, method + ABLATED)]
        decisions, differ = sum(r.decisions for r in rows), sum(r.float_disagreements for r in rows)
        if decisions:
            share = 100 * (1 - differ / decisions)
            out[method] = {"decisions": decisions, "disagreements": differ, "agreement_pct": share}
    return out


def agreement_section(models: Path, results: Sequence[TrialResult]) -> str:
    """Float vs fixed point (what ships) of every evaluated network: on ``python -m export``'s uniform sample,
    and on the decisions the fixed-point network took in this evaluation's main trials (as deployed and
    ablated)."""
    from controller.mlp import DenseReluNetwork
    from export.pipeline import sample_agreement

    lines = ["### Float ↔ fixed point agreement of the evaluated networks", "",
             "The trials run the fixed-point network (`fixed` backend). Uniform: the share of uniformly drawn "
             "integer states on which its class equals the float network's (seeded sample of `python -m export`). "
             "Recorded: every decision the fixed-point network took in the main trials, the float network asked "
             "the same observation (`evaluation.shadow`).", "",
             "| network | uniform states | uniform agreement % | max output error | recorded decisions | "
             "recorded agreement % |", "|---|---|---|---|---|---|"]  # fmt: skip
    recorded = recorded_agreement(results)
    for method, folder in NETWORK_FOLDERS.items():
        if (models / folder / "model.json").is_file():
            a = sample_agreement(DenseReluNetwork.load(models / folder), fixed_point_model(models / folder))
            rec = recorded.get(method, {"decisions": 0, "agreement_pct": math.nan})
            lines.append(f"| {method} | {a['n']} | {100 * a['float_fixed_agreement']:.3f} | "
                         f"{a['max_abs_output_diff']:.3g} | {rec['decisions']:.0f} | "
                         f"{rec['agreement_pct']:.4f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def deviation_section(results: Sequence[TrialResult], method: str) -> str:
    """Where ``method`` acted otherwise than the table: executed class per table class, over the main trials."""
    rows = [r for r in cast(list[TrialResult], tables.select(results, method, tables.CONFIG_NAMES)) if r.class_pairs]
    if not rows:
        return ""
    counts = np.sum([np.reshape(r.class_pairs, (NUM_CLASSES, NUM_CLASSES)) for r in rows], axis=0)
    head = "| table class | ticks | " + " | ".join(f"→ {c}" for c in range(NUM_CLASSES)) + " |"
    lines = [f"### Where {method} departs from the table", "",
             "Share of ticks (%) on which each class was executed, per class the table would have taken "
             "(row 0: nothing blocked — the controller steers to the goal whatever the policy says).", "",
             head, "|" + "---|" * (NUM_CLASSES + 2)]  # fmt: skip
    for t in range(1, NUM_CLASSES):
        total = int(counts[t].sum())
        cells = [f"{100 * v / total:.0f}" if total else "—" for v in counts[t]]
        lines.append(f"| {t} | {total} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m evaluation", description=__doc__.splitlines()[0], formatter_class=HelpFormatter
    )
    p.add_argument("--trials", type=int, help="seeded trials per configuration and method (default 30; quick 1)")
    p.add_argument("--out", type=Path, required=True, help="folder for the tables, CSVs, figures and report")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes")
    p.add_argument("--quick", action="store_true", help="few trials, small training budgets (a smoke run, < 2 min)")
    p.add_argument("--models", type=Path, help="use trained models from here instead of training them")
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset of methods")
    p.add_argument("--seed", type=int, default=0, help="training seed of the learned methods")
    p.add_argument(
        "--executor",
        type=check_spec,
        default=PROCESS,
        help="where trials run: 'process' (a pool of --workers), 'dask:local' (a LocalCluster on "
        "127.0.0.1 of --workers processes) or 'dask:tcp://HOST:PORT' (a running dask scheduler)",
    )
    p.add_argument("--no-sensitivity", action="store_true", help="skip Table 12 (its Regular100 trainings)")
    p.add_argument("--tuned-sensitivity", action="store_true",
                   help="Table 12 for the tuned PQLF too (six more Regular100 runs; not in make paper)")  # fmt: skip
    p.add_argument("--seed-range", choices=("evaluation", "development"), default="evaluation",
                   help="scenario seeds of the main trials: evaluation (0+, the report's) or development "
                        "(10000+, for tuning: make every choice there)")  # fmt: skip
    p.add_argument("--no-confirm", action="store_true", help="skip the confirmation run (seeds 20000+)")
    p.add_argument("--curve-seeds", type=int, help="training seeds of Fig. 5's mean ± SD (default 5; quick 2)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    started = time.perf_counter()
    out: Path = args.out
    budget = QUICK if args.quick else FULL
    budget = replace(budget, trials=args.trials or budget.trials, curve_seeds=args.curve_seeds or budget.curve_seeds)
    methods = [m for m in args.methods.split(",") if m]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise SystemExit(f"unknown methods {unknown}; choose from {', '.join(METHODS)}")
    models = args.models or out / "models"
    table12 = ("pqlf-paper", "pqlf") if args.tuned_sensitivity else ("pqlf-paper",)
    sensitivity = [] if args.no_sensitivity else [a for a in table12 if a in methods]
    if args.models is not None:  # Table 12 of the algorithms whose runs the folder holds
        sensitivity = [a for a in sensitivity if (r100_folder(models, "s0") / a / "model.json").is_file()]
    training = []
    if args.models is None:  # a --models folder is read, never written: its workers quantise in memory
        algos = [a for a in CURVE_ALGOS if a != "pqlf-paper" or any(m.startswith(a) for m in methods)]
        jobs = Progress(len(training_jobs(models, budget, args.seed, sensitivity, algos)), "training")
        training = train_models(models, budget, args.seed, args.workers, sensitivity, jobs.update, algos)
        jobs.close()
        prepare_fixed_point(models, sensitivity)
    trained = time.perf_counter()
    confirm = not args.no_confirm and args.seed_range == "evaluation"
    trials = build_trials(methods, models, budget, sensitivity, args.seed_range, confirm)
    progress = Progress(len(trials), "trials")
    with open_executor(args.executor, args.workers) as executor:
        results = run_trials(trials, executor, args.workers, progress=progress)
    progress.close()
    ran = time.perf_counter()
    write_text_atomic(out / "trials.csv", results_csv(results))
    sections = paper_tables(results, out, sensitivity)
    if confirm:
        sections.append(stats.confirmation_section(results, CONFIRM_METHODS, SEED_RANGES, budget.trials))
    checks = {**done_when(results), "fixed_float_recorded_agreement": recorded_agreement(results)}
    sections.insert(0, stats.claim_section(checks["claims"], "Does PQLF beat the ablations? (Table 11's claim)",
                                        "All main trials (nine configurations × evaluation seeds). Two-sided tests; "
                                        "path metrics over successful trials."))  # fmt: skip
    if tables.select(results, TargetSpec().method, tables.CONFIG_NAMES):
        checks["targets"] = assess(results, CLASS_METHODS)
        sections.insert(1, target_section(checks["targets"]))
    sections += [s for s in (evidence_section(models),) if s]
    sections.append(agreement_section(models, results))
    sections += [deviation_section(results, m) for m in ("pqlf", "pqlf-paper", "ql", "mlp") if m in methods]
    pngs = write_figures(results, models, out / "figures", UNSEEN)
    first = SEED_RANGES[args.seed_range]
    header = {"commit": git_commit(), "trials": budget.trials, "workers": args.workers,
              "seconds": time.perf_counter() - started, "train_seconds": trained - started,
              "trial_seconds": ran - trained,
              "seeds": f"{args.seed_range} {first}–{first + budget.trials - 1}"
                       + (f", confirmation {SEED_RANGES['confirmation']}+" if confirm else "")}  # fmt: skip
    write_text_atomic(out / "report.md", report(header, sections, checks))
    write_json_atomic(out / "done_when.json", stats.json_safe(checks))
    write_json_atomic(out / "summary.json", {**header, "budget": asdict(budget), "methods": methods,
                                             "training": training, "figures": pngs, "n_results": len(results),
                                             "time_note": "wall time; not part of any artefact hash"})  # fmt: skip
    for line in claim_lines(checks):
        print(line)
    print(f"evaluation: {len(results)} trials, {header['seconds']:.0f} s in all "
          f"(training {header['train_seconds']:.0f} s); report in {out}/report.md")  # fmt: skip
    return 0
