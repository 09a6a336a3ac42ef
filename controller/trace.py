"""The per-tick trace: what the controller saw, decided and sent, as JSONL, CSV or MCAP.

Cheap on the hot path: :meth:`Trace.record` appends one :class:`TraceRecord` (a named tuple) to a buffer;
formatting and writing happen in :meth:`Trace.flush`, which the loop calls between ticks once
``flush_every`` records are waiting (:meth:`Trace.flush_if_due`), and which :meth:`Trace.record` itself
calls only when the buffer reaches ``max_buffered`` (the bound). :meth:`Trace.close` flushes and closes.

Deterministic: the content depends only on the inputs and the injected clock, except ``compute_ns``
(``perf_counter_ns``), which ``deterministic=True`` leaves out, so a replay on the simulated clock gives
byte-identical traces. Floats are written by ``repr`` (exact round trip); non-finite floats as the
strings ``"nan"``, ``"inf"``, ``"-inf"`` (the JSON stays strict). Every file starts with a header naming
the schema and its version (:data:`SCHEMA_VERSION`; the file format is set out above :func:`header_json`).
MCAP (``controller.trace_mcap``) carries the same tick records, plus the link's raw frames and the pose for
Foxglove.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import re
from pathlib import Path
from typing import IO, Any, Final, NamedTuple, TextIO

from controller.messages import Mode
from controller.trace_mcap import McapTraceWriter, read_mcap_trace

SCHEMA: Final = "pqlf-trace"
SCHEMA_VERSION: Final = 2
"""2: a header line names the schema and version (1: the same records, no header)."""


class TraceRecord(NamedTuple):
    """One tick as the controller saw, decided and sent it (a tuple: cheap to build on the hot path)."""

    tick: int
    t_ns: int
    left_cm: int | None
    front_cm: int | None
    right_cm: int | None
    north_m: float | None
    east_m: float | None
    heading_rad: float | None
    age_left: int | None
    age_front: int | None
    age_right: int | None
    age_position: int | None
    age_heading: int | None
    policy_class: int
    """The policy's answer before arbitration (-1: the policy was not asked)."""
    class_id: int
    mode: int
    """A :class:`~controller.messages.Mode` value (written by name)."""
    reason: str
    distance_m: float
    bearing_rad: float
    steering_deg: float
    speed_mps: float
    sent: bool
    compute_ns: int | None
    """``perf_counter_ns`` of the tick; None in a deterministic trace."""


FORMATS: Final = ("jsonl", "csv", "mcap")
"""Trace formats; a path's suffix picks one (``.csv``, ``.mcap``; anything else JSONL)."""


def format_of(path: str | os.PathLike[str]) -> str:
    """The trace format a file name asks for, by its suffix."""
    suffix = Path(path).suffix.lower().lstrip(".")
    return suffix if suffix in FORMATS else "jsonl"


FIELDS: Final = TraceRecord._fields
"""The CSV columns, in record order."""

_MODE_NAMES: Final = {int(mode): mode.name for mode in Mode}
_MODE_COLUMN: Final = FIELDS.index("mode")


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


# Every file starts with a header naming the schema and its version (SCHEMA_VERSION): the JSONL line
# ``{"schema": "pqlf-trace", "version": 2, "deterministic": false}``, or the CSV comment
# ``# pqlf-trace version 2`` before the column names. read_trace reads version 2 and headerless
# version-1 files (the same records) and refuses anything else with the file named.
#
# Then one JSONL line per tick (record_to_json):
#
#     {"tick": 3, "t_ns": 300000000,
#      "inputs": {"ranges_cm": [50, 12, 80], "position_ne_m": [1.0, 2.0], "heading_rad": 0.5,
#                 "ages": {"left": 0, "front": 0, "right": 0, "position": 0, "heading": 0}},
#      "decision": {"policy_class": 1, "class_id": 1, "mode": "AVOID", "reason": "FRONT",
#                   "distance_m": 4.2, "bearing_rad": -0.3},
#      "command": {"steering_deg": 90.0, "speed_mps": 0.2, "sent": true},
#      "timing": {"compute_ns": 41000}}


def header(deterministic: bool, link_authenticated: bool | None = None) -> dict[str, Any]:
    """The header every trace starts with (JSONL: its first line; MCAP: a metadata record);
    ``link_authenticated`` when the writer knows the link."""
    fields: dict[str, Any] = {"schema": SCHEMA, "version": SCHEMA_VERSION, "deterministic": deterministic}
    if link_authenticated is not None:
        fields["link_authenticated"] = link_authenticated
    return fields


def header_json(deterministic: bool, link_authenticated: bool | None = None) -> str:
    """The JSONL header line (with newline)."""
    return json.dumps(header(deterministic, link_authenticated)) + "\n"


def header_csv(link_authenticated: bool | None = None) -> str:
    """The CSV header's first line (a comment; the column names follow)."""
    note = "" if link_authenticated is None else f" link {'authenticated' if link_authenticated else 'UNAUTHENTICATED'}"
    return f"# {SCHEMA} version {SCHEMA_VERSION}{note}\n"


def record_to_json(r: TraceRecord, deterministic: bool) -> str:
    """One JSONL line (with newline) for ``r``."""
    c = TraceRecord._make(_clean(v) for v in r)
    record: dict[str, Any] = {
        "tick": c.tick,
        "t_ns": c.t_ns,
        "inputs": {
            "ranges_cm": [c.left_cm, c.front_cm, c.right_cm],
            "position_ne_m": None if c.north_m is None else [c.north_m, c.east_m],
            "heading_rad": c.heading_rad,
            "ages": {
                "left": c.age_left,
                "front": c.age_front,
                "right": c.age_right,
                "position": c.age_position,
                "heading": c.age_heading,
            },
        },
        "decision": {
            "policy_class": c.policy_class,
            "class_id": c.class_id,
            "mode": _MODE_NAMES.get(c.mode, c.mode),
            "reason": c.reason,
            "distance_m": c.distance_m,
            "bearing_rad": c.bearing_rad,
        },
        "command": {"steering_deg": c.steering_deg, "speed_mps": c.speed_mps, "sent": c.sent},
    }
    if not deterministic:
        record["timing"] = {"compute_ns": c.compute_ns}
    return json.dumps(record, allow_nan=False) + "\n"


class Trace:
    """A bounded-buffer trace writer; ``fmt`` is "jsonl", "csv" or "mcap" (default: by the file suffix).

    ``target`` is a path (opened for writing, truncated) or an open stream, text for JSONL and
    CSV, binary for MCAP (not closed by :meth:`close`). The header is written and flushed at once, so an
    unwritable target fails here, before any tick. Raises ``ValueError`` for bad sizes
    or format and ``OSError`` when the file cannot be opened or the header not written.
    Write errors later are counted in :attr:`errors` (the last one kept in
    :attr:`last_error`) and the records dropped: the trace never stops the loop; the
    caller reports the loss.
    """

    def __init__(
        self,
        target: str | os.PathLike[str] | TextIO | IO[bytes],
        *,
        fmt: str | None = None,
        deterministic: bool = False,
        flush_every: int = 100,
        max_buffered: int = 1000,
        link_authenticated: bool | None = None,
    ) -> None:
        if not 1 <= flush_every <= max_buffered:
            raise ValueError(f"need 1 <= flush_every <= max_buffered, got {flush_every}, {max_buffered}")
        fmt = fmt or (format_of(target) if isinstance(target, str | os.PathLike) else "jsonl")
        if fmt not in FORMATS:
            raise ValueError(f"trace format must be one of {', '.join(FORMATS)}, got {fmt!r}")
        self._stream: Any
        if isinstance(target, str | os.PathLike):
            path = Path(target)
            path.parent.mkdir(parents=True, exist_ok=True)
            mode = {"mode": "wb"} if fmt == "mcap" else {"mode": "w", "encoding": "utf-8", "newline": ""}
            self._stream = open(path, **mode)  # type: ignore[call-overload]  # noqa: SIM115 - closed in close()
            self._owns_stream = True
            self.path: Path | None = path
        else:
            self._stream, self._owns_stream, self.path = target, False, None
        self.fmt = fmt
        self.deterministic = deterministic
        self.link_authenticated = link_authenticated
        """Whether the traced controller's link was authenticated (in the header; None: not known)."""
        self.flush_every = flush_every
        self.max_buffered = max_buffered
        self._buffer: list[TraceRecord] = []
        self.records_written = 0
        self.errors = 0
        self.dropped = 0
        self.last_error: str | None = None
        self.closed = False
        self.mcap: McapTraceWriter | None = None
        """The MCAP writer (``fmt == "mcap"``): the bench adds its own channels through it."""
        self._frames: list[tuple[str, object]] | None = [] if fmt == "mcap" else None
        """Raw units seen since the last record (MCAP only): they belong to the next tick."""
        self._row_frames: list[tuple[tuple[str, object], ...]] = []
        self._write_header()

    def _write_header(self) -> None:
        try:
            if self.fmt == "mcap":
                self.mcap = McapTraceWriter(self._stream, header(self.deterministic, self.link_authenticated))
            else:
                self._stream.write(self._header())
                self._stream.flush()
        except OSError:
            if self._owns_stream:
                _close_quietly(self._stream)
            raise

    @property
    def wants_frames(self) -> bool:
        """Whether the trace keeps the link's raw frames (MCAP): then give it :meth:`record_frame`."""
        return self._frames is not None

    def record_frame(self, direction: str, raw: object) -> None:
        """A raw unit the link received ("rx") or sent ("tx"); it goes with the next :meth:`record`."""
        if self._frames is not None:
            self._frames.append((direction, raw))

    def record(self, row: TraceRecord) -> None:
        """Buffer one record; flushes only when the buffer is full."""
        buffer = self._buffer
        buffer.append(row)
        if self._frames is not None:
            self._row_frames.append(tuple(self._frames))
            self._frames.clear()
        if len(buffer) >= self.max_buffered:
            self.flush()

    def flush_if_due(self) -> None:
        """Flush when ``flush_every`` records are waiting (the loop calls this between ticks)."""
        if len(self._buffer) >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        """Format and write what is buffered; a write error is counted and the records dropped."""
        rows, self._buffer = self._buffer, []
        frames, self._row_frames = self._row_frames, []
        if self.closed or not rows:
            self.dropped += len(rows) if self.closed else 0
            return
        try:
            if self.mcap is not None:
                self._write_mcap(self.mcap, rows, frames)
            else:
                self._stream.write(self._format(rows))
                self._stream.flush()
        except (OSError, ValueError, TypeError) as error:  # ValueError: stream closed under us; TypeError: a value
            self.errors += 1
            self.dropped += len(rows)
            self.last_error = str(error)
            return
        self.records_written += len(rows)

    def _write_mcap(self, mcap: McapTraceWriter, rows: list[TraceRecord], frames: list[tuple[Any, ...]]) -> None:
        deterministic = self.deterministic
        for row, row_frames in zip(rows, frames, strict=True):
            pose = None if row.north_m is None or row.east_m is None or row.heading_rad is None else (
                row.north_m, row.east_m, row.heading_rad)  # fmt: skip
            mcap.write_tick(record_to_json(row, deterministic), row.tick, row.t_ns, pose, row_frames)
        mcap.flush()

    def _format(self, rows: list[TraceRecord]) -> str:
        if self.fmt == "jsonl":
            deterministic = self.deterministic
            return "".join(record_to_json(row, deterministic) for row in rows)
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        columns = len(FIELDS) - 1 if self.deterministic else len(FIELDS)
        for row in rows:
            values = [_clean(v) for v in row[:columns]]
            values[_MODE_COLUMN] = _MODE_NAMES.get(row.mode, row.mode)
            writer.writerow(["" if v is None else v for v in values])
        return out.getvalue()

    def _header(self) -> str:
        if self.fmt == "jsonl":
            return header_json(self.deterministic, self.link_authenticated)
        columns = FIELDS[:-1] if self.deterministic else FIELDS
        return header_csv(self.link_authenticated) + ",".join(columns) + "\n"

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self.closed:
            return
        self.flush()
        self.closed = True
        try:
            if self.mcap is not None:
                self.mcap.finish()
        except (OSError, ValueError) as error:
            self.errors += 1
            self.last_error = str(error)
        if self._owns_stream:
            try:
                self._stream.close()
            except OSError as error:
                self.errors += 1
                self.last_error = str(error)

    def __enter__(self) -> Trace:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _close_quietly(stream: IO[Any]) -> None:
    with contextlib.suppress(OSError):  # the error being raised already says the file is unusable
        stream.close()


# --- reading ----------------------------------------------------------------------------------


class TraceFile(NamedTuple):
    """A trace read back: its schema version (1 = a file without header), and the records."""

    version: int
    deterministic: bool
    records: list[TraceRecord]
    complete: bool = True
    """False for an MCAP trace a crash cut short (its records up to the last flush)."""


_FLOATS: Final = frozenset(
    ("north_m", "east_m", "heading_rad", "distance_m", "bearing_rad", "steering_deg", "speed_mps")
)
_INTS: Final = frozenset(FIELDS) - _FLOATS - {"mode", "reason", "sent"}
_CSV_HEADER: Final = re.compile(r"#\s*(\S+)\s+version\s+(\d+)(?:\s+link\s+\S+)?\s*$")


def read_trace(path: str | os.PathLike[str]) -> TraceFile:
    """Read a JSONL, CSV or MCAP trace (by suffix) of schema version 1 (no header) or 2.

    Raises ``ValueError`` naming the file for another schema, a newer version or a bad
    record, ``OSError`` when it cannot be read.
    """
    source = Path(path)
    try:
        if format_of(source) == "mcap":
            return _read_mcap(source)
        lines = source.read_text(encoding="utf-8").splitlines()
        if format_of(source) == "csv":
            return _read_csv(lines)
        return _read_jsonl(lines)
    except (ValueError, KeyError, TypeError) as error:
        raise ValueError(f"trace {source}: {error}") from error


def _check_version(schema: object, version: object) -> int:
    version = int(version) if isinstance(version, str) else version
    if schema != SCHEMA or not isinstance(version, int) or not 1 <= version <= SCHEMA_VERSION:
        raise ValueError(f"not a {SCHEMA} file of version 1..{SCHEMA_VERSION} (schema {schema!r}, version {version!r})")
    return version


def _read_jsonl(lines: list[str]) -> TraceFile:
    rows = [json.loads(line) for line in lines if line.strip()]
    version, deterministic = 1, bool(rows) and "timing" not in rows[0]
    if rows and "schema" in rows[0]:
        header = rows.pop(0)
        version = _check_version(header["schema"], header.get("version"))
        deterministic = bool(header.get("deterministic"))
    return TraceFile(version, deterministic, [_from_json(row) for row in rows])


def _read_mcap(source: Path) -> TraceFile:
    with open(source, "rb") as stream:
        trace = read_mcap_trace(stream)
    if trace.header is None:
        raise ValueError(f"no {SCHEMA} header (an MCAP file of another program?)")
    version = _check_version(trace.header.get("schema"), trace.header.get("version"))
    records = [_from_json(row) for row in trace.ticks]
    return TraceFile(version, bool(trace.header.get("deterministic")), records, trace.complete)


def _from_json(row: dict[str, Any]) -> TraceRecord:
    inputs, decision, command = row["inputs"], row["decision"], row["command"]
    ages, position = inputs["ages"], inputs["position_ne_m"] or (None, None)
    values = {
        "tick": row["tick"],
        "t_ns": row["t_ns"],
        "left_cm": inputs["ranges_cm"][0],
        "front_cm": inputs["ranges_cm"][1],
        "right_cm": inputs["ranges_cm"][2],
        "north_m": position[0],
        "east_m": position[1],
        "heading_rad": inputs["heading_rad"],
        **{f"age_{name}": ages[name] for name in ("left", "front", "right", "position", "heading")},
        **{name: decision[name] for name in ("policy_class", "class_id", "mode", "reason", "distance_m")},
        "bearing_rad": decision["bearing_rad"],
        **command,
        "compute_ns": row.get("timing", {}).get("compute_ns"),
    }
    return _typed(values)


def _read_csv(lines: list[str]) -> TraceFile:
    version = 1
    if lines and lines[0].startswith("#"):
        match = _CSV_HEADER.match(lines.pop(0))
        version = _check_version(*(match.groups() if match else (None, None)))
    reader = csv.DictReader(lines)
    columns = tuple(reader.fieldnames or ())
    if columns not in (FIELDS, FIELDS[:-1]):
        raise ValueError(f"unexpected columns {columns}")
    records = [_typed({k: (None if v == "" and k != "reason" else v) for k, v in row.items()}) for row in reader]
    return TraceFile(version, columns == FIELDS[:-1], records)


def _typed(values: dict[str, Any]) -> TraceRecord:
    """A record from parsed text: numbers from strings ("nan" included), the mode from its name."""
    for name, value in values.items():
        if value is None:
            continue
        if name in _INTS:
            values[name] = int(value)
        elif name in _FLOATS:
            values[name] = float(value)
    values["mode"] = int(Mode[values["mode"]]) if isinstance(values["mode"], str) else int(values["mode"])
    sent = values.get("sent")
    values["sent"] = sent if isinstance(sent, bool) else sent == "True"
    values.setdefault("compute_ns", None)
    return TraceRecord(**values)
