"""The trace: a named record, a versioned header, bounded buffering, write errors counted and kept,
and a reader for version 2 and headerless version-1 files."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import pytest

from controller.messages import Mode
from controller.trace import FIELDS, SCHEMA_VERSION, Trace, TraceRecord, read_trace


def row(tick: int, compute_ns: int | None = 123, heading: float = 0.1) -> TraceRecord:
    return TraceRecord(
        tick=tick,
        t_ns=tick * 10,
        left_cm=1,
        front_cm=2,
        right_cm=None,
        north_m=0.5,
        east_m=-0.5,
        heading_rad=heading,
        age_left=0,
        age_front=1,
        age_right=None,
        age_position=0,
        age_heading=0,
        policy_class=-1,
        class_id=0,
        mode=int(Mode.GOAL),
        reason="goal",
        distance_m=1.5,
        bearing_rad=0.2,
        steering_deg=5.0,
        speed_mps=0.2,
        sent=True,
        compute_ns=compute_ns,
    )


def test_the_record_is_named_and_its_fields_are_the_csv_columns():
    record = row(3)
    assert TraceRecord._fields == FIELDS and len(FIELDS) == 23
    assert (record.tick, record.mode, record.compute_ns) == (3, int(Mode.GOAL), 123)


def test_trace_buffers_and_flushes_in_bounded_batches():
    out = io.StringIO()
    trace = Trace(out, flush_every=3, max_buffered=5)
    assert json.loads(out.getvalue()) == {"schema": "pqlf-trace", "version": SCHEMA_VERSION, "deterministic": False}
    for k in range(2):
        trace.record(row(k))
    trace.flush_if_due()
    assert len(out.getvalue().splitlines()) == 1  # the header only
    trace.record(row(2))
    trace.flush_if_due()
    assert len(out.getvalue().splitlines()) == 1 + 3
    for k in range(3, 8):  # no flush_if_due: the bound flushes by itself
        trace.record(row(k))
    assert len(out.getvalue().splitlines()) == 1 + 8
    trace.close()
    assert trace.records_written == 8 and not out.closed  # a stream given is not ours to close
    assert json.loads(out.getvalue().splitlines()[1])["timing"] == {"compute_ns": 123}


def test_csv_trace_has_a_versioned_header(tmp_path):
    path = tmp_path / "t.csv"
    with Trace(path, deterministic=True) as trace:
        trace.record(row(0))
        trace.record(row(1, compute_ns=999))
    lines = path.read_text().splitlines()
    assert lines[0] == f"# pqlf-trace version {SCHEMA_VERSION}"
    assert lines[1].split(",") == list(FIELDS[:-1])
    assert lines[2].split(",")[FIELDS.index("mode")] == "GOAL"
    assert len(lines) == 4 and "999" not in path.read_text()


@pytest.mark.parametrize("suffix", [".jsonl", ".csv"])
@pytest.mark.parametrize("deterministic", [True, False])
def test_a_trace_reads_back_as_the_records_written(tmp_path, suffix, deterministic):
    path = tmp_path / f"t{suffix}"
    records = [row(0), row(1, compute_ns=7, heading=math.inf), row(2, heading=-math.inf)]
    with Trace(path, deterministic=deterministic) as trace:
        for record in records:
            trace.record(record)
    back = read_trace(path)
    assert back.version == SCHEMA_VERSION and back.deterministic is deterministic
    expected = [r._replace(compute_ns=None) for r in records] if deterministic else records
    assert back.records == expected


def test_nan_reads_back_as_nan(tmp_path):
    path = tmp_path / "t.jsonl"
    with Trace(path) as trace:
        trace.record(row(0)._replace(distance_m=math.nan))
    assert math.isnan(read_trace(path).records[0].distance_m)


@pytest.mark.parametrize("suffix", [".jsonl", ".csv"])
def test_a_version_1_file_without_header_reads_as_version_1(tmp_path, suffix):
    path = tmp_path / f"t{suffix}"
    with Trace(path, deterministic=True) as trace:
        trace.record(row(0, compute_ns=None))
    old = tmp_path / f"old{suffix}"
    old.write_text("".join(path.read_text().splitlines(keepends=True)[1:]))  # what version 1 wrote
    back = read_trace(old)
    assert back.version == 1 and back.deterministic and back.records == [row(0, compute_ns=None)]


@pytest.mark.parametrize(
    ("name", "header"),
    [
        ("future.jsonl", '{"schema": "pqlf-trace", "version": 3, "deterministic": true}\n'),
        ("other.jsonl", '{"schema": "something-else", "version": 2}\n'),
        ("future.csv", "# pqlf-trace version 3\n"),
        ("garbled.csv", "# not a header\n"),
    ],
)
def test_other_schemas_and_newer_versions_are_refused_with_the_file_named(tmp_path, name, header):
    path = tmp_path / name
    path.write_text(header)
    with pytest.raises(ValueError, match=name):
        read_trace(path)


class FailingAfter(io.StringIO):
    """A stream that takes ``ok`` writes, then fails like a full disk."""

    def __init__(self, ok: int) -> None:
        super().__init__()
        self.ok = ok

    def write(self, text: str) -> int:
        if self.ok <= 0:
            raise OSError(28, "No space left on device")
        self.ok -= 1
        return super().write(text)


def test_write_errors_later_are_counted_kept_and_not_raised():
    trace = Trace(FailingAfter(ok=1), flush_every=1, max_buffered=1)
    trace.record(row(0))
    trace.close()
    assert (trace.errors, trace.dropped, trace.records_written) == (1, 1, 0)
    assert trace.last_error is not None and "No space left" in trace.last_error


def test_an_unwritable_target_fails_at_open_not_later():
    with pytest.raises(OSError):
        Trace(FailingAfter(ok=0))
    if Path("/dev/full").exists():
        with pytest.raises(OSError):
            Trace("/dev/full")


@pytest.mark.parametrize(("flush_every", "max_buffered"), [(0, 5), (6, 5)])
def test_trace_rejects_bad_sizes(flush_every, max_buffered):
    with pytest.raises(ValueError):
        Trace(io.StringIO(), flush_every=flush_every, max_buffered=max_buffered)
