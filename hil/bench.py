"""The bench: runs trials (lockstep or real time), writes traces, recordings, plots and the JSON.

Trial i of a run uses scenario seed ``seed + i`` (so every trial is reproducible on
its own from (world, obstacles, seed)); fault injection draws from the same seed.
Every trial writes the controller trace (``<trace dir>/<scenario>.jsonl``, or ``.csv``, ``.mcap``); with a
recording path, each trial's CAN log goes to ``FILE`` (one trial) or
``FILE-<scenario>.blf`` (several).
"""

from __future__ import annotations

import os
import sys
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from controller.files import write_json_atomic
from controller.policies import Policy
from hil.fault_matrix import trial_escapes
from hil.metrics import aggregate, format_table
from hil.trial import DEFAULT_STEP_LIMIT, IDEAL_SONAR, TrialSpec
from hil.wire.faults import FaultConfig
from sim_stub.plant import PlantConfig

PRIVATE_PREFIX = "_"


@dataclass(frozen=True)
class BenchOptions:
    """A run of ``trials`` trials of one world; see ``python -m hil --help``."""

    world: str = "free"
    obstacles: int = 50
    trials: int = 5
    link: str = "can"
    seed: int = 0
    policy: str = "table"
    realtime: bool = False
    step_limit: int = DEFAULT_STEP_LIMIT
    faults: FaultConfig = field(default_factory=FaultConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    json_path: Path | None = None
    record_path: Path | None = None
    trace_dir: Path | None = None
    trace_format: str = "jsonl"
    """Each trial's trace: ``jsonl``, ``csv`` or ``mcap`` (``controller.trace.FORMATS``)."""
    plot_dir: Path | None = None
    progress: bool | None = None
    """None = a progress bar only when stderr is a terminal."""
    firmware: str = "python"
    model_dir: Path | None = None
    sonar: str = IDEAL_SONAR
    """The sonar simulated (``hil.trial.SONAR_MODELS``): the ideal sensor, or a MaxBotix model's floor."""
    secured: bool = False
    """Authenticated links (``python -m hil`` sets it unless ``--insecure``); see ``TrialSpec.secured``."""
    key_file: Path | None = None

    def spec(self, index: int) -> TrialSpec:
        seed = self.seed + index
        name = f"{self.world}{self.obstacles}-s{seed}"
        trace = None if self.trace_dir is None else self.trace_dir / f"{name}.{self.trace_format}"
        record = None
        if self.record_path is not None:
            path = self.record_path
            record = path if self.trials == 1 else path.with_name(f"{path.stem}-{name}{path.suffix}")
        faults = replace(self.faults, seed=seed)
        return TrialSpec(
            self.world, self.obstacles, seed, self.link, self.step_limit, faults, self.plant,
            trace, record, log_movers=self.plot_dir is not None, firmware=self.firmware, model_dir=self.model_dir,
            sonar=self.sonar, secured=self.secured, key_file=self.key_file,
        )  # fmt: skip


def unsupported_reason(link: str, firmware: str, realtime: bool) -> str:
    """Why the bench cannot authenticate this combination yet ("" when it can)."""
    if firmware not in ("python", "host"):
        return "the C step on QEMU does not take a key yet"
    if realtime and link != "can":
        return "the real-time robot process does not take a key yet"
    return ""


def secured_bench_supported(link: str, firmware: str, realtime: bool) -> bool:
    """Whether the bench can run this combination authenticated."""
    return not unsupported_reason(link, firmware, realtime)


def default_trace_dir(json_path: Path | None) -> Path:
    """``<json stem>.traces`` beside the JSON, else ``build/hil/traces``."""
    if json_path is None:
        return Path("build/hil/traces")
    return json_path.with_name(json_path.stem + ".traces")


def run_trial(spec: TrialSpec, policy: Policy, realtime: bool) -> dict[str, Any]:
    if realtime:
        from hil.realtime import run_realtime

        return run_realtime(spec, policy)
    from hil.lockstep import run_lockstep

    return run_lockstep(spec, policy)


def plot_trial(record: dict[str, Any], spec: TrialSpec, plot_dir: Path) -> str:
    from sim_stub.plot import plot_scenario

    outcome = "success" if record["success"] else ("collision" if record["collisions"]["total"] else "failed")
    title = f"{record['scenario']} over {record['link']}: {outcome}, {record['steps']} steps"
    movers = record.get("_movers")
    target = plot_dir / f"{record['scenario']}.png"
    tmp = plot_dir / f".{target.name}.tmp.png"  # drawn aside, then renamed: never half a PNG
    plot_scenario(
        spec.scenario(),
        tmp,
        trajectory=record.get("_trajectory"),
        mover_trajectory=movers,
        mover_positions=movers[-1] if movers is not None and len(movers) else None,
        title=title,
    )
    os.replace(tmp, target)
    return str(target)


def _progress(options: BenchOptions) -> Callable[[int], Any]:
    show = sys.stderr.isatty() if options.progress is None else options.progress
    if not show:
        return lambda n: range(n)
    from tqdm import tqdm  # type: ignore[import-untyped]

    return lambda n: tqdm(range(n), desc=f"hil {options.world}{options.obstacles} {options.link}", unit="trial")


def public(record: dict[str, Any]) -> dict[str, Any]:
    """The record without its in-memory extras (trajectories, command lists)."""
    return {key: value for key, value in record.items() if not key.startswith(PRIVATE_PREFIX)}


def run_bench(options: BenchOptions, policy: Policy) -> dict[str, Any]:
    """Run every trial; returns the report (also written to ``options.json_path``)."""
    trace_dir = options.trace_dir or default_trace_dir(options.json_path)
    options = replace(options, trace_dir=trace_dir)
    records: list[dict[str, Any]] = []
    compute = array("q")
    for index in _progress(options)(options.trials):
        spec = options.spec(index)
        record = run_trial(spec, policy, options.realtime)
        found = trial_escapes(record) if options.faults else None
        if found is not None:  # lockstep only: real time has no ground truth of the wire
            record["faults"]["escapes"] = found
        if options.plot_dir is not None:
            record["plot"] = plot_trial(record, spec, options.plot_dir)
        compute.extend(record.pop("_compute_ns", []))
        records.append(record)
    report = {
        "config": {
            "world": options.world,
            "obstacles": options.obstacles,
            "trials": options.trials,
            "link": options.link,
            "seed": options.seed,
            "policy": options.policy,
            "mode": "realtime" if options.realtime else "lockstep",
            "step_limit": options.step_limit,
            "faults": options.faults.to_dict(),
            "sonar": options.sonar,
        },
        "trials": [public(r) for r in records],
        "aggregate": aggregate([public(r) for r in records], compute),
    }
    if options.json_path is not None:
        write_json_atomic(options.json_path, report)
    report["_records"] = records
    return report


def table(report: dict[str, Any]) -> str:
    config = report["config"]
    title = (
        f"HIL {config['mode']}: {config['world']} {config['obstacles']}, {config['trials']} trial(s), "
        f"link {config['link']}, policy {config['policy']}, seed {config['seed']}"
    )
    lines = [format_table(report["trials"], report["aggregate"], title)]
    for trial in report["trials"]:
        found = trial.get("faults", {}).get("escapes")
        if found is not None and trial["faults"]["windows"]:
            lines.append(
                f"faults {trial['scenario']}: injected {trial['faults']['injected']}, ticks that acted on a rejected "
                f"or stale frame {found['ticks']} {found['by_kind'] or ''}".rstrip()
            )
    return "\n".join(lines)
