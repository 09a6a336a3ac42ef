"""``python -m hil.latency``: flags → :class:`~hil.latency.config.Options` → the run → JSON and Markdown."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from controller.cli_args import HelpFormatter, add_verbosity, setup_logging
from controller.files import write_json_atomic, write_text_atomic
from hil.latency.config import BACKENDS, DEFAULT_ARTIFACTS, DEFAULT_JSON, DEFAULT_LINKS, DEFAULT_WORK, NO_CODEC, Options
from hil.latency.measure import run_bench
from hil.latency.report import markdown

log = logging.getLogger(__name__)

# --- command line ---------------------------------------------------------------------------------


def parse_args(argv: Sequence[str] | None = None) -> Options:
    parser = argparse.ArgumentParser(
        prog="python -m hil.latency",
        description="Per-step latency of the controller (every policy backend × link codec), the bare "
        "onnxruntime call, the real 100 ms loop, and the firmware figures; JSON and a Markdown table.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--json", type=Path, default=DEFAULT_JSON, help=f"report file (default {DEFAULT_JSON})")
    parser.add_argument("--markdown", type=Path, help="Markdown table (default: the JSON path with .md)")
    parser.add_argument(
        "--artifacts",
        type=Path,
        default=DEFAULT_ARTIFACTS,
        help="export folder (model.onnx, fixed_point.json, C)",
    )
    parser.add_argument("--model", type=Path, help="float model folder or model.json (default: found in ARTIFACTS)")
    parser.add_argument("--work", type=Path, default=DEFAULT_WORK, help="scratch folder for the .so and callgrind")
    parser.add_argument("--steps", type=int, default=10_000, help="timed steps per backend × link (default 10000)")
    parser.add_argument("--warmup", type=int, default=1_000, help="untimed steps per cell first (default 1000)")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds the steps are split into")
    parser.add_argument("--ticks", type=int, default=600, help="ticks of the real loop (default 600)")
    parser.add_argument("--period-ms", type=float, default=100.0, help="loop period (default 100 ms)")
    parser.add_argument("--no-loop", action="store_true", help="skip the real-time loop")
    parser.add_argument(
        "--no-c-step", action="store_true", help="skip the C step's rows (C harness, ctypes, C-core controller)"
    )
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="run the loop (only the loop) under SCHED_FIFO, as a deployed controller would; needs root "
        "or CAP_SYS_NICE, falls back to the default scheduler and says so",
    )
    parser.add_argument("--callgrind-k", type=int, default=2_000, help="inferences in the callgrind driver")
    parser.add_argument("--backends", default=",".join(BACKENDS), help=f"comma list from {','.join(BACKENDS)}")
    parser.add_argument(
        "--links",
        default=",".join(DEFAULT_LINKS),
        help=f"comma list from {','.join(DEFAULT_LINKS)} ({NO_CODEC}: no codec, a diagnostic baseline)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the input stream")
    parser.add_argument("--profile", metavar="BACKEND:LINK", help="also cProfile that cell (e.g. fixed:can)")
    parser.add_argument(
        "--check",
        action="store_true",
        help="exit 1 when a measured target is missed (a target not measured here is named, never a failure)",
    )
    add_verbosity(parser)
    args = parser.parse_args(argv)
    setup_logging(args.verbosity)
    backends = tuple(b for b in args.backends.split(",") if b)
    links = tuple(ln for ln in args.links.split(",") if ln)
    for chosen, allowed, what in ((backends, BACKENDS, "backend"), (links, DEFAULT_LINKS, "link")):
        unknown = [c for c in chosen if c not in allowed]
        if unknown:
            parser.error(f"unknown {what} {unknown}; choose from {', '.join(allowed)}")
    if args.steps < 1 or args.warmup < 0 or args.ticks < 2 or args.period_ms <= 0 or args.callgrind_k < 1:
        parser.error("need --steps ≥ 1, --warmup ≥ 0, --ticks ≥ 2, --period-ms > 0, --callgrind-k ≥ 1")
    return Options(
        artifacts=args.artifacts,
        model=args.model,
        work=args.work,
        json_path=args.json,
        markdown_path=args.markdown,
        steps=args.steps,
        warmup=args.warmup,
        rounds=args.rounds,
        ticks=args.ticks,
        period_ms=args.period_ms,
        callgrind_k=args.callgrind_k,
        backends=backends,
        links=links,
        seed=args.seed,
        profile=args.profile,
        loop=not args.no_loop,
        c_step=not args.no_c_step,
        realtime=args.realtime,
        check=args.check,
    )


def missed_targets(result: dict[str, Any]) -> list[str]:
    """The targets measured and missed (``met`` False); ``met`` None (not measured) is not missed."""
    return [target["target"] for target in result.get("targets", []) if target["met"] is False]


def exit_status(result: dict[str, Any], check: bool) -> int:
    """1 when ``check`` and a target is missed (each named on stderr), else 0."""
    missed = missed_targets(result)
    for name in missed:
        log.warning("latency target missed: %s", name)
    return 1 if check and missed else 0


def main(argv: Sequence[str] | None = None) -> int:
    options = parse_args(argv)
    result = run_bench(options, log=log.info)
    write_json_atomic(options.json_path, result)
    table = markdown(result)
    md_path = options.markdown_path or options.json_path.with_suffix(".md")
    write_text_atomic(md_path, table)
    print(table)
    if "profile" in result:
        print(result["profile"].get("text", result["profile"]))
    log.info("latency: wrote %s and %s", options.json_path, md_path)
    return exit_status(result, options.check)
