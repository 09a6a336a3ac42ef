"""Lockstep: determinism, replay of a recorded .blf, and the same decisions over every link."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from controller.policies import TablePolicy
from controller.trace import read_trace
from hil.lockstep import run_lockstep
from hil.recording import read_log, recorded_commands, replay_can_log
from hil.trial import TrialSpec, controller_config
from hil.wire.ends import LINK_KINDS
from hil.wire.faults import FaultConfig

pytestmark = pytest.mark.usefixtures("no_leaks")


def _spec(tmp_path: Path, name: str, link: str = "can", record: bool = True) -> TrialSpec:
    return TrialSpec(
        "free",
        50,
        3,
        link,
        step_limit=400,
        trace_path=tmp_path / f"{name}.jsonl",
        record_path=tmp_path / f"{name}.blf" if record else None,
    )


def test_same_scenario_and_seed_give_identical_traces_and_can_logs(tmp_path: Path) -> None:
    first = run_lockstep(_spec(tmp_path, "a"), TablePolicy())
    second = run_lockstep(_spec(tmp_path, "b"), TablePolicy())
    trace_a, trace_b = (tmp_path / "a.jsonl").read_bytes(), (tmp_path / "b.jsonl").read_bytes()
    assert trace_a == trace_b
    assert len(read_trace(tmp_path / "a.jsonl").records) == first["loop"]["ticks"] + 1  # + the final STOP
    assert (tmp_path / "a.blf").read_bytes() == (tmp_path / "b.blf").read_bytes()
    assert first["_commands"] == second["_commands"]
    assert first["steps"] == second["steps"] and first["travelled_m"] == second["travelled_m"]


def test_a_recorded_blf_replayed_into_the_controller_reproduces_its_commands(tmp_path: Path) -> None:
    run = run_lockstep(_spec(tmp_path, "rec"), TablePolicy())
    messages = read_log(tmp_path / "rec.blf")
    recorded = recorded_commands(messages)
    assert len(recorded) == run["loop"]["ticks"] + 1
    config = controller_config(_spec(tmp_path, "rec").scenario())
    assert replay_can_log(tmp_path / "rec.blf", TablePolicy(), config) == recorded


def test_a_recording_with_every_fault_kind_replays_to_the_same_commands(tmp_path: Path) -> None:
    """Rejected, late, repeated and missing frames are in the log as they were on the wire."""
    spec = "drop=0.05,delay=0.05/2,corrupt=0.05,duplicate=0.05,stuck=0.01/4,burst=0.01/3,disconnect=0.005/5"
    trial = replace(_spec(tmp_path, "faulty"), faults=FaultConfig.parse(spec, 3))
    run = run_lockstep(trial, TablePolicy())
    assert run["controller"]["link_rejected"] and run["controller"]["stop_events"] > 0
    recorded = recorded_commands(read_log(tmp_path / "faulty.blf"))
    assert replay_can_log(tmp_path / "faulty.blf", TablePolicy(), controller_config(trial.scenario())) == recorded


def test_the_replay_notices_a_different_controller(tmp_path: Path) -> None:
    """A controller with another threshold decides otherwise: the replay is a real check."""
    run_lockstep(_spec(tmp_path, "rec"), TablePolicy())
    recorded = recorded_commands(read_log(tmp_path / "rec.blf"))
    config = controller_config(_spec(tmp_path, "rec").scenario())
    assert replay_can_log(tmp_path / "rec.blf", TablePolicy(threshold_cm=60.0), config) != recorded


def _wire(command: tuple[int, int, float, float]) -> tuple[int, int, float, float]:
    """A command at the wire's resolution (0.01°, 1 mm/s), which every link carries."""
    mode, class_id, steering, speed = command
    return mode, class_id, round(steering, 2), round(speed, 3)


def test_one_scenario_gives_the_same_decisions_over_every_link(tmp_path: Path) -> None:
    runs = {link: run_lockstep(_spec(tmp_path, link, link, record=False), TablePolicy()) for link in LINK_KINDS}
    reference = [_wire(c) for c in runs["can"]["_commands"]]
    assert len(reference) > 100
    for link in ("serial", "mavlink"):
        assert [_wire(c) for c in runs[link]["_commands"]] == reference, link
        assert runs[link]["steps"] == runs["can"]["steps"]
        assert runs[link]["controller"]["link_rejected"] == {}
    traces = {link: (tmp_path / f"{link}.jsonl").read_text().splitlines() for link in LINK_KINDS}
    assert len(traces["serial"]) == len(traces["can"]) == len(traces["mavlink"])
