"""Fault injection on the wire between the plant and the controller: configured, seeded, counted.

A fault *spec* is a comma-separated list of rules::

    KIND[.TARGET]=WHEN[/PARAM]

    WHEN   P           probability: per frame (drop, delay, corrupt, duplicate) or, for the
                       window kinds (stuck, burst, disconnect), per tick that a window starts
           @START+LEN  one window: ticks START .. START+LEN-1 (every frame of the target)
    PARAM  delay: ticks a frame is held back (default 3); window kinds with a probability:
           window length in ticks (default 5)

Kinds (what the wire does; the controller is never told):

``drop``        the frame is lost.
``delay``       the frame is held back PARAM ticks, then sent (out of order with newer ones).
``corrupt``     one bit of the frame flips (its checksum no longer matches).
``duplicate``   the frame is sent twice (the copy is a verbatim repeat).
``stuck``       the target sensor's node freezes: it keeps sending its last frame before
                the window, byte for byte (same alive counter / sequence number).
``burst``       the target sensor goes silent: its readings are not sent at all
                (dropout burst); one sonar of a shared sonar frame reads "no measurement".
``disconnect``  the wire is cut both ways: nothing is sent, every received frame is lost.

Targets: ``sonar`` (all three), ``left``, ``front``, ``right``, ``position``, ``heading``
or ``all``. Frame kinds and ``stuck`` act on the frames that carry the target (a sonar
frame carries all three sonars on CAN and serial, so ``left`` there means the sonar
frame); the default target is ``all`` (``sonar`` for ``stuck`` and ``burst``).

Examples: ``drop=0.05``, ``corrupt=@100+5``, ``delay=@100+6/4``, ``stuck.sonar=@120+10``,
``burst.front=@200+5``, ``burst.position=0.01/4``, ``disconnect=@300+10``.

Every link lets the controller notice a stuck node and a duplicate, each its own way:
CAN and serial frames carry an alive counter / sequence number (``alive_repeat``,
``seq_repeat``); a MAVLink sensor message repeats its sensor's ``time_boot_ms``
(``time_repeat``).

Seeded: every kind draws from its own generator seeded by ``(seed, kind)``, so the same
spec and seed inject the same faults on the same frames. :class:`FaultInjector` counts
what it injected per kind (frames, ticks) and lists every window it opened.
"""

from __future__ import annotations

import random
from collections import Counter
from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import can

from controller.codecs import can_codec, serial_codec
from controller.link import Link
from controller.links.serial_link import Chunk
from controller.messages import HeadingReading, PositionFix, Reading, Sonar, SonarReading, SteeringCommand

FRAME_KINDS: Final = ("drop", "delay", "corrupt", "duplicate")
WINDOW_KINDS: Final = ("stuck", "burst", "disconnect")
KINDS: Final = (*FRAME_KINDS, *WINDOW_KINDS)
TARGETS: Final = ("all", "sonar", "left", "front", "right", "position", "heading")
SONAR_TARGETS: Final = {"left": Sonar.LEFT, "front": Sonar.FRONT, "right": Sonar.RIGHT}
DEFAULT_DELAY_TICKS: Final = 3
DEFAULT_WINDOW_TICKS: Final = 5

_MAVLINK_SENSOR_IDS: Final = {"sonar": 132, "position": 32, "heading": 30}
"""DISTANCE_SENSOR, LOCAL_POSITION_NED, ATTITUDE."""


@dataclass(frozen=True)
class FaultRule:
    """One rule of a spec: a kind, a target and either a probability or a window."""

    kind: str
    target: str = "all"
    probability: float = 0.0
    start: int | None = None
    """First tick of a window; None for a probabilistic rule."""
    length: int = DEFAULT_WINDOW_TICKS
    """Window length in ticks."""
    delay_ticks: int = DEFAULT_DELAY_TICKS

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r}; expected one of {', '.join(KINDS)}")
        if self.target not in TARGETS:
            raise ValueError(f"unknown fault target {self.target!r}; expected one of {', '.join(TARGETS)}")
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"fault probability must be in [0, 1], got {self.probability}")
        if self.length < 1 or self.delay_ticks < 1 or (self.start is not None and self.start < 0):
            raise ValueError(f"fault window and delay must be positive ticks: {self}")

    def in_window(self, tick: int) -> bool:
        return self.start is not None and self.start <= tick < self.start + self.length

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind, "target": self.target}
        if self.start is None:
            out["probability"] = self.probability
        else:
            out["window"] = [self.start, self.length]
        if self.kind == "delay":
            out["delay_ticks"] = self.delay_ticks
        elif self.kind in WINDOW_KINDS and self.start is None:
            out["length"] = self.length
        return out


def _parse_rule(text: str) -> FaultRule:
    head, sep, when = text.partition("=")
    if not sep or not when:
        raise ValueError(f"fault rule {text!r} must be KIND[.TARGET]=WHEN[/PARAM]")
    kind, _, target = head.strip().partition(".")
    default_target = "sonar" if kind in ("stuck", "burst") else "all"
    when, _, param = when.strip().partition("/")
    try:
        extra = int(param) if param else None
        if when.startswith("@"):
            start_text, _, length_text = when[1:].partition("+")
            start, length, probability = int(start_text), int(length_text or 1), 0.0
        else:
            start, probability = None, float(when)
            length = extra if extra is not None and kind in WINDOW_KINDS else DEFAULT_WINDOW_TICKS
    except ValueError:
        raise ValueError(f"fault rule {text!r}: WHEN is P or @START+LEN, PARAM an integer") from None
    delay = extra if extra is not None and kind == "delay" else DEFAULT_DELAY_TICKS
    return FaultRule(kind, target or default_target, probability, start, length, delay)


@dataclass(frozen=True)
class FaultConfig:
    """Every fault rule of a run and the seed they draw from."""

    rules: tuple[FaultRule, ...] = ()
    seed: int = 0

    @classmethod
    def parse(cls, spec: str | None, seed: int = 0) -> FaultConfig:
        """The rules of ``spec`` (see the module docstring); raises ``ValueError`` when malformed."""
        if not spec or not spec.strip():
            return cls((), seed)
        return cls(tuple(_parse_rule(item) for item in spec.split(",") if item.strip()), seed)

    def __bool__(self) -> bool:
        return bool(self.rules)

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "rules": [rule.to_dict() for rule in self.rules]}


@dataclass
class FaultWindow:
    """A window that was opened: what, on which target, from which tick, for how long."""

    kind: str
    target: str
    start: int
    length: int

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "target": self.target, "start": self.start, "length": self.length}


# --- what a raw unit is, per link ----------------------------------------------------------------


def frame_group(raw: Any) -> str:
    """Which sensor a robot→controller raw unit carries: ``sonar``, ``position``, ``heading``, ``pose``, ``other``."""
    if isinstance(raw, can.Message):
        ids = {
            can_codec.frame_id(can_codec.SONAR_RANGES): "sonar",
            can_codec.frame_id(can_codec.POSITION): "position",
            can_codec.frame_id(can_codec.HEADING): "heading",
        }
        return ids.get(raw.arbitration_id, "other")
    if isinstance(raw, Chunk):
        data = raw.data
        if isinstance(data, bytes) and len(data) > 3 and data[:2] == serial_codec.SYNC:
            groups = {int(serial_codec.FrameType.SONAR): "sonar", int(serial_codec.FrameType.POSE): "pose"}
            return groups.get(data[3], "other")
        return "sonar" if raw.port in SONAR_TARGETS else "other"
    msg_id = _mavlink_id(raw)
    for group, known in _MAVLINK_SENSOR_IDS.items():
        if msg_id == known:
            return group
    return "other"


def frame_key(raw: Any) -> Hashable:
    """What tells one sender's frames apart: CAN id, serial port and TYPE, MAVLink id and orientation."""
    if isinstance(raw, can.Message):
        return ("can", raw.arbitration_id)
    if isinstance(raw, Chunk):
        data = raw.data
        kind = data[3] if isinstance(data, bytes) and len(data) > 3 and data[:2] == serial_codec.SYNC else None
        return ("serial", raw.port, kind)
    return ("mavlink", _mavlink_id(raw), getattr(raw, "orientation", None))


def _mavlink_id(raw: Any) -> int | None:
    get = getattr(raw, "get_msgId", None)
    return None if get is None else int(get())


def carries(raw: Any, target: str) -> bool:
    """Whether ``raw`` carries ``target`` (a serial POSE frame carries position and heading)."""
    if target == "all":
        return True
    group = frame_group(raw)
    if target in SONAR_TARGETS:
        target = "sonar"
    return group == target or (group == "pose" and target in ("position", "heading"))


def _flip(data: bytes, rng: random.Random) -> bytes:
    if not data:
        return data
    buf = bytearray(data)
    buf[rng.randrange(len(buf))] ^= 1 << rng.randrange(8)
    return bytes(buf)


class _CorruptMavlink:
    """A MAVLink message that packs to its own bytes with one bit flipped."""

    def __init__(self, inner: Any, rng: random.Random) -> None:
        self.inner = inner
        self._rng = rng

    def get_msgId(self) -> int:  # pymavlink's name
        return int(self.inner.get_msgId())

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        return _flip(bytes(self.inner.pack(mav, force_mavlink1=force_mavlink1)), self._rng)


def corrupt(raw: Any, rng: random.Random) -> Any:
    """``raw`` with one bit flipped in its payload bytes (CAN data, serial frame, MAVLink packet)."""
    if isinstance(raw, can.Message):
        return can.Message(
            arbitration_id=raw.arbitration_id,
            data=_flip(bytes(raw.data), rng),
            is_extended_id=raw.is_extended_id,
        )
    if isinstance(raw, Chunk) and isinstance(raw.data, bytes):
        return Chunk(raw.port, _flip(raw.data, rng))
    if hasattr(raw, "pack"):
        return _CorruptMavlink(raw, rng)
    return raw


# --- the injector --------------------------------------------------------------------------------


@dataclass
class _Held:
    due: int
    raw: Any


@dataclass
class FaultInjector:
    """Applies a :class:`FaultConfig` tick by tick; counts what it did."""

    config: FaultConfig
    injected: Counter[str] = field(default_factory=Counter)
    """Per kind: frames affected (drop, delay, corrupt, duplicate, stuck, disconnect_frames) and
    ticks (burst_ticks, disconnect_ticks); ``burst_readings`` counts readings withheld."""
    windows: list[FaultWindow] = field(default_factory=list)
    tick: int = -1

    def __post_init__(self) -> None:
        self._rng = {kind: random.Random(f"{self.config.seed}:{kind}") for kind in KINDS}
        self._open: dict[int, tuple[FaultRule, int]] = {}
        """Rule index → (rule, end tick) for the windows open now."""
        self._held: list[_Held] = []
        self._last_frame: dict[Hashable, Any] = {}
        """Frame key → the latest frame sent (what a frozen node repeats)."""
        self._frozen: dict[int, dict[Hashable, Any]] = {}

    # --- the tick ---------------------------------------------------------------------------

    def begin_tick(self, tick: int) -> None:
        """Open and close the windows of ``tick``; call once per tick before sending."""
        self.tick = tick
        for index, rule in enumerate(self.config.rules):
            opened = self._open.get(index)
            if opened is not None and tick >= opened[1]:
                del self._open[index]
                self._frozen.pop(index, None)
            if index in self._open:
                continue
            if tick == rule.start or self._random_start(rule):
                self._start(index, rule, rule.length)
        for index, (rule, _) in self._open.items():
            if rule.kind in ("burst", "disconnect"):
                self.injected[f"{rule.kind}_ticks"] += 1
            if rule.kind == "stuck" and index not in self._frozen:
                self._frozen[index] = dict(self._last_frame)

    def _random_start(self, rule: FaultRule) -> bool:
        """A probabilistic window rule draws whether its window starts on this tick."""
        if rule.start is not None or rule.kind not in WINDOW_KINDS or rule.probability <= 0:
            return False
        return self._rng[rule.kind].random() < rule.probability

    def _start(self, index: int, rule: FaultRule, length: int) -> None:
        self._open[index] = (rule, self.tick + length)
        self.windows.append(FaultWindow(rule.kind, rule.target, self.tick, length))

    def _active(self, kind: str) -> list[tuple[int, FaultRule]]:
        return [(i, rule) for i, (rule, _) in self._open.items() if rule.kind == kind]

    @property
    def disconnected(self) -> bool:
        return bool(self._active("disconnect"))

    def due(self) -> list[Any]:
        """Delayed frames whose time has come (send them before this tick's new frames)."""
        ready = [held.raw for held in self._held if held.due <= self.tick]
        self._held = [held for held in self._held if held.due > self.tick]
        return ready

    # --- readings (dropout bursts) ------------------------------------------------------------

    def filter_readings(self, readings: Sequence[Reading]) -> list[Reading]:
        """``readings`` without those of a sensor in a dropout burst."""
        bursts = [rule.target for _, rule in self._active("burst")]
        if not bursts:
            return list(readings)
        kept = [reading for reading in readings if not any(_silenced(reading, t) for t in bursts)]
        self.injected["burst_readings"] += len(readings) - len(kept)
        return kept

    # --- frames -------------------------------------------------------------------------------

    def outgoing(self, raw: Any) -> list[Any]:
        """What goes on the wire, now, for one sensor frame ``raw`` (may be nothing)."""
        if self.disconnected:
            self.injected["disconnect_frames"] += 1
            return []
        raw = self._stuck(raw)
        if raw is None:
            return []
        for kind in FRAME_KINDS:
            rule = self._hit(kind, raw)
            if rule is None:
                continue
            self.injected[kind] += 1
            if kind == "drop":
                return []
            if kind == "delay":
                self._held.append(_Held(self.tick + rule.delay_ticks, raw))
                return []
            if kind == "corrupt":
                return [corrupt(raw, self._rng["corrupt"])]
            return [raw, raw]
        return [raw]

    def _stuck(self, raw: Any) -> Any:
        for index, rule in self._active("stuck"):
            if carries(raw, rule.target):
                self.injected["stuck"] += 1
                return self._frozen.get(index, {}).get(frame_key(raw))
        self._last_frame[frame_key(raw)] = raw
        return raw

    def _hit(self, kind: str, raw: Any) -> FaultRule | None:
        for rule in self.config.rules:
            if rule.kind != kind or not carries(raw, rule.target):
                continue
            if rule.start is None:
                if self._rng[kind].random() < rule.probability:
                    return rule
            elif rule.in_window(self.tick):
                if not any(w.kind == kind and w.start == rule.start for w in self.windows):
                    self.windows.append(FaultWindow(kind, rule.target, rule.start, rule.length))
                return rule
        return None

    def incoming(self, raws: Iterable[Any]) -> list[Any]:
        """Controller→robot raw units that reach the robot (none while disconnected)."""
        received = list(raws)
        if self.disconnected and received:
            self.injected["disconnect_frames"] += len(received)
            return []
        return received

    def report(self) -> dict[str, Any]:
        return {
            "spec": self.config.to_dict(),
            "injected": dict(sorted(self.injected.items())),
            "windows": [window.to_dict() for window in self.windows],
        }


def _silenced(reading: Reading, target: str) -> bool:
    if target == "all":
        return True
    if isinstance(reading, SonarReading):
        return target == "sonar" or SONAR_TARGETS.get(target) == reading.sonar
    if isinstance(reading, PositionFix):
        return target == "position"
    return isinstance(reading, HeadingReading) and target == "heading"


class FaultyLink(Link[Any]):
    """The robot end of a link with a :class:`FaultInjector` in the wire.

    A backend like any other: its raw primitives are the inner link's, with the
    injector between them. The inner link keeps its codec and counters; this one
    counts what the robot side decodes. ``tick_bytes`` is what went out on the
    current tick (for byte-stream transports that need to wait until it arrived).
    """

    name = "faulty"

    def __init__(self, inner: Link[Any], injector: FaultInjector) -> None:
        super().__init__("robot")
        self.inner = inner
        self.injector = injector
        self.tick_bytes = 0
        self.tick_frames = 0

    def begin_tick(self, tick: int) -> None:
        """Start ``tick``: open/close windows and send the delayed frames now due."""
        self.injector.begin_tick(tick)
        self.tick_bytes = self.tick_frames = 0
        for raw in self.injector.due():
            self._put(raw)

    def send_readings(self, readings: Sequence[Reading]) -> bool:
        return super().send_readings(self.injector.filter_readings(readings))

    def _put(self, raw: Any) -> None:
        self.inner._send_raw(raw)
        self.tick_frames += 1
        data = getattr(raw, "data", None)
        if isinstance(data, bytes | bytearray):
            self.tick_bytes += len(data)

    def _send_raw(self, raw: Any) -> None:
        for out in self.injector.outgoing(raw):
            self._put(out)

    def _receive_raw(self) -> Iterable[Any]:
        return self.injector.incoming(self.inner._receive_raw())

    def _decode_command(self, raw: Any) -> list[SteeringCommand]:
        return self.inner._decode_command(raw)

    def _encode_readings(self, readings: Sequence[Reading]) -> list[Any]:
        return self.inner._encode_readings(readings)

    def _decode(self, raw: Any) -> list[Reading]:
        return self.inner._decode(raw)

    def _encode_command(self, command: SteeringCommand) -> list[Any]:
        return self.inner._encode_command(command)

    def _close(self) -> None:
        self.inner.close()
