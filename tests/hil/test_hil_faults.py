"""Fault injection on the bench: every kind is injected, counted, and met by STOP and recovery."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from controller.policies import TablePolicy
from hil.bench import BenchOptions, run_bench
from hil.lockstep import run_lockstep
from hil.trial import TrialSpec
from hil.wire.faults import FaultConfig, FaultRule
from sim_stub.plant import PlantConfig
from sim_stub.sensors import SonarConfig

pytestmark = pytest.mark.usefixtures("no_leaks")

QUIET = PlantConfig(sonar=SonarConfig(dropout_prob=0.0))
"""No natural sonar dropouts: every STOP comes from the injected fault."""

WINDOW_FAULTS = {
    "drop=@100+6": "drop",
    "delay=@100+6/4": "delay",
    "corrupt=@100+6": "corrupt",
    "stuck.sonar=@100+6": "stuck",
    "stuck.position=@100+6": "stuck",
    "burst.front=@100+6": "burst_readings",
    "burst.sonar=@100+6": "burst_readings",
    "burst.heading=@100+6": "burst_readings",
    "disconnect=@100+6": "disconnect_ticks",
}


def _run(spec: str, link: str = "can") -> dict:
    trial = TrialSpec("free", 50, 1, link, step_limit=700, faults=FaultConfig.parse(spec, 1), plant=QUIET)
    return run_lockstep(trial, TablePolicy())


@pytest.mark.parametrize("spec", list(WINDOW_FAULTS))
def test_each_fault_kind_stops_within_3_ticks_and_recovers(spec: str) -> None:
    record = _run(spec)
    faults = record["faults"]
    assert faults["injected"][WINDOW_FAULTS[spec]] > 0
    [outcome] = faults["outcomes"]
    assert outcome["stop_within_3"], outcome
    assert outcome["recovered"] and outcome["resumed_tick"] is not None, outcome
    assert record["controller"]["stop_events"] == 1 and record["controller"]["resumes"] >= 2
    assert record["success"], "the trial goes on to the goal after the fault"


def test_the_controller_counts_what_was_injected_on_the_wire() -> None:
    corrupt = _run("corrupt=@100+6")
    assert corrupt["controller"]["link_rejected"] == {"checksum": corrupt["faults"]["injected"]["corrupt"]}
    stuck = _run("stuck.sonar=@100+6")
    assert stuck["controller"]["link_rejected"] == {"alive_repeat": stuck["faults"]["injected"]["stuck"]}
    assert stuck["controller"]["failsafe"]["sonar_stale"] > 0
    burst = _run("burst.heading=@100+6")
    assert burst["controller"]["failsafe"]["heading_stale"] == 6 - 2
    cut = _run("disconnect=@100+6")
    assert cut["robot"]["watchdog_stops"] == 1  # the robot stopped its wheels itself, too


def test_duplicates_are_rejected_and_need_no_stop() -> None:
    """A verbatim copy is rejected (alive counter repeated); the original is fresh, so driving goes on."""
    record = _run("duplicate=@100+6")
    injected = record["faults"]["injected"]["duplicate"]
    assert injected == 18  # three sensor frames a tick, six ticks
    assert record["controller"]["link_rejected"] == {"alive_repeat": injected}
    assert record["controller"]["stop_events"] == 0 and record["success"]


@pytest.mark.slow
@pytest.mark.parametrize("link", ["serial", "mavlink"])
def test_faults_over_the_other_links_stop_and_recover(link: str) -> None:
    for spec in ("drop=@100+6", "corrupt=@100+6", "burst.sonar=@100+6", "stuck.sonar=@100+6", "disconnect=@100+6"):
        [outcome] = _run(spec, link)["faults"]["outcomes"]
        assert outcome["stop_within_3"] and outcome["recovered"], (spec, outcome)


def test_random_faults_of_every_kind_never_crash_and_are_reported(tmp_path: Path) -> None:
    spec = "drop=0.05,delay=0.05/2,corrupt=0.05,duplicate=0.05,stuck=0.01/4,burst=0.01/3,disconnect=0.005/5"
    options = BenchOptions(
        "free", 50, 2, "can", seed=4, faults=FaultConfig.parse(spec), plant=QUIET,
        json_path=tmp_path / "faults.json", progress=False,
    )  # fmt: skip
    run_bench(options, TablePolicy())
    report = json.loads((tmp_path / "faults.json").read_text())
    assert report["config"]["faults"]["rules"][0] == {"kind": "drop", "target": "all", "probability": 0.05}
    for trial in report["trials"]:
        injected = trial["faults"]["injected"]
        assert {"drop", "delay", "corrupt", "duplicate"} <= set(injected)
        assert trial["controller"]["last_error"] is None
        assert trial["controller"]["link_rejected"]["checksum"] == injected["corrupt"]
        assert trial["controller"]["failsafe"]  # the controller counted its stops
        for outcome in trial["faults"]["outcomes"]:
            assert outcome["recovered"], outcome


def test_the_same_seed_injects_the_same_faults() -> None:
    a, b = _run("drop=0.1,corrupt=0.1"), _run("drop=0.1,corrupt=0.1")
    assert a["faults"] == b["faults"] and a["_commands"] == b["_commands"]


@pytest.mark.parametrize(
    ("text", "rule"),
    [
        ("drop=0.05", FaultRule("drop", "all", 0.05)),
        ("delay=@10+4/2", FaultRule("delay", "all", 0.0, 10, 4, 2)),
        ("stuck=@3+2", FaultRule("stuck", "sonar", 0.0, 3, 2)),
        ("burst.front=0.01/7", FaultRule("burst", "front", 0.01, None, 7)),
        ("disconnect=@300+10", FaultRule("disconnect", "all", 0.0, 300, 10)),
    ],
)
def test_fault_specs_parse(text: str, rule: FaultRule) -> None:
    assert FaultConfig.parse(text).rules == (rule,)


@pytest.mark.parametrize("text", ["drop", "explode=0.1", "drop=2", "burst.wheel=0.1", "delay=@x+1", "drop=@5+0"])
def test_bad_fault_specs_raise_value_error(text: str) -> None:
    with pytest.raises(ValueError):
        FaultConfig.parse(text)
