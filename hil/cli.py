"""``python -m hil``: the controller drives the simulated robot over a link; a table and a JSON report.

Examples::

    python -m hil --world free --obstacles 50 --trials 3 --link can --json build/hil/demo.json
    python -m hil --world random --obstacles 100 --trials 5 --link serial --plot build/hil/plots
    python -m hil --link can --record build/hil/run.blf --faults "drop=0.05,stuck.sonar=@100+10"
    python -m hil --link mavlink --realtime --trials 1
    python -m hil --fault-matrix --json build/hil/fault_matrix.json

Exit status 0 when every trial ran and the share of successful trials is at least
``--min-success`` (default 0: any outcome), 1 below it or when a model or link cannot be
opened, 2 for bad arguments. ``--fault-matrix``: 0 when every row passes, 1 when
one fails (see ``python -m hil.fault_matrix --help``).
"""

from __future__ import annotations

import argparse
import logging
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from controller.cli_args import HelpFormatter, add_verbosity, finite_float, output_dir, output_file, setup_logging
from controller.errors import LinkError, ModelError
from controller.policies import DEFAULT_MODEL_DIR, POLICY_NAMES, make_policy
from controller.trace import FORMATS as TRACE_FORMATS
from hil import fault_matrix
from hil.bench import BenchOptions, run_bench, secured_bench_supported, table, unsupported_reason
from hil.firmware.step import BENCH_FIRMWARE
from hil.recording import check_record_path
from hil.trial import DEFAULT_STEP_LIMIT, IDEAL_SONAR, SONAR_MODELS
from hil.wire import faults as faults_module
from hil.wire.ends import LINK_KINDS
from hil.wire.faults import FaultConfig
from sim_stub.maps import OBSTACLE_COUNTS, MapType

log = logging.getLogger("hil")  # the package's logger: -q/-v set its level


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m hil",
        description=__doc__.split("\n\n")[0],
        epilog="fault spec:\n" + faults_module.FAULT_SPEC_HELP,
        formatter_class=HelpFormatter,
    )
    add = parser.add_argument
    add("--world", choices=[m.value for m in MapType], default="free", help="map type (default free)")
    add("--obstacles", type=int, default=50, metavar="N",
        help=f"obstacle elements, paper: {', '.join(map(str, OBSTACLE_COUNTS))} (default 50)")  # fmt: skip
    add("--trials", type=int, default=5, metavar="N", help="trials, scenario seeds SEED..SEED+N-1 (default 5)")
    add("--seed", type=int, default=0, metavar="N", help="first scenario seed; also seeds the faults (default 0)")
    add("--link", choices=LINK_KINDS, default="can",
        help="can: python-can virtual; serial: a pty pair; mavlink: UDP on 127.0.0.1 (default can)")  # fmt: skip
    add("--policy", choices=POLICY_NAMES, default="fixed",
        help="controller policy (default fixed: the fixed-point network the firmware runs)")  # fmt: skip
    add("--model", type=Path, default=DEFAULT_MODEL_DIR, metavar="DIR",
        help=f"artefacts folder for mlp/fixed/onnx (default {DEFAULT_MODEL_DIR})")  # fmt: skip
    add("--realtime", action="store_true",
        help="real time: the controller's own 100 ms loop on the monotonic clock, the plant in a thread "
        "(can) or a process (serial, mavlink); default lockstep on one simulated clock")  # fmt: skip
    add("--steps", type=int, default=DEFAULT_STEP_LIMIT, metavar="N",
        help=f"step limit per trial, ticks of 100 ms (default {DEFAULT_STEP_LIMIT})")  # fmt: skip
    add("--sonar", choices=SONAR_MODELS, default=IDEAL_SONAR,
        help="the sonar simulated: ideal (the plant's own, no floor) or a MaxBotix model's floor (xl 20, lv 15, "
        "hrlv 30 cm): the plant reads anything nearer as the floor, the controller takes the floor as blocked "
        "(default ideal)")  # fmt: skip
    add("--faults", default="", metavar="SPEC", help="fault injection, e.g. 'drop=0.05,burst.front=@200+5'")
    add("--json", type=output_file, metavar="FILE", help="write the report (one record per trial + aggregates)")
    add("--record", type=output_file, metavar="FILE", help="record the CAN traffic (.blf or .asc; --link can only)")
    add("--trace-dir", type=output_dir, metavar="DIR",
        help="controller traces, one per trial (default: <json stem>.traces/ or build/hil/traces/)")  # fmt: skip
    add("--trace-format", choices=TRACE_FORMATS, default="jsonl",
        help="the traces' format; mcap (for Foxglove) adds the raw frames, the pose and, in lockstep, the plant's "
        "pose and obstacles (default jsonl)")  # fmt: skip
    add("--plot", type=output_dir, metavar="DIR", help="draw each trial's map, obstacles and path as PNG")
    add("--firmware", choices=BENCH_FIRMWARE, default="python",
        help="the controller step: python (the model), host (the C step through ctypes; CAN or serial) or "
        "qemu-m4 / qemu-m0 (the C step on QEMU's Cortex-M4 mps2-an386 / Cortex-M0 microbit over its UART; "
        "CAN or serial; table or fixed); lockstep "
        "(default python)")  # fmt: skip
    add("--insecure", action="store_true",
        help="plain frames: no authentication (default: every link authenticated under a key made for the "
        "run, where the controller step supports it)")  # fmt: skip
    add("--key", type=Path, metavar="FILE",
        help="authenticate the links with this key file (pqlf keygen FILE) instead of a new key per trial")  # fmt: skip
    add("--min-success", type=finite_float(0.0, 1.0), default=0.0, metavar="FRACTION",
        help="exit 1 when fewer than this share of trials succeed, e.g. 1.0: all (default 0: any outcome)")  # fmt: skip
    add("--no-progress", action="store_true", help="no progress bar (there is one only on a terminal anyway)")
    add("--fault-matrix", action="store_true",
        help="instead of trials: every fault kind x link (can, serial, mavlink) in lockstep, a PASS/FAIL row each "
        "(ticks to STOP, to resume, escapes); --json is its report (default build/hil/fault_matrix.json), "
        "--seed its seed; every row authenticated under its own key unless --insecure")  # fmt: skip
    add_verbosity(parser)
    return parser


def options_from_args(args: argparse.Namespace) -> BenchOptions:
    """Raises ``ValueError`` for inconsistent arguments."""
    if args.trials < 1 or args.obstacles < 0 or args.steps < 1 or args.seed < 0:
        raise ValueError("--trials and --steps must be positive, --obstacles and --seed non-negative")
    if args.firmware != "python" and (args.realtime or args.link not in ("can", "serial")):
        raise ValueError("--firmware host runs the C step in lockstep over --link can or serial")
    if args.firmware in ("qemu-m4", "qemu-m0") and args.policy not in ("table", "fixed"):
        raise ValueError(f"--firmware {args.firmware} runs the table or the fixed policy over --link can or serial")
    if args.record is not None:
        check_record_path(args.record)
        if args.link != "can":
            raise ValueError("--record records CAN traffic: use it with --link can")
    if args.insecure and args.key is not None:
        raise ValueError("--key authenticates the links, --insecure does not: choose one")
    secured = not args.insecure and secured_bench_supported(args.link, args.firmware, args.realtime)
    if not args.insecure and not secured:
        if args.key is not None:
            raise ValueError(f"--key: {unsupported_reason(args.link, args.firmware, args.realtime)}")
        log.warning(
            "the %s link runs unauthenticated (%s): any node on it could steer the robot",
            args.link,
            unsupported_reason(args.link, args.firmware, args.realtime),
        )
    return BenchOptions(
        secured=secured, key_file=args.key,
        world=args.world, obstacles=args.obstacles, trials=args.trials, link=args.link, seed=args.seed,
        policy=args.policy, realtime=args.realtime, step_limit=args.steps,
        faults=FaultConfig.parse(args.faults, args.seed), json_path=args.json, record_path=args.record,
        trace_dir=args.trace_dir, trace_format=args.trace_format, plot_dir=args.plot,
        progress=False if args.no_progress else None, firmware=args.firmware, model_dir=args.model, sonar=args.sonar,
    )  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbosity)
    if args.fault_matrix:
        if args.key is not None:
            log.error("--fault-matrix makes a key for each row, in memory: --key is not for it")
            return 2
        json_args = ["--json", str(args.json)] if args.json else []
        return fault_matrix.main(["--seed", str(args.seed), *json_args, *(["--insecure"] if args.insecure else [])])
    try:
        options = options_from_args(args)
    except ValueError as error:
        log.error("%s", error)
        return 2
    try:
        policy = make_policy(args.policy, args.model)
        report = run_bench(options, policy)
    except ModelError as error:
        log.error("%s (`make export` builds the artefacts; --policy table needs none)", error)
        return 1
    except LinkError as error:
        log.error("%s", error)
        return 1
    except OSError as error:  # an output failed after the check (disk full, a folder removed)
        log.error("cannot write %s: %s", error.filename or "an output", error.strerror or error)
        return 1
    print(table(report), flush=True)
    for line in explain(report, options):
        print(line, flush=True)
    for trial in report["trials"]:
        recorded = f", CAN recording {trial['record']}" if trial.get("record") else ""
        log.info("%s: trace %s%s", trial["scenario"], trial["trace"], recorded)
    if args.json is not None:
        log.info("wrote %s", args.json)
    return success_status(report["aggregate"], args.min_success)


def explain(report: dict[str, Any], options: BenchOptions) -> list[str]:
    """What the table's ``stops`` column counts, and where its STOPs came from."""
    reasons: Counter[str] = Counter()
    for trial in report["trials"]:
        reasons.update({k: v for k, v in trial["controller"]["failsafe"].items() if ":" in k})
    if not reasons:
        return []
    top = ", ".join(f"{reason} {count}" for reason, count in reasons.most_common(4))
    lines = [f"stops: STOP events (the failsafe: a sensor missing, stale or implausible), by reason: {top}"]
    if not options.faults.rules:
        dropout = options.plant.sonar.dropout_prob
        lines.append(
            f"  no fault was injected: the plant's sonars drop a reading with probability {dropout:g} each "
            "(sim_stub SonarConfig.dropout_prob), sent as 0xFFFF 'no measurement'; the controller stops "
            "for that tick and resumes on the next good one"
        )
    return lines


def success_status(aggregate: dict[str, Any], min_success: float) -> int:
    """1 (and why, on stderr) when the trials' success rate is below ``min_success``, else 0."""
    rate = aggregate["success_rate"] or 0.0
    if rate >= min_success:
        return 0
    log.error(
        "%d/%d trials succeeded, below --min-success %g", aggregate["successes"], aggregate["trials"], min_success
    )
    return 1
