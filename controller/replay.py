"""Links without hardware: replaying a recording, in-memory queues, and recording a live link.

* :class:`ReplayLink` — a real :class:`~controller.link.Link` backend that feeds
  a recorded input stream tick by tick (the k-th poll gets what was recorded
  for tick k) and keeps every command frame it is sent.
* :class:`MemoryLink` — a real backend over in-memory queues (like python-can's
  ``virtual`` bus): the test writes readings or raw frames into it, the
  controller polls them, the commands come out the other side. Transport
  faults can be switched on.
* :class:`RecordingLink` — wraps any link and records what each poll delivered,
  in the format :class:`ReplayLink` reads (set out under "the recording format" below).

``replay:FILE`` (:func:`open_replay`) takes such a recording or a controller's own ``--trace`` (JSONL, CSV or
MCAP).
"""

from __future__ import annotations

import json
import os
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Final, NamedTuple

from controller.errors import FrameError, LinkError
from controller.link import ControllerStatus, Link
from controller.messages import (
    HeadingReading,
    Mode,
    PositionFix,
    Reading,
    Sonar,
    SonarReading,
    SteeringCommand,
)
from controller.trace import SCHEMA as TRACE_SCHEMA
from controller.trace import TraceRecord, read_trace
from controller.trace import format_of as trace_format_of

FrameDecoder = Callable[[bytes], list[Reading]]
"""Raw frame → readings; raises :class:`FrameError` when the frame fails a check."""
CommandEncoder = Callable[[SteeringCommand], bytes]

REPLAY_SCHEME: Final = "replay:"
"""URL prefix for :func:`open_replay`: ``replay:path/to/recording.jsonl``."""

_SONAR_BY_NAME: Final = {sonar.name.lower(): sonar for sonar in Sonar}
_MODE_NAMES: Final = {mode: mode.name for mode in Mode}


class ReplayTick(NamedTuple):
    """What was received on one tick."""

    tick: int
    readings: tuple[Reading, ...] = ()
    frames: tuple[bytes, ...] = ()


# --- the recording format -----------------------------------------------------------------------
#
# Recording format (JSONL, one line per tick that received anything; a tick with
# no line received nothing):
#
#     {"tick": 0, "readings": [{"type": "sonar", "sonar": "left", "range_cm": 50},
#                              {"type": "position", "north_m": 0.0, "east_m": 0.0},
#                              {"type": "heading", "heading_rad": 0.0}],
#      "frames": ["5201f4..."]}
#
# ``frames`` (optional) are raw transport units as hex, decoded by the
# ``frame_decoder`` given to the link (a codec that raises
# :class:`~controller.errors.FrameError`); without a decoder they are rejected
# as ``"no_decoder"``. Non-finite floats are written as JSON ``NaN``/``Infinity``
# (Python's json), so recorded faults replay as they happened.
#
# Command frames: by default :func:`command_frame`, a canonical one-line JSON
# encoding of the command (stable bytes); give ``command_encoder`` to record a
# link's real encoding instead.


def reading_to_dict(reading: Reading) -> dict[str, Any]:
    """One reading as a JSON object of the recording format."""
    if isinstance(reading, SonarReading):
        return {"type": "sonar", "sonar": reading.sonar.name.lower(), "range_cm": reading.range_cm}
    if isinstance(reading, PositionFix):
        return {"type": "position", "north_m": reading.north_m, "east_m": reading.east_m}
    return {"type": "heading", "heading_rad": reading.heading_rad}


def reading_from_dict(data: dict[str, Any]) -> Reading:
    """The reading of one JSON object; raises ``ValueError`` when it is not one."""
    try:
        kind = data["type"]
        if kind == "sonar":
            return SonarReading(_SONAR_BY_NAME[data["sonar"]], int(data["range_cm"]))
        if kind == "position":
            return PositionFix(float(data["north_m"]), float(data["east_m"]))
        if kind == "heading":
            return HeadingReading(float(data["heading_rad"]))
    except (KeyError, TypeError) as error:
        raise ValueError(f"not a reading: {data!r}") from error
    raise ValueError(f"unknown reading type {kind!r}")


def tick_to_json(entry: ReplayTick) -> str:
    """One line of the recording format (with newline)."""
    record: dict[str, Any] = {"tick": entry.tick, "readings": [reading_to_dict(r) for r in entry.readings]}
    if entry.frames:
        record["frames"] = [frame.hex() for frame in entry.frames]
    return json.dumps(record) + "\n"


def write_recording(path: str | os.PathLike[str], entries: Iterable[ReplayTick]) -> Path:
    """Write a recording (JSONL); ticks with nothing received are left out."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    text = "".join(tick_to_json(e) for e in entries if e.readings or e.frames)
    target.write_text(text, encoding="utf-8")
    return target


def read_recording(path: str | os.PathLike[str]) -> list[ReplayTick]:
    """Read a recording; raises ``ValueError`` (with the line number) for a malformed line, ``OSError``."""
    entries: list[ReplayTick] = []
    with open(path, encoding="utf-8") as handle:
        for number, line in enumerate(handle, start=1):
            if not line.strip():
                continue
            try:
                data = json.loads(line)
                entry = ReplayTick(
                    int(data["tick"]),
                    tuple(reading_from_dict(r) for r in data.get("readings", [])),
                    tuple(bytes.fromhex(f) for f in data.get("frames", [])),
                )
            except (ValueError, KeyError, TypeError) as error:
                raise ValueError(f"{path}:{number}: {error}") from error
            entries.append(entry)
    return entries


def command_frame(command: SteeringCommand) -> bytes:
    """The default command encoding: canonical one-line JSON (stable bytes for the same command).

    Formatted by hand (floats by ``repr``, exactly as ``json.dumps`` would) to stay cheap per tick.
    """
    return (
        f'{{"tick": {command.tick}, "mode": "{_MODE_NAMES[command.mode]}", "class_id": {command.class_id}, '
        f'"steering_deg": {float(command.steering_deg)!r}, "speed_mps": {float(command.speed_mps)!r}}}\n'
    ).encode("ascii")


# --- links ---------------------------------------------------------------------------------------


class _InMemoryLink(Link[Reading | bytes]):
    """Shared part: readings pass through, raw frames go through the decoder, commands are kept."""

    def __init__(
        self, frame_decoder: FrameDecoder | None = None, command_encoder: CommandEncoder | None = None
    ) -> None:
        super().__init__()
        self._frame_decoder = frame_decoder
        self._command_encoder = command_encoder or command_frame
        self.commands: list[SteeringCommand] = []
        """Every command the link took, in order."""
        self.frames_out: list[bytes] = []
        """Every command frame sent, encoded."""
        self.statuses: list[ControllerStatus] = []
        """Every controller status sent."""

    def _decode(self, raw: Reading | bytes) -> list[Reading]:
        if not isinstance(raw, bytes):
            return [raw]
        if self._frame_decoder is None:
            raise FrameError("no_decoder", "a raw frame arrived and the link has no frame decoder")
        return self._frame_decoder(raw)

    def _encode_command(self, command: SteeringCommand) -> list[Reading | bytes]:
        return [self._command_encoder(command)]

    def _send_raw(self, raw: Reading | bytes) -> None:
        if isinstance(raw, bytes):
            self.frames_out.append(raw)

    def send_command(self, command: SteeringCommand) -> bool:
        ok = super().send_command(command)
        if ok:
            self.commands.append(command)
        return ok

    def send_status(self, status: ControllerStatus) -> bool:
        ok = super().send_status(status)
        if ok:
            self.statuses.append(status)
        return ok


class ReplayLink(_InMemoryLink):
    """Feeds a recording one tick per poll (the k-th poll gets what was recorded for tick k); see the module
    docstring and the recording format above."""

    name = "replay"

    def __init__(
        self,
        entries: Iterable[ReplayTick],
        frame_decoder: FrameDecoder | None = None,
        command_encoder: CommandEncoder | None = None,
    ) -> None:
        super().__init__(frame_decoder, command_encoder)
        self._by_tick: dict[int, ReplayTick] = {}
        for entry in entries:
            if entry.tick in self._by_tick:
                previous = self._by_tick[entry.tick]
                entry = ReplayTick(entry.tick, previous.readings + entry.readings, previous.frames + entry.frames)
            self._by_tick[entry.tick] = entry
        self.last_tick = max(self._by_tick, default=-1)
        """The last tick of the recording."""
        self.polls = 0
        """Polls so far = the recording tick the next poll delivers."""

    @classmethod
    def from_file(
        cls,
        path: str | os.PathLike[str],
        frame_decoder: FrameDecoder | None = None,
        command_encoder: CommandEncoder | None = None,
    ) -> ReplayLink:
        """Open a recording file; raises ``ValueError`` or ``OSError`` (see :func:`read_recording`)."""
        return cls(read_recording(path), frame_decoder, command_encoder)

    @property
    def exhausted(self) -> bool:
        """True once every recorded tick has been delivered."""
        return self.polls > self.last_tick

    def _receive_raw(self) -> Iterable[Reading | bytes]:
        entry = self._by_tick.get(self.polls)
        self.polls += 1
        if entry is None:
            return ()
        return (*entry.readings, *entry.frames)


class MemoryLink(_InMemoryLink):
    """In-memory queues; the far side calls :meth:`inject` / :meth:`inject_frame` and reads :attr:`commands`.

    ``max_queue`` bounds the receive queue: injecting into a full queue raises
    :class:`LinkError` (as python-can's virtual bus does), so a test must drain it.
    ``fail_receive`` / ``fail_send`` make the transport fail (counted by the base
    class as ``"link_error"`` / ``"send_error"``).
    """

    name = "memory"

    def __init__(
        self,
        frame_decoder: FrameDecoder | None = None,
        command_encoder: CommandEncoder | None = None,
        max_queue: int = 10_000,
    ) -> None:
        super().__init__(frame_decoder, command_encoder)
        self._queue: deque[Reading | bytes] = deque()
        self.max_queue = max_queue
        self.fail_receive = False
        self.fail_send = False

    def inject(self, *readings: Reading) -> None:
        """Queue readings for the next poll. Raises :class:`LinkError` when the queue is full."""
        self._put(readings)

    def inject_frame(self, *frames: bytes) -> None:
        """Queue raw frames (decoded by the link's frame decoder on the next poll)."""
        self._put(frames)

    def _put(self, items: Sequence[Reading | bytes]) -> None:
        if len(self._queue) + len(items) > self.max_queue:
            raise LinkError(f"memory link queue full ({self.max_queue})")
        self._queue.extend(items)

    def take_commands(self) -> list[SteeringCommand]:
        """The commands sent since the last call."""
        taken, self.commands = self.commands, []
        return taken

    def _receive_raw(self) -> Iterable[Reading | bytes]:
        if self.fail_receive:
            raise LinkError("memory link: receive failure (injected)")
        items = list(self._queue)
        self._queue.clear()
        return items

    def _send_raw(self, raw: Reading | bytes) -> None:
        if self.fail_send:
            raise LinkError("memory link: send failure (injected)")
        super()._send_raw(raw)


class RecordingLink(Link[Reading]):
    """Wraps ``inner`` and records each poll's readings as one :class:`ReplayTick` (for replay later).

    Frame checks and counters stay with ``inner`` (see ``inner.rejected``).
    """

    name = "recording"

    def __init__(self, inner: Link[Any]) -> None:
        super().__init__()
        self.inner = inner
        self.recorded: list[ReplayTick] = []

    def _receive_raw(self) -> Iterable[Reading]:
        readings = self.inner.poll()
        self.recorded.append(ReplayTick(len(self.recorded), tuple(readings)))
        return readings

    def _decode(self, raw: Reading) -> list[Reading]:
        return [raw]

    def _encode_command(self, command: SteeringCommand) -> list[Reading]:
        return []  # commands go to the inner link whole: see send_command

    def _send_raw(self, raw: Reading) -> None:
        """Never called: :meth:`send_command` hands the command to the inner link."""

    def send_command(self, command: SteeringCommand) -> bool:
        """Send through the inner link (its encoding, its counters)."""
        ok = self.inner.send_command(command)
        if ok:
            self.sent += 1
        return ok

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write what was recorded (see :func:`write_recording`)."""
        return write_recording(path, self.recorded)

    def _close(self) -> None:
        self.inner.close()


def ticks_from_trace(records: Iterable[TraceRecord]) -> list[ReplayTick]:
    """The readings a controller received, tick by tick, as its own ``--trace`` shows them.

    A sensor's value counts as received on a tick where its age is 0; a tick that received nothing
    has no entry (as in a recording). What the trace does not keep (frames that failed their checks,
    a reading superseded within its tick) is not replayed.
    """
    entries = []
    for rec in records:
        readings: list[Reading] = [
            SonarReading(sonar, value)
            for sonar, value, age in zip(
                Sonar, (rec.left_cm, rec.front_cm, rec.right_cm), (rec.age_left, rec.age_front, rec.age_right),
                strict=True,
            )
            if age == 0 and value is not None
        ]  # fmt: skip
        if rec.age_position == 0 and rec.north_m is not None and rec.east_m is not None:
            readings.append(PositionFix(rec.north_m, rec.east_m))
        if rec.age_heading == 0 and rec.heading_rad is not None:
            readings.append(HeadingReading(rec.heading_rad))
        if readings:
            entries.append(ReplayTick(rec.tick, tuple(readings)))
    return entries


def _is_trace(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a controller trace (a CSV or MCAP trace, or JSONL with the schema header or trace
    records)."""
    if trace_format_of(path) in ("csv", "mcap"):
        return True
    with open(path, encoding="utf-8") as handle:
        first = next((line for line in handle if line.strip()), "")
    try:
        row = json.loads(first) if first else {}
    except ValueError:
        return False
    return isinstance(row, dict) and (row.get("schema") == TRACE_SCHEMA or "inputs" in row)


def open_replay(url: str) -> ReplayLink:
    """``replay:PATH`` → a :class:`ReplayLink` on that recording, or on a controller's own ``--trace``
    (JSONL, CSV or MCAP, see :func:`ticks_from_trace`). Raises ``ValueError`` or ``OSError``."""
    if not url.startswith(REPLAY_SCHEME):
        raise ValueError(f"not a replay URL: {url!r} (expected {REPLAY_SCHEME}PATH)")
    path = url[len(REPLAY_SCHEME) :]
    if _is_trace(path):
        return ReplayLink(ticks_from_trace(read_trace(path).records))
    return ReplayLink.from_file(path)
