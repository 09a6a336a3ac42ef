"""``--trace run.mcap``: the JSONL trace's records and guarantees, in a file Foxglove and the mcap tools open."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from mcap.reader import make_reader

from controller.loop import Controller, ControllerConfig
from controller.messages import HeadingReading, PositionFix, Sonar, SonarReading
from controller.policies import TablePolicy
from controller.replay import MemoryLink
from controller.trace import Trace, read_trace, record_to_json

TICKS = 40


def run(path: Path, flush_every: int = 10, close: bool = True, sizes: list[int] | None = None) -> Trace:
    """A controller on a memory link: the front sonar blocked every 7th tick, a silent tick 12; ``sizes`` gets
    the file's size after each tick."""
    link = MemoryLink()
    trace = Trace(path, deterministic=True, flush_every=flush_every, max_buffered=100)
    controller = Controller(link, TablePolicy(), ControllerConfig(goal_ne=(4.0, 1.0)), trace)
    for k in range(TICKS):
        if k != 12:
            front = 12 if k % 7 == 0 else 90
            link.inject(*(SonarReading(s, cm) for s, cm in zip(Sonar, (80, front, 70), strict=True)))
            link.inject(PositionFix(0.05 * k, 0.01 * k), HeadingReading(math.radians(5.0)))
        controller.tick(k * 100_000_000)
        controller.housekeeping()
        if sizes is not None:
            sizes.append(path.stat().st_size)
    if close:
        controller.shutdown(TICKS * 100_000_000)
    return trace


def lines(path: Path) -> list[str]:
    return [record_to_json(r, True) for r in read_trace(path).records]


def test_mcap_and_jsonl_traces_of_one_run_hold_the_same_records(tmp_path: Path) -> None:
    run(tmp_path / "t.mcap")
    run(tmp_path / "t.jsonl")
    mcap = read_trace(tmp_path / "t.mcap")
    assert (mcap.version, mcap.deterministic, mcap.complete) == (2, True, True)
    assert lines(tmp_path / "t.mcap") == lines(tmp_path / "t.jsonl")
    assert len(mcap.records) == TICKS + 1 and mcap.records[-1].reason == "shutdown"


def test_log_times_are_the_ticks_and_the_file_is_byte_identical_run_to_run(tmp_path: Path) -> None:
    run(tmp_path / "a.mcap")
    run(tmp_path / "b.mcap")
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    with open(tmp_path / "a.mcap", "rb") as stream:
        ticks = [m for _, c, m in make_reader(stream).iter_messages(topics=["/pqlf/tick"])]
    assert [m.log_time for m in ticks] == [k * 100_000_000 for k in range(TICKS + 1)]


def test_a_crash_keeps_every_record_up_to_the_last_flush(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    sizes: list[int] = []
    trace = run(path, flush_every=10, close=False, sizes=sizes)  # 40 ticks: flushed after tick 9, 19, 29, 39
    assert sizes[29] == sizes[38] < sizes[39]  # nothing is written between flushes
    crashed = path.read_bytes()  # the file as a crash would leave it: no summary, no footer
    trace.close()
    (tmp_path / "cut.mcap").write_bytes(crashed)
    back = read_trace(tmp_path / "cut.mcap")
    assert not back.complete
    assert [record_to_json(r, True) for r in back.records] == lines(path)[:TICKS]
    (tmp_path / "torn.mcap").write_bytes(crashed[: (sizes[29] + sizes[39]) // 2])  # a crash inside the last chunk
    torn = read_trace(tmp_path / "torn.mcap")
    assert [record_to_json(r, True) for r in torn.records] == lines(path)[:30]


def test_a_file_that_is_not_an_mcap_trace_is_refused_with_its_name(tmp_path: Path) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("not mcap at all", encoding="utf-8")
    with pytest.raises(ValueError, match=r"notes\.mcap"):
        read_trace(bad)


def test_a_write_error_is_counted_and_the_loop_goes_on(tmp_path: Path) -> None:
    trace = run(tmp_path / "t.mcap", close=False)
    trace._stream.close()  # the disk went away under the trace
    trace.record(trace_row := read_trace(tmp_path / "t.mcap").records[0])
    trace.flush()
    assert trace.errors == 1 and trace.dropped >= 1 and trace_row.tick == 0
    trace.close()  # closing a broken trace never raises
