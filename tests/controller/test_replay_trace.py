"""``--link replay:FILE`` takes the controller's own ``--trace``: the replay sees what the run saw and
decides the same, tick by tick (before: every sensor "missing", STOP throughout, exit 0)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from controller.messages import HeadingReading, PositionFix, Reading, Sonar, SonarReading
from controller.replay import ReplayTick, open_replay, write_recording
from controller.trace import read_trace

TICKS = 30


def run_controller(tmp_path: Path, link: str, trace: Path) -> dict[str, Any]:
    stats = trace.with_suffix(".stats.json")
    argv = [sys.executable, "-m", "controller", "--link", link, "--goal", "5,1", "--policy", "table",
            "--ticks", str(TICKS), "--period-ms", "10", "--trace", str(trace), "--stats-json", str(stats)]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    return dict(json.loads(stats.read_text()))


def sensed(tick: int) -> tuple[Reading, ...]:
    """Front blocked on ticks 5-8, right blocked from tick 20; the robot creeps north-east."""
    ranges = (80, 10 if 5 <= tick < 9 else 90, 15 if tick >= 20 else 80)
    sonars = tuple(SonarReading(sonar, cm) for sonar, cm in zip(Sonar, ranges, strict=True))
    return (*sonars, PositionFix(0.02 * tick, 0.01 * tick), HeadingReading(math.radians(10.0)))


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    # tick 12 is silent: the trace shows ages of 1 there, and the replay must not invent a reading
    entries = [ReplayTick(tick, sensed(tick)) for tick in range(TICKS) if tick != 12]
    return write_recording(tmp_path / "input.jsonl", entries)


def decisions(path: Path) -> list[tuple[object, ...]]:
    return [
        (r.tick, r.left_cm, r.front_cm, r.right_cm, r.age_front, r.class_id, r.mode, r.reason, r.steering_deg)
        for r in read_trace(path).records
    ]


@pytest.mark.parametrize("suffix", [".jsonl", ".csv", ".mcap"])
def test_a_trace_replays_to_the_same_decisions(tmp_path: Path, recording: Path, suffix: str) -> None:
    first, second = tmp_path / f"first{suffix}", tmp_path / f"second{suffix}"
    live = run_controller(tmp_path, f"replay:{recording}", first)
    replayed = run_controller(tmp_path, f"replay:{first}", second)
    assert decisions(second)[:TICKS] == decisions(first)[:TICKS]
    assert replayed["decisions"] == live["decisions"]
    assert replayed["decisions"].get("AVOID", 0) > 0 and replayed["decisions"].get("GOAL", 0) > 0


def test_only_what_was_received_on_a_tick_is_replayed(tmp_path: Path, recording: Path) -> None:
    trace = tmp_path / "t.jsonl"
    run_controller(tmp_path, f"replay:{recording}", trace)
    link = open_replay(f"replay:{trace}")
    ticks = {entry.tick for entry in link._by_tick.values()}
    assert 12 not in ticks and {0, 11, 13} <= ticks
