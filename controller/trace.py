"""The per-tick trace: what the controller saw, decided and sent, as JSONL or CSV.

Cheap on the hot path: :meth:`Trace.record` appends one flat tuple to a
buffer; formatting and writing happen in :meth:`Trace.flush`, which the loop
calls between ticks once ``flush_every`` records are waiting
(:meth:`Trace.flush_if_due`), and which :meth:`Trace.record` itself calls only
when the buffer reaches ``max_buffered`` (the bound). :meth:`Trace.close`
flushes and closes.

Deterministic: the content depends only on the inputs and the injected clock,
except ``compute_ns`` (``perf_counter_ns``), which ``deterministic=True``
leaves out, so a replay on the simulated clock gives byte-identical traces.
Floats are written by ``repr`` (exact round trip); non-finite floats as the
strings ``"nan"``, ``"inf"``, ``"-inf"`` (the JSON stays strict).

One JSONL line per tick::

    {"tick": 3, "t_ns": 300000000,
     "inputs": {"ranges_cm": [50, 12, 80], "position_ne_m": [1.0, 2.0], "heading_rad": 0.5,
                "ages": {"left": 0, "front": 0, "right": 0, "position": 0, "heading": 0}},
     "decision": {"policy_class": 1, "class_id": 1, "mode": "AVOID", "reason": "FRONT",
                  "distance_m": 4.2, "bearing_rad": -0.3},
     "command": {"steering_deg": 90.0, "speed_mps": 0.2, "sent": true},
     "timing": {"compute_ns": 41000}}
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any, Final, TextIO

from controller.messages import Mode

FIELDS: Final = (
    "tick",
    "t_ns",
    "left_cm",
    "front_cm",
    "right_cm",
    "north_m",
    "east_m",
    "heading_rad",
    "age_left",
    "age_front",
    "age_right",
    "age_position",
    "age_heading",
    "policy_class",
    "class_id",
    "mode",
    "reason",
    "distance_m",
    "bearing_rad",
    "steering_deg",
    "speed_mps",
    "sent",
    "compute_ns",
)
"""The order of a record tuple, and the CSV columns."""

TraceRow = tuple[Any, ...]
"""One record: values in the order of :data:`FIELDS`."""

_MODE_NAMES: Final = {int(mode): mode.name for mode in Mode}


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def row_to_json(row: TraceRow, deterministic: bool) -> str:
    """One JSONL line (with newline) for ``row``."""
    c = [_clean(v) for v in row]
    record: dict[str, Any] = {
        "tick": c[0],
        "t_ns": c[1],
        "inputs": {
            "ranges_cm": [c[2], c[3], c[4]],
            "position_ne_m": None if c[5] is None else [c[5], c[6]],
            "heading_rad": c[7],
            "ages": {"left": c[8], "front": c[9], "right": c[10], "position": c[11], "heading": c[12]},
        },
        "decision": {
            "policy_class": c[13],
            "class_id": c[14],
            "mode": _MODE_NAMES.get(c[15], c[15]),
            "reason": c[16],
            "distance_m": c[17],
            "bearing_rad": c[18],
        },
        "command": {"steering_deg": c[19], "speed_mps": c[20], "sent": c[21]},
    }
    if not deterministic:
        record["timing"] = {"compute_ns": c[22]}
    return json.dumps(record, allow_nan=False) + "\n"


class Trace:
    """A bounded-buffer trace writer; ``fmt`` is "jsonl" or "csv" (default: by the file suffix).

    ``target`` is a path (opened for writing, truncated) or an open text stream
    (not closed by :meth:`close`). Raises ``ValueError`` for bad sizes or format
    and ``OSError`` when the file cannot be opened. Write errors later are
    counted in :attr:`errors` and the records dropped: the trace never stops the loop.
    """

    def __init__(
        self,
        target: str | os.PathLike[str] | TextIO,
        *,
        fmt: str | None = None,
        deterministic: bool = False,
        flush_every: int = 100,
        max_buffered: int = 1000,
    ) -> None:
        if not 1 <= flush_every <= max_buffered:
            raise ValueError(f"need 1 <= flush_every <= max_buffered, got {flush_every}, {max_buffered}")
        if isinstance(target, str | os.PathLike):
            path = Path(target)
            fmt = fmt or ("csv" if path.suffix.lower() == ".csv" else "jsonl")
            path.parent.mkdir(parents=True, exist_ok=True)
            self._stream: TextIO = open(path, "w", encoding="utf-8", newline="")  # noqa: SIM115 - closed in close()
            self._owns_stream = True
            self.path: Path | None = path
        else:
            self._stream, self._owns_stream, self.path = target, False, None
        fmt = fmt or "jsonl"
        if fmt not in ("jsonl", "csv"):
            raise ValueError(f"trace format must be 'jsonl' or 'csv', got {fmt!r}")
        self.fmt = fmt
        self.deterministic = deterministic
        self.flush_every = flush_every
        self.max_buffered = max_buffered
        self._buffer: list[TraceRow] = []
        self._header_written = False
        self.records_written = 0
        self.errors = 0
        self.dropped = 0
        self.closed = False

    def record(self, row: TraceRow) -> None:
        """Buffer one record; flushes only when the buffer is full."""
        buffer = self._buffer
        buffer.append(row)
        if len(buffer) >= self.max_buffered:
            self.flush()

    def flush_if_due(self) -> None:
        """Flush when ``flush_every`` records are waiting (the loop calls this between ticks)."""
        if len(self._buffer) >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        """Format and write what is buffered; a write error is counted and the records dropped."""
        rows, self._buffer = self._buffer, []
        if self.closed or not rows:
            self.dropped += len(rows) if self.closed else 0
            return
        try:
            text = self._format(rows)
            self._stream.write(text)
            self._stream.flush()
        except (OSError, ValueError, TypeError):  # ValueError: stream closed under us; TypeError: a bad value
            self.errors += 1
            self.dropped += len(rows)
            return
        self.records_written += len(rows)

    def _format(self, rows: list[TraceRow]) -> str:
        if self.fmt == "jsonl":
            deterministic = self.deterministic
            return "".join(row_to_json(row, deterministic) for row in rows)
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        columns = len(FIELDS) - 1 if self.deterministic else len(FIELDS)
        if not self._header_written:
            writer.writerow(FIELDS[:columns])
            self._header_written = True
        for row in rows:
            values = [_clean(v) for v in row[:columns]]
            values[15] = _MODE_NAMES.get(values[15], values[15])
            writer.writerow(["" if v is None else v for v in values])
        return out.getvalue()

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self.closed:
            return
        self.flush()
        self.closed = True
        if self._owns_stream:
            try:
                self._stream.close()
            except OSError:
                self.errors += 1

    def __enter__(self) -> Trace:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
