"""``python -m controller``: the controller in real time against a real link.

Runs the 100 ms loop on the monotonic clock, prints a one-line status each
second, and on SIGINT/SIGTERM (or after ``--ticks``) sends a final STOP,
flushes the trace and prints the loop statistics. Exit status 0 on a clean
stop, 1 when the link or the model cannot be opened or an output (the trace,
``--stats-json``) could not be written, 2 for bad arguments. Outputs are checked
for writability before the first tick; a trace that fails later still gets the
final STOP sent, and the run exits 1 naming the trace and what was lost.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any, Final

from controller import links
from controller.cli_args import HelpFormatter, add_verbosity, bounded_int, finite_float, output_file, setup_logging
from controller.errors import LinkError, ModelError
from controller.firmware import DEFAULT_LIBRARY, FIRMWARE_CHOICES, make_controller
from controller.link import Link
from controller.loop import Controller, ControllerConfig, LoopStats, MonotonicClock, run_loop
from controller.messages import RANGE_MAX_CM, Mode, SteeringCommand
from controller.policies import DEFAULT_MODEL_DIR, DEFAULT_POLICY, POLICY_NAMES, Policy, make_policy
from controller.replay import REPLAY_SCHEME, open_replay
from controller.sensor_state import DEFAULT_MAX_RANGE_CM
from controller.steering import DEFAULT_THRESHOLD_CM
from controller.trace import FORMATS, Trace

log = logging.getLogger("controller")  # the package's logger: -q/-v set its level

MAX_PERIOD_MS: Final = 60_000.0
"""Longest tick period accepted (a minute; the paper's is 100 ms)."""
MAX_STATUS_S: Final = 86_400.0
MAX_SPEED_MPS: Final = 100.0
MAX_RANGE_FIELD_CM: Final = RANGE_MAX_CM
"""The uint16 range field; 0xFFFF itself means "no measurement"."""

_EXAMPLE = "python -m controller --link can:virtual:bench --goal 5,3 --trace build/trace.jsonl"

_REPLAY_HELP = f"""\
and, handled by the controller itself:
  {REPLAY_SCHEME}FILE   replay a recorded input stream (controller.replay), one recorded tick per period"""


def _scheme_help() -> str:
    """The URL scheme as controller.links documents it (its docstring)."""
    return "link URLs (controller.links):\n\n" + links.LINK_URLS_HELP.strip() + "\n\n" + _REPLAY_HELP


def _pair(text: str) -> tuple[float, float]:
    values = _floats(text, 2)
    return values[0], values[1]


def _floats(text: str, count: int) -> tuple[float, ...]:
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected {count} comma-separated numbers, got {text!r}") from error
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected {count} finite comma-separated numbers, got {text!r}")
    return values


def _workspace(text: str) -> tuple[float, float, float, float]:
    n0, n1, e0, e1 = _floats(text, 4)
    return n0, n1, e0, e1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m controller",
        description=(
            "The pqlf navigation controller in real time. Every period it polls the link, checks the\n"
            "sensor data (missing / stale / implausible → STOP, counted), decides (seven-case table,\n"
            "float MLP, fixed-point reference or ONNX), steers to the goal when no sonar is blocked,\n"
            "and sends one steering command. SIGINT/SIGTERM: a final STOP, the trace flushed, the\n"
            "loop statistics printed."
        ),
        epilog=_scheme_help() + "\n\nexample:\n  " + _EXAMPLE,
        formatter_class=HelpFormatter,
    )
    add = parser.add_argument
    add("--link", required=True, metavar="URL", help="the link to the robot (URL scheme below)")
    add(
        "--key",
        type=Path,
        metavar="FILE",
        help="authenticate the link with this key file (pqlf keygen FILE; the same as key=FILE in the URL): "
        "only authentic, fresh frames are acted on (docs/SECURITY.md)",
    )
    add(
        "--goal",
        required=True,
        type=_pair,
        metavar="N,E",
        help="goal position, metres north,east (local frame)",
    )
    add(
        "--policy",
        choices=POLICY_NAMES,
        default=DEFAULT_POLICY,
        help=f"decision backend (default {DEFAULT_POLICY}: the fixed-point reference the firmware runs)",
    )
    add(
        "--firmware",
        choices=FIRMWARE_CHOICES,
        default="python",
        help="the step: python (this model) or host (the C step, export/c/src/pqlf_controller.c, run through "
        "ctypes; CAN or binary serial links, table or fixed policy; build it with `make sil-lib`) (default python)",
    )
    add(
        "--firmware-lib",
        type=Path,
        default=DEFAULT_LIBRARY,
        metavar="FILE",
        help=f"the C step's shared library for --firmware host (default {DEFAULT_LIBRARY})",
    )
    add(
        "--model",
        type=Path,
        default=DEFAULT_MODEL_DIR,
        metavar="DIR",
        help=f"artefacts folder or model file for mlp/fixed/onnx (default {DEFAULT_MODEL_DIR})",
    )
    add(
        "--trace",
        type=output_file,
        metavar="FILE",
        help="write a per-tick trace (.jsonl, .csv, or .mcap for Foxglove: with the raw frames and the pose)",
    )
    add("--trace-format", choices=FORMATS, help="trace format (default: by the file suffix)")
    add(
        "--deterministic-trace",
        action="store_true",
        help="leave compute times out of the trace (byte-identical traces for identical runs)",
    )
    add_verbosity(parser)
    add("--ticks", type=bounded_int(0), metavar="N", help="stop after N ticks (default: run until SIGINT/SIGTERM)")
    add(
        "--period-ms",
        type=finite_float(0.0, MAX_PERIOD_MS, low_open=True),
        default=100.0,
        metavar="MS",
        help=f"tick period, at most {MAX_PERIOD_MS:g} (default 100 ms)",
    )
    add(
        "--threshold-cm",
        type=finite_float(0.0, MAX_RANGE_FIELD_CM, low_open=True),
        metavar="CM",
        default=DEFAULT_THRESHOLD_CM,
        help=f"a sonar strictly below this is blocked (default {DEFAULT_THRESHOLD_CM:g})",
    )
    add(
        "--arrival-radius-m",
        type=finite_float(0.0),
        metavar="M",
        default=0.25,
        help="E_th: arrived when closer (default 0.25)",
    )
    add(
        "--speed-mps",
        type=finite_float(0.0, MAX_SPEED_MPS),
        metavar="MPS",
        default=0.2,
        help="forward speed while driving (default 0.2)",
    )
    add(
        "--max-steer-step-deg",
        type=finite_float(0.0, 360.0),
        metavar="DEG",
        default=30.0,
        help="largest change of the goal steering per tick, 0 = unlimited (default 30)",
    )
    add(
        "--stale-ticks",
        type=bounded_int(1, 1_000_000),
        metavar="N",
        default=3,
        help="a reading this many ticks old is stale (default 3)",
    )
    add(
        "--max-range-cm",
        type=bounded_int(1, MAX_RANGE_FIELD_CM - 1),
        metavar="CM",
        default=DEFAULT_MAX_RANGE_CM,
        help=f"largest plausible sonar range; 0xFFFF is always invalid (default {DEFAULT_MAX_RANGE_CM})",
    )
    add(
        "--sonar-floor-cm",
        type=bounded_int(0, MAX_RANGE_FIELD_CM - 2),
        metavar="CM",
        help="the sonars' floor: a range at or below it means 'this near or nearer' and counts as 0 cm (blocked); "
        "0 = an ideal sensor (default: the link's: the MaxBotix model's on serial:maxbotix, xl 20, lv 15, hrlv 30; "
        "0 on every other link)",
    )
    add(
        "--workspace",
        type=_workspace,
        default=(-1000.0, 1000.0, -1000.0, 1000.0),
        metavar="N0,N1,E0,E1",
        help="plausible positions, metres (default -1000,1000,-1000,1000)",
    )
    add(
        "--max-speed-mps",
        type=finite_float(0.0, MAX_SPEED_MPS, low_open=True),
        metavar="MPS",
        default=2.0,
        help="fastest plausible motion, bounds fix jumps (default 2)",
    )
    add(
        "--sonar-only",
        action="store_true",
        help="do not require position and heading (goal steering is then 0°, no arrival)",
    )
    add(
        "--status-s",
        type=finite_float(0.0, MAX_STATUS_S),
        default=1.0,
        metavar="S",
        help=f"status line every S seconds (at most {MAX_STATUS_S:g}), 0 = none (default 1)",
    )
    add("--stats-json", type=output_file, metavar="FILE", help="also write the loop statistics and counters as JSON")
    return parser


def open_link(url: str, key: Path | None = None) -> Link[Any]:
    """``replay:`` here; everything else through ``controller.links.open_link`` (secured with the key file
    ``key``). Raises :class:`LinkError`; warns in one line when the link is not authenticated."""
    if url.startswith(REPLAY_SCHEME):
        try:
            return open_replay(url)
        except (OSError, ValueError) as error:
            raise LinkError(f"cannot open {url}: {error}") from error
    try:
        link: Link[Any] = links.open_link(url, role="controller", **({} if key is None else {"key": key}))
    except ValueError as error:
        raise LinkError(f"bad link URL {url!r}: {error}") from error
    except OSError as error:
        raise LinkError(f"cannot read the key file: {error}") from error
    if link.key is None:
        log.warning(
            "the %s link is not authenticated: any node on it can steer the robot (--key FILE secures it; "
            "docs/SECURITY.md)",
            link.name,
        )
    return link


def config_from_args(args: argparse.Namespace) -> ControllerConfig:
    """The controller config the flags describe; raises ``ValueError``."""
    return ControllerConfig(
        goal_ne=args.goal,
        period_ns=round(args.period_ms * 1e6),
        stale_ticks=args.stale_ticks,
        threshold_cm=args.threshold_cm,
        arrival_radius_m=args.arrival_radius_m,
        forward_speed_mps=args.speed_mps,
        max_steering_step_deg=args.max_steer_step_deg or None,
        max_range_cm=args.max_range_cm,
        sonar_floor_cm=args.sonar_floor_cm,
        workspace_ne_m=args.workspace,
        max_speed_mps=args.max_speed_mps,
        require_position=not args.sonar_only,
        require_heading=not args.sonar_only,
    )


def status_line(controller: Controller, command: SteeringCommand) -> str:
    """One line: tick, mode, class, ranges, position, distance to the goal, ticks stopped so far and why,
    frames rejected.

    ``stopped`` counts ticks (a tick with three stale sonars is one); the reasons after it count
    ticks per reason, so they may add up to more.
    """
    state = controller.state
    ranges = "/".join("-" if r is None else str(r) for r in state.raw_ranges_cm())
    position = "-" if state.position is None else f"{state.position[0]:.2f},{state.position[1]:.2f}"
    distance = controller.last_distance_m
    stopped = controller.mode_ticks[Mode.STOP]
    reasons = " ".join(f"{k}={v}" for k, v in sorted(controller.failsafe_counts.items()) if ":" not in k)
    rejected = sum(controller.link.rejected.values())
    return (
        f"tick {command.tick} {command.mode.name:<7} class {command.class_id} "
        f"steer {command.steering_deg:+.0f}° "
        f"ranges {ranges} cm pos N,E {position} m, goal {'-' if distance != distance else f'{distance:.2f}'} m away "
        f"| stopped {stopped} ticks, rejected {rejected}{'' if controller.link.key else ' (UNAUTHENTICATED link)'}"
        f" | {reasons}".rstrip(" |")
    )


class _StopFlag:
    """Set by SIGINT/SIGTERM; the loop checks it between ticks."""

    def __init__(self) -> None:
        self.signal_name: str | None = None

    def __call__(self) -> bool:
        return self.signal_name is not None

    def handle(self, signum: int, frame: FrameType | None) -> None:
        self.signal_name = signal.Signals(signum).name


def _report(controller: Controller, stats: LoopStats, stopped_by: str, stop_sent: bool) -> dict[str, Any]:
    return {
        "stopped_by": stopped_by,
        "final_stop_sent": stop_sent,
        "loop": stats.to_dict(),
        "failsafe": dict(sorted(controller.failsafe_counts.items())),
        "decisions": dict(sorted(controller.decision_counts.items())),
        "link_rejected": dict(sorted(controller.link.rejected.items())),
        "link_authenticated": controller.link.key is not None,
        "last_error": controller.last_error,
    }


def run(args: argparse.Namespace) -> int:
    """Open everything, loop, shut down cleanly. Returns the exit status."""
    try:
        config = config_from_args(args)
        policy = make_policy(args.policy, args.model, threshold_cm=args.threshold_cm)
    except (ValueError, ModelError) as error:
        log.error("%s", error)
        return 1 if isinstance(error, ModelError) else 2
    try:
        link = open_link(args.link, args.key)
    except LinkError as error:
        log.error("%s", error)
        return 2 if isinstance(error.__cause__, ValueError) else 1  # a bad URL is a usage error
    try:
        trace = None
        if args.trace is not None:
            trace = Trace(
                args.trace,
                fmt=args.trace_format,
                deterministic=args.deterministic_trace,
                link_authenticated=link.key is not None,
            )
    except OSError as error:
        link.close()
        log.error("cannot write the trace %s: %s", args.trace, error.strerror or error)
        return 1
    try:
        controller = _controller(args, link, policy, config, trace)
    except ValueError as error:  # --firmware host: not this link or policy, or no library
        link.close()
        if trace is not None:
            trace.close()
        log.error("%s", error)
        return 2
    stop = _StopFlag()
    previous = {sig: signal.signal(sig, stop.handle) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        stats, stop_sent = _loop(controller, args, stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        link.close()
    stopped_by = stop.signal_name or "ticks"
    print(f"stopped by {stopped_by}; final STOP sent: {'yes' if stop_sent else 'NO'}", flush=True)
    print(stats.format(), flush=True)
    report = _report(controller, stats, stopped_by, stop_sent)
    print("failsafe: " + json.dumps(report["failsafe"]), flush=True)
    print("link rejected: " + json.dumps(report["link_rejected"]), flush=True)
    failures = [] if trace is None else _trace_failure(trace)
    if args.stats_json is not None:
        failures += _write_stats(args.stats_json, report)
    for failure in failures:
        log.error("%s", failure)
    return 1 if failures else 0


def _controller(
    args: argparse.Namespace, link: Link[Any], policy: Policy, config: ControllerConfig, trace: Trace | None
) -> Controller:
    """The Python step, or the C step of ``--firmware-lib`` when ``--firmware host``."""
    return make_controller(args.firmware, link, policy, config, trace, args.firmware_lib)


def _trace_failure(trace: Trace) -> list[str]:
    """The trace's write errors as one message (empty when every record was written)."""
    if not trace.errors and not trace.dropped:
        return []
    return [
        f"trace {trace.path}: {trace.errors} write error(s), {trace.dropped} of "
        f"{trace.dropped + trace.records_written} records lost ({trace.last_error})"
    ]


def _write_stats(path: Path, report: dict[str, Any]) -> list[str]:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(report, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    except OSError as error:
        return [f"cannot write --stats-json {path}: {error.strerror or error}"]
    return []


def _loop(controller: Controller, args: argparse.Namespace, stop: _StopFlag) -> tuple[LoopStats, bool]:
    clock = MonotonicClock()
    try:  # everything after the link opened sits inside: whatever fails, the final STOP goes out
        every = max(1, round(args.status_s * 1e9 / controller.config.period_ns)) if args.status_s > 0 else 0

        def status(ctrl: Controller, command: SteeringCommand) -> None:
            if every and command.tick % every == 0:
                print(status_line(ctrl, command), flush=True)

        stats = run_loop(controller, clock, max_ticks=args.ticks, should_stop=stop, after_tick=status)
    finally:
        stop_sent = controller.shutdown(clock.now_ns())
    return stats, stop_sent


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbosity)
    started = time.monotonic()
    code = run(args)
    if code == 0:
        log.info("ran %.2f s", time.monotonic() - started)
    return code
