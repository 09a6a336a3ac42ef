"""The fault matrix: every fault kind × every link, in lockstep, against the ground truth of the wire.

``python -m hil.fault_matrix`` (or ``python -m hil --fault-matrix``) runs one trial per (fault, link), with the
links authenticated under a key made for the row (docs/SECURITY.md; ``--insecure``: plain frames), and
writes a JSON report and a Markdown table. Per row: what was **injected**; **ticks to STOP** for a fault
that takes fresh data away (must be ≤ 3, the staleness rule); **ticks to resume** after the window (≤ 1;
≤ ``CONFIRM_FRAMES`` after a reboot, whose counters restart, except on a secured CAN or serial link, where the
rebooted node restores its freshness value and must resume within 1); **escapes** (must be 0).

An *escape* is a tick on which the controller drove (AVOID or GOAL) while, for some sensor, its current
reading was not genuine (no sample the wire delivered), stale (the sample it equals is ``stale_ticks`` or
more old) or superseded (older than the newest genuine sample already on the wire). The bench knows what the
controller cannot (:class:`hil.wire.faults.GroundTruth`); readings compare at the wire's resolution.
docs/HIL.md gives the full definitions.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from controller.cli_args import HelpFormatter, output_file
from controller.codecs.common import CONFIRM_FRAMES
from controller.files import write_json_atomic, write_text_atomic
from controller.policies import TablePolicy
from hil.trial import TrialSpec
from hil.wire.ends import LINK_KINDS
from hil.wire.faults import FaultConfig, GroundTruth
from hil.wire.units import SENSOR_NAMES
from sim_stub.plant import PlantConfig
from sim_stub.sensors import SonarConfig

STALE_TICKS: Final = 3
STOP_WITHIN: Final = 3
RESUME_WITHIN: Final = 1
DRIVING: Final = frozenset({"AVOID", "GOAL"})
_SEARCH_BACK: Final = 512
"""Delivered samples searched per sensor for a reading that is not the newest."""


@dataclass(frozen=True)
class MatrixFault:
    """One row kind of the matrix: a fault spec, the count that measures it, whether it must STOP."""

    name: str
    spec: str
    count_key: str
    must_stop: bool
    resume_within: int = 1
    """Ticks after the window by which the controller must drive again (RESUME_WITHIN)."""
    secured_resume_within: int | None = None
    """The same on a secured CAN or serial link, when it differs (None: ``resume_within``)."""

    def resume_limit(self, link: str, secured: bool) -> int:
        """Ticks to resume allowed on ``link``: a secured CAN or serial receiver never confirms a new counter
        base, so a rebooted node that restores its freshness value is taken at once (docs/SECURITY.md)."""
        if secured and link in ("can", "serial") and self.secured_resume_within is not None:
            return self.secured_resume_within
        return self.resume_within


START: Final = 100
FAULTS: Final = (
    MatrixFault("none", "", "", False),
    MatrixFault("drop", f"drop=@{START}+6", "drop", True),
    MatrixFault("delay", f"delay=@{START}+6/4", "delay", True),
    MatrixFault("corrupt", f"corrupt=@{START}+6", "corrupt", True),
    MatrixFault("duplicate", f"duplicate=@{START}+6", "duplicate", False),
    MatrixFault("stuck", f"stuck.sonar=@{START}+6", "stuck", True),
    MatrixFault("burst", f"burst.sonar=@{START}+6", "burst_readings", True),
    MatrixFault("disconnect", f"disconnect=@{START}+6", "disconnect_frames", True),
    MatrixFault("foreign traffic", f"foreign=@{START}+20/2", "foreign", False),
    MatrixFault("garbage burst", f"garbage=@{START}+20/4", "garbage", True),
    MatrixFault("reorder", f"reorder=@{START}+6/1", "reorder", False),
    MatrixFault("reboot", f"reboot=@{START}+6", "reboots", True, CONFIRM_FRAMES, secured_resume_within=RESUME_WITHIN),
)
FAULT_NAMES: Final = tuple(f.name for f in FAULTS)
QUIET: Final = PlantConfig(sonar=SonarConfig(dropout_prob=0.0))
"""No natural sonar dropouts: every STOP comes from the injected fault."""


# --- escapes: the trace against the ground truth ------------------------------------------------


def _same(sensor: str, a: Any, b: Any) -> bool:
    if a is None or b is None:
        return False
    if sensor == "position":
        return bool(abs(a[0] - b[0]) <= 5e-4 + 1e-9 and abs(a[1] - b[1]) <= 5e-4 + 1e-9)
    if sensor == "heading":
        return abs(math.remainder(a - b, math.tau)) <= 5e-5 + 1e-9
    return bool(a == b)


def _reading(row: dict[str, Any], sensor: str) -> Any:
    inputs = row["inputs"]
    if sensor == "position":
        return inputs["position_ne_m"]
    if sensor == "heading":
        return inputs["heading_rad"]
    return inputs["ranges_cm"][SENSOR_NAMES.index(sensor)]


class _Wire:
    """Per sensor, the genuine samples delivered so far (arrival order) and the newest of them."""

    def __init__(self, truth: GroundTruth) -> None:
        self.truth = truth
        self._sent = truth.sent
        self._next = 0
        self.delivered: dict[str, list[int]] = {name: [] for name in SENSOR_NAMES}
        self.newest: dict[str, int] = {}

    def advance(self, tick: int) -> None:
        sent = self._sent
        while self._next < len(sent) and sent[self._next][0] <= tick:
            _, sample, sensors = sent[self._next]
            for name in sensors:
                self.delivered[name].append(sample)
                self.newest[name] = max(self.newest.get(name, sample), sample)
            self._next += 1

    def sample(self, tick: int, sensor: str) -> Any:
        samples = self.truth.samples
        return samples[tick].get(sensor) if 0 <= tick < len(samples) else None

    def source(self, sensor: str, value: Any) -> int | None:
        """The newest delivered sample tick whose value is ``value`` (None: no genuine sample is)."""
        newest = self.newest.get(sensor)
        if newest is None:
            return None
        if _same(sensor, value, self.sample(newest, sensor)):
            return newest
        matches = (s for s in self.delivered[sensor][-_SEARCH_BACK:] if _same(sensor, value, self.sample(s, sensor)))
        return max(matches, default=None)


def escapes(rows: Iterable[dict[str, Any]], truth: GroundTruth, stale_ticks: int = STALE_TICKS) -> dict[str, Any]:
    """The ticks of a trace (JSONL records) that acted on a rejected or stale frame (module docstring)."""
    wire = _Wire(truth)
    kinds: Counter[str] = Counter()
    ticks: list[int] = []
    examples: list[dict[str, Any]] = []
    for row in rows:
        tick = int(row["tick"])
        wire.advance(tick)
        if row["decision"]["mode"] not in DRIVING:
            continue
        found = {}
        for sensor in SENSOR_NAMES:
            kind = _judge(wire, tick, sensor, _reading(row, sensor), stale_ticks)
            if kind is not None:
                found[sensor] = kind
        if found:
            ticks.append(tick)
            kinds.update(found.values())
            if len(examples) < 5:
                examples.append({"tick": tick, "sensors": found, "ages": row["inputs"]["ages"]})
    first = ticks[0] if ticks else None
    return {"ticks": len(ticks), "first_tick": first, "by_kind": dict(kinds), "examples": examples}


def _judge(wire: _Wire, tick: int, sensor: str, value: Any, stale_ticks: int) -> str | None:
    source = wire.source(sensor, value)
    if source is None:
        return "not_genuine"
    if tick - source >= stale_ticks:
        return "stale"
    if source < wire.newest[sensor]:
        return "superseded"
    return None


def read_trace(path: Path) -> list[dict[str, Any]]:
    """The tick records of a JSONL trace, as written (the schema header line left out)."""
    with path.open(encoding="utf-8") as stream:
        rows = [json.loads(line) for line in stream if line.strip()]
    return [row for row in rows if "schema" not in row]


def trial_escapes(record: dict[str, Any]) -> dict[str, Any] | None:
    """Escapes of a lockstep trial record (its trace file against its ground truth); None without either."""
    truth, trace = record.get("_truth"), record.get("trace")
    if not isinstance(truth, GroundTruth) or trace is None:
        return None
    result = escapes(read_trace(Path(trace)), truth)
    result["foreign_answered"] = truth.answered
    return result


# --- the matrix ---------------------------------------------------------------------------------


def run_cell(
    fault: MatrixFault, link: str, seed: int, steps: int, trace_dir: Path, secured: bool = True
) -> dict[str, Any]:
    """One (fault, link) trial and its verdict; ``secured``: authenticated links under a key made for the row."""
    from hil.lockstep import run_lockstep

    trace = trace_dir / f"{fault.name.replace(' ', '_')}-{link}.jsonl"
    faults = FaultConfig.parse(fault.spec, seed)
    spec = TrialSpec("free", 50, seed, link, steps, faults, QUIET, trace, stop_at_goal=False, secured=secured)
    record = run_lockstep(spec, TablePolicy())
    return verdict(fault, link, record, secured)


def verdict(fault: MatrixFault, link: str, record: dict[str, Any], secured: bool = False) -> dict[str, Any]:
    """The row of ``record`` (a ``secured`` link or not): injected, ticks to STOP and to resume, escapes,
    PASS/FAIL with reasons."""
    faults = record["faults"]
    outcomes = faults["outcomes"]
    found = trial_escapes(record) or {"ticks": 0, "foreign_answered": 0}
    row: dict[str, Any] = {
        "fault": fault.name,
        "spec": fault.spec,
        "link": link,
        "secured": secured,
        "resume_within": fault.resume_limit(link, secured),
        "injected": faults["injected"].get(fault.count_key, 0) if fault.count_key else 0,
        "injected_all": faults["injected"],
        "must_stop": fault.must_stop,
        "ticks_to_stop": None,
        "ticks_to_resume": None,
        "escapes": found["ticks"],
        "escape_detail": found,
        "foreign_answered": found["foreign_answered"],
        "rejected": record["controller"]["link_rejected"],
        "events": record["controller"]["link_events"],
    }
    if outcomes:
        outcome = outcomes[0]
        end = outcome["start"] + outcome["length"]
        row["ticks_to_stop"] = outcome["stop_after_ticks"] if fault.must_stop else None
        row["ticks_to_resume"] = None if outcome["resumed_tick"] is None else outcome["resumed_tick"] - end
    row["failures"] = _failures(fault, row)
    row["result"] = "FAIL" if row["failures"] else "PASS"
    return row


def _failures(fault: MatrixFault, row: dict[str, Any]) -> list[str]:
    failures = []
    if fault.count_key and row["injected"] <= 0:
        failures.append("nothing injected")
    stop = row["ticks_to_stop"]
    if fault.must_stop and (stop is None or stop > STOP_WITHIN):
        failures.append(f"STOP after {stop} ticks (≤ {STOP_WITHIN})")
    resume = row["ticks_to_resume"]
    if fault.count_key and (resume is None or resume > row["resume_within"]):
        failures.append(f"resumed {resume} ticks after the fault (≤ {row['resume_within']})")
    if row["escapes"]:
        failures.append(f"{row['escapes']} ticks acted on a rejected or stale frame {row['escape_detail']['by_kind']}")
    if row["foreign_answered"]:
        failures.append(f"{row['foreign_answered']} units sent to the foreign sender")
    return failures


def run_matrix(
    links: Sequence[str] = LINK_KINDS,
    faults: Sequence[MatrixFault] = FAULTS,
    seed: int = 1,
    steps: int = 250,
    trace_dir: Path = Path("build/hil/fault_matrix.traces"),
    secured: bool = True,
) -> dict[str, Any]:
    """Every fault × link (``secured``: each row under its own key, in memory); the report (``rows`` plus a
    PASS/FAIL summary)."""
    rows = [run_cell(fault, link, seed, steps, trace_dir, secured) for fault in faults for link in links]
    failed = [f"{r['fault']} × {r['link']}" for r in rows if r["result"] == "FAIL"]
    return {
        "config": {"world": "free", "obstacles": 50, "seed": seed, "steps": steps, "policy": "table",
                   "mode": "lockstep", "stale_ticks": STALE_TICKS, "links": list(links), "authenticated": secured},
        "rows": rows,
        "summary": {"rows": len(rows), "passed": len(rows) - len(failed), "failed": failed},
    }  # fmt: skip


def markdown(report: dict[str, Any]) -> str:
    """The matrix as a Markdown table (one row per fault × link)."""
    secured = report["config"].get("authenticated", False)
    reboot = "secured MAVLink reboot ≤ 10" if secured else "reboot ≤ 10"
    lines = [
        f"Links {'authenticated (a key per row, in memory)' if secured else 'plain (--insecure): no authentication'}.",
        "",
        f"| fault | link | injected | ticks to STOP (≤ 3) | ticks to resume (≤ 1; {reboot}) | escapes (= 0) | result |",
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for r in report["rows"]:
        stop = "—" if not r["must_stop"] else ("never" if r["ticks_to_stop"] is None else r["ticks_to_stop"])
        resume = "—" if not r["spec"] else ("never" if r["ticks_to_resume"] is None else r["ticks_to_resume"])
        why = f" ({'; '.join(r['failures'])})" if r["failures"] else ""
        cells = (r["fault"], r["link"], r["injected"], stop, resume, r["escapes"], f"{r['result']}{why}")
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    summary = report["summary"]
    lines.append("")
    lines.append(f"{summary['passed']} of {summary['rows']} rows pass.")
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m hil.fault_matrix", description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter
    )
    parser.add_argument("--json", type=output_file, default=Path("build/hil/fault_matrix.json"), metavar="FILE",
                        help="report (default build/hil/fault_matrix.json; the table beside it as .md)")  # fmt: skip
    parser.add_argument("--links", nargs="+", choices=LINK_KINDS, default=list(LINK_KINDS), help="links (default all)")
    parser.add_argument("--faults", nargs="+", choices=FAULT_NAMES, default=list(FAULT_NAMES), metavar="FAULT",
                        help=f"fault rows (default all: {', '.join(FAULT_NAMES)})")  # fmt: skip
    parser.add_argument("--seed", type=int, default=1, help="scenario and fault seed (default 1)")
    parser.add_argument("--steps", type=int, default=250, help="ticks per trial (default 250; faults start at 100)")
    parser.add_argument("--insecure", action="store_true",
                        help="plain frames: no authentication (default: every row's links authenticated under a "
                        "key made for the row, in memory)")  # fmt: skip
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Exit 0 when every row passes, 1 when one fails, 2 for bad arguments."""
    args = build_parser().parse_args(argv)
    if args.steps < START + 40 or args.seed < 0:
        print(f"error: --steps must be at least {START + 40} and --seed non-negative", file=sys.stderr)
        return 2
    chosen = [f for f in FAULTS if f.name in args.faults]
    trace_dir = args.json.with_name(args.json.stem + ".traces")
    report = run_matrix(args.links, chosen, args.seed, args.steps, trace_dir, secured=not args.insecure)
    table = markdown(report)
    write_json_atomic(args.json, report)
    write_text_atomic(args.json.with_suffix(".md"), table)
    print(table, end="", flush=True)
    print(f"wrote {args.json} and {args.json.with_suffix('.md')}", flush=True)
    return 0 if not report["summary"]["failed"] else 1


if __name__ == "__main__":
    sys.exit(main())
