"""Replay: one recorded input stream run twice gives byte-identical command frames and traces.
Also the recording format, the memory link, and the trace writer."""

from __future__ import annotations

import json
import math

import pytest

from controller.errors import FrameError, LinkError
from controller.loop import Controller, ControllerConfig, SimulatedClock, run_loop
from controller.messages import HeadingReading, Mode, PositionFix, Reading, Sonar, SonarReading
from controller.policies import TablePolicy
from controller.replay import (
    MemoryLink,
    RecordingLink,
    ReplayLink,
    ReplayTick,
    command_frame,
    open_replay,
    read_recording,
    write_recording,
)
from controller.trace import Trace

GOAL = (4.0, 2.0)


def scripted_stream(n_ticks=60):
    """A drive towards the goal with obstacles and faults: silence, 0xFFFF, NaN, a position jump."""
    entries = []
    north, east, heading = 0.0, 0.0, 0.3
    for tick in range(n_ticks):
        front = 12 if 15 <= tick < 20 else 90
        left = 0xFFFF if tick == 30 else (8 if 22 <= tick < 25 else 70)
        right = 60 + tick % 7
        batch: list[Reading] = [SonarReading(Sonar.LEFT, left), SonarReading(Sonar.FRONT, front)]
        if not 40 <= tick < 45:  # the right sonar goes silent
            batch.append(SonarReading(Sonar.RIGHT, right))
        north += 0.02 * math.cos(heading)
        east += 0.02 * math.sin(heading)
        batch.append(PositionFix(north + (30.0 if tick == 50 else 0.0), east))
        batch.append(HeadingReading(math.nan if tick == 35 else heading))
        heading += 0.01
        if tick not in (10, 11, 12, 13):  # a tick range with nothing at all
            entries.append(ReplayTick(tick, tuple(batch)))
    return entries


def replay_once(recording, trace_path, n_ticks):
    link = ReplayLink.from_file(recording)
    trace = Trace(trace_path, deterministic=True, flush_every=7, max_buffered=20)
    controller = Controller(link, TablePolicy(), ControllerConfig(goal_ne=GOAL), trace)
    clock = SimulatedClock(5_000)
    run_loop(controller, clock, max_ticks=n_ticks)
    controller.shutdown(clock.now_ns())
    return link, controller


def test_replay_twice_gives_identical_command_frames_and_traces(tmp_path):
    recording = write_recording(tmp_path / "input.jsonl", scripted_stream())
    link_a, controller_a = replay_once(recording, tmp_path / "a.jsonl", 64)
    link_b, controller_b = replay_once(recording, tmp_path / "b.jsonl", 64)
    assert link_a.frames_out == link_b.frames_out
    assert len(link_a.frames_out) == 65  # 64 ticks and the final STOP
    trace_a, trace_b = (tmp_path / "a.jsonl").read_bytes(), (tmp_path / "b.jsonl").read_bytes()
    assert trace_a == trace_b
    assert len(trace_a.splitlines()) == 1 + 65  # the header, then one record per command
    assert controller_a.failsafe_counts == controller_b.failsafe_counts
    # the stream really exercised the controller
    modes = {c.mode for c in link_a.commands}
    assert modes == {Mode.GOAL, Mode.AVOID, Mode.STOP}
    for reason in ("implausible_range", "implausible_heading", "implausible_position", "sonar_stale"):
        assert controller_a.failsafe_counts[reason] > 0, reason
    assert link_a.exhausted


def test_trace_lines_are_strict_json_with_the_promised_sections(tmp_path):
    recording = write_recording(tmp_path / "input.jsonl", scripted_stream(40))
    replay_once(recording, tmp_path / "t.jsonl", 40)
    header, *records = [json.loads(line) for line in (tmp_path / "t.jsonl").read_text().splitlines()]
    assert header["schema"] == "pqlf-trace" and header["version"] == 2
    assert [r["tick"] for r in records] == list(range(41))
    first = records[0]
    assert set(first) == {"tick", "t_ns", "inputs", "decision", "command"}  # deterministic: no timing
    assert set(first["inputs"]) == {"ranges_cm", "position_ne_m", "heading_rad", "ages"}
    assert first["t_ns"] == 5_000 and records[1]["t_ns"] == 5_000 + 100_000_000
    nan_tick = records[35]
    assert nan_tick["inputs"]["heading_rad"] == "nan"
    assert nan_tick["decision"]["mode"] == "STOP"


def test_replayed_commands_equal_the_live_run(tmp_path):
    """Record a live run through RecordingLink; its replay commands exactly what the live run did."""
    stream = {entry.tick: entry.readings for entry in scripted_stream(30)}
    live_inner = MemoryLink()
    live = RecordingLink(live_inner)
    controller = Controller(live, TablePolicy(), ControllerConfig(goal_ne=GOAL))
    for tick in range(30):
        live_inner.inject(*stream.get(tick, ()))
        controller.tick(tick * 100_000_000)
    recording = live.save(tmp_path / "live.jsonl")
    replay = ReplayLink.from_file(recording)
    controller_b = Controller(replay, TablePolicy(), ControllerConfig(goal_ne=GOAL))
    for tick in range(30):
        controller_b.tick(tick * 100_000_000)
    assert replay.frames_out == live_inner.frames_out
    assert live.sent == 30


def test_recording_round_trip_keeps_nan_and_frames(tmp_path):
    entries = [
        ReplayTick(0, (SonarReading(Sonar.RIGHT, 0xFFFF), PositionFix(math.inf, -2.5))),
        ReplayTick(3, (HeadingReading(math.nan),), (b"\x01\x02",)),
    ]
    back = read_recording(write_recording(tmp_path / "r.jsonl", entries))
    assert back[0] == entries[0]
    assert back[1].tick == 3 and back[1].frames == (b"\x01\x02",)
    assert math.isnan(back[1].readings[0].heading_rad)


def test_malformed_recording_names_the_line(tmp_path):
    path = tmp_path / "bad.jsonl"
    path.write_text('{"tick": 0, "readings": []}\n{"tick": 1, "readings": [{"type": "warp"}]}\n')
    with pytest.raises(ValueError, match=":2:"):
        read_recording(path)
    with pytest.raises(ValueError):
        open_replay(f"file:{path}")


def toy_decoder(frame: bytes) -> list[Reading]:
    """A minimal codec for the test: b'F' + 2-byte big-endian cm, else FrameError."""
    if len(frame) != 3:
        raise FrameError("dlc", f"{len(frame)} bytes")
    if frame[:1] != b"F":
        raise FrameError("garbage")
    return [SonarReading(Sonar.FRONT, int.from_bytes(frame[1:], "big"))]


def test_raw_frames_go_through_the_decoder_and_bad_ones_are_counted():
    link = ReplayLink(
        [ReplayTick(0, frames=(b"F\x00\x0c", b"X\x00\x0c", b"F\x00")), ReplayTick(1, frames=(b"F\x00\x50",))],
        frame_decoder=toy_decoder,
    )
    assert link.poll() == [SonarReading(Sonar.FRONT, 12)]
    assert link.rejected == {"garbage": 1, "dlc": 1}
    assert link.poll() == [SonarReading(Sonar.FRONT, 80)]
    assert link.poll() == []
    assert link.exhausted


def test_frames_without_a_decoder_are_rejected():
    link = ReplayLink([ReplayTick(0, frames=(b"\x00",))])
    assert link.poll() == []
    assert link.rejected["no_decoder"] == 1


def test_memory_link_queue_bound_and_command_frames():
    link = MemoryLink(max_queue=2)
    link.inject(SonarReading(Sonar.LEFT, 1))
    with pytest.raises(LinkError):
        link.inject(SonarReading(Sonar.LEFT, 2), SonarReading(Sonar.LEFT, 3))
    assert link.poll() == [SonarReading(Sonar.LEFT, 1)]
    controller = Controller(link, TablePolicy(), ControllerConfig(goal_ne=GOAL))
    command = controller.tick(0)
    assert link.take_commands() == [command]
    assert link.take_commands() == []
    assert link.frames_out == [command_frame(command)]
    assert json.loads(link.frames_out[0]) == {
        "tick": 0,
        "mode": "STOP",
        "class_id": 0,
        "steering_deg": 0.0,
        "speed_mps": 0.0,
    }
