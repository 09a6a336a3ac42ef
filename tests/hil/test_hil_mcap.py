"""A bench trial's MCAP trace: what Foxglove and the ``mcap`` tools read, and the same run as its JSONL trace."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader

from controller.loop import Controller, ControllerConfig
from controller.policies import TablePolicy
from controller.replay import open_replay
from controller.trace import read_trace, record_to_json
from hil.lockstep import run_lockstep
from hil.trial import TrialSpec

pytestmark = pytest.mark.usefixtures("no_leaks")

STEPS = 150


def _trial(tmp_path: Path, name: str, suffix: str, link: str = "can") -> dict[str, Any]:
    spec = TrialSpec("regular", 50, 1, link, step_limit=STEPS, trace_path=tmp_path / f"{name}{suffix}")
    return run_lockstep(spec, TablePolicy())


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """One scenario run three times: as MCAP twice and as JSONL once."""
    folder = tmp_path_factory.mktemp("mcap")
    first = _trial(folder, "a", ".mcap")
    _trial(folder, "b", ".mcap")
    _trial(folder, "a", ".jsonl")
    return folder, first


def _messages(path: Path) -> list[tuple[Any, Any, Any]]:
    with open(path, "rb") as stream:
        return list(make_reader(stream).iter_messages())


def test_every_message_decodes_against_its_channels_schema(runs: tuple[Path, dict[str, Any]]) -> None:
    folder, trial = runs
    messages = _messages(folder / "a.mcap")
    topics: dict[str, int] = {}
    validators: dict[int, jsonschema.Draft202012Validator] = {}
    for schema, channel, message in messages:
        assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
        if schema.id not in validators:
            body = json.loads(schema.data)
            jsonschema.Draft202012Validator.check_schema(body)
            validators[schema.id] = jsonschema.Draft202012Validator(body)
        validators[schema.id].validate(json.loads(message.data))
        topics[channel.topic] = topics.get(channel.topic, 0) + 1
    schemas = {channel.topic: schema.name for schema, channel, _ in messages}
    assert schemas["/pqlf/pose"] == schemas["/plant/pose"] == "foxglove.PoseInFrame"
    assert schemas["/plant/obstacles"] == schemas["/pqlf/path"] == "foxglove.SceneUpdate"
    assert topics["/pqlf/tick"] == trial["loop"]["ticks"] + 1  # + the final STOP
    assert topics["/plant/pose"] == trial["steps"] + 1  # the start, then after every tick
    assert topics["/pqlf/frames"] > 3 * topics["/pqlf/tick"]  # three sonars, a position and a heading come in


def test_the_map_and_the_raw_can_frames_are_in_the_file(runs: tuple[Path, dict[str, Any]]) -> None:
    folder, _ = runs
    messages = [(channel.topic, json.loads(message.data)) for _, channel, message in _messages(folder / "a.mcap")]
    first_map = next(data for topic, data in messages if topic == "/plant/obstacles")
    map_entity = first_map["entities"][0]
    assert map_entity["id"] == "map" and len(map_entity["cubes"]) > 4  # four walls and the boxes
    frames = [data for topic, data in messages if topic == "/pqlf/frames"]
    assert {frame["direction"] for frame in frames} == {"rx", "tx"}
    assert all(frame["kind"] == "can" and len(bytes.fromhex(frame["data"])) == 8 for frame in frames)


def test_the_mcap_trace_holds_the_jsonl_traces_records(runs: tuple[Path, dict[str, Any]]) -> None:
    folder, _ = runs
    mcap, jsonl = read_trace(folder / "a.mcap"), read_trace(folder / "a.jsonl")
    assert (mcap.version, mcap.deterministic, mcap.complete) == (jsonl.version, jsonl.deterministic, True)
    assert len(mcap.records) == len(jsonl.records) == STEPS + 1
    assert [record_to_json(r, True) for r in mcap.records] == [record_to_json(r, True) for r in jsonl.records]
    tick_lines = [m.data.decode() + "\n" for _, c, m in _messages(folder / "a.mcap") if c.topic == "/pqlf/tick"]
    assert tick_lines == (folder / "a.jsonl").read_text().splitlines(keepends=True)[1:]  # after the header


def test_the_same_run_gives_a_byte_identical_mcap_file(runs: tuple[Path, dict[str, Any]]) -> None:
    folder, _ = runs
    assert (folder / "a.mcap").read_bytes() == (folder / "b.mcap").read_bytes()


def _replay_commands(path: Path, goal: tuple[float, float]) -> list[tuple[int, int, float, float]]:
    link = open_replay(f"replay:{path}")
    controller = Controller(link, TablePolicy(), ControllerConfig(goal_ne=goal))
    for k in range(STEPS + 1):
        controller.tick(k * 100_000_000)
    return [(int(c.mode), c.class_id, c.steering_deg, c.speed_mps) for c in link.commands]


def test_replay_from_mcap_gives_the_commands_of_replay_from_jsonl(runs: tuple[Path, dict[str, Any]]) -> None:
    folder, _ = runs
    north, east = TrialSpec("regular", 50, 1).scenario().goal
    goal = (float(north), float(east))
    from_mcap, from_jsonl = _replay_commands(folder / "a.mcap", goal), _replay_commands(folder / "a.jsonl", goal)
    assert from_mcap == from_jsonl
    assert {mode for mode, *_ in from_mcap} >= {1, 2}  # it drove and avoided, not STOP throughout
