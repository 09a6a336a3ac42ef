"""Fault injection on the wire between the plant and the controller: configured, seeded, counted.

A fault *spec* is a comma-separated list of rules ``KIND[.TARGET]=WHEN[/PARAM]``: WHEN is a probability
(per frame, or per tick that a window starts) or one window ``@START+LEN``; PARAM is a delay, a rate or a
window length. Kinds: ``drop``, ``delay``, ``corrupt``, ``duplicate``, ``stuck``, ``burst``, ``disconnect``,
``foreign``, ``garbage``, ``reorder``, ``reboot``; targets: ``sonar``, ``left``, ``front``, ``right``,
``position``, ``heading`` or ``all``. Examples: ``drop=0.05``, ``delay=@100+6/4``, ``stuck.sonar=@120+10``,
``foreign=@100+20/2``, ``reboot=@100+6``. docs/HIL.md gives each kind's meaning and defaults.

Seeded: every kind draws from its own generator seeded by ``(seed, kind)``, so the same spec and seed
inject the same faults on the same frames. :class:`FaultInjector` counts what it injected per kind, lists
every window it opened, and keeps the :class:`GroundTruth` of the run (what the plant sampled on each tick
and which genuine sample went on the wire when), against which :mod:`hil.fault_matrix` holds the
controller's trace.
"""

from __future__ import annotations

import random
from collections import Counter
from collections.abc import Callable, Hashable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final, Protocol

from controller.link import Link
from controller.messages import HeadingReading, PositionFix, Reading, Sonar, SonarReading, SteeringCommand
from hil.wire.units import SONAR_NAMES, carries, corrupt, frame_key, noise_unit, restarted, sensors_of

FAULT_SPEC_HELP: Final = """\
A fault *spec* is a comma-separated list of rules::

    KIND[.TARGET]=WHEN[/PARAM]

    WHEN   P           probability: per frame (drop, delay, corrupt, duplicate) or, for the
                       window kinds, per tick that a window starts
           @START+LEN  one window: ticks START .. START+LEN-1 (every frame of the target)
    PARAM  delay: ticks a frame is held back (default 3); foreign, garbage: units per tick
           (default 2, 4); reorder: ticks a held frame is sent late (default 1); the other
           window kinds with a probability: window length in ticks (default 5)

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
``foreign``     another node talks on the wire, PARAM units a tick beside the robot's own
                frames: CAN frames of foreign ids (another bus node), NMEA sentences on the
                serial line (another protocol), MAVLink of system 42 from another UDP sender
                (see ``hil.wire.units``). The robot's frames still go out: nothing needs to stop.
``garbage``     the target's frames are replaced by PARAM units a tick of random bytes /
                frames (CAN frames whose checksum fails, random serial bytes, random and
                truncated MAVLink datagrams from the robot's own address).
``reorder``     frames swap places: a target frame of every other tick is held and sent
                PARAM ticks later *after* that tick's own frames (an older frame arrives last).
``reboot``      the robot's sensor node restarts: silent for the window, then its counters,
                sequence numbers and ``time_boot_ms`` start again from 0 (target: always all).

Targets: ``sonar`` (all three), ``left``, ``front``, ``right``, ``position``, ``heading``
or ``all``. Frame kinds, ``stuck``, ``garbage`` and ``reorder`` act on the frames that carry
the target (a sonar frame carries all three sonars on CAN and serial, so ``left`` there
means the sonar frame); the default target is ``all`` (``sonar`` for ``stuck`` and ``burst``).

Examples: ``drop=0.05``, ``corrupt=@100+5``, ``delay=@100+6/4``, ``stuck.sonar=@120+10``,
``burst.front=@200+5``, ``burst.position=0.01/4``, ``disconnect=@300+10``,
``foreign=@100+20/2``, ``garbage=@100+20``, ``reorder=@100+6``, ``reboot=@100+6``.

Every link lets the controller notice a stuck node and a duplicate, each its own way:
CAN and serial frames carry an alive counter / sequence number (``alive_repeat``,
``seq_repeat``); a MAVLink sensor message repeats its sensor's ``time_boot_ms``
(``time_repeat``).
"""
"""The fault spec's syntax, kinds and targets: ``python -m hil --help`` prints it."""

FRAME_KINDS: Final = ("drop", "delay", "corrupt", "duplicate")
WINDOW_KINDS: Final = ("stuck", "burst", "disconnect", "foreign", "garbage", "reorder", "reboot")
KINDS: Final = (*FRAME_KINDS, *WINDOW_KINDS)
TARGETS: Final = ("all", "sonar", "left", "front", "right", "position", "heading")
SONAR_TARGETS: Final = {"left": Sonar.LEFT, "front": Sonar.FRONT, "right": Sonar.RIGHT}
DEFAULT_DELAY_TICKS: Final = 3
DEFAULT_WINDOW_TICKS: Final = 5
DEFAULT_UNITS: Final = {"foreign": 2, "garbage": 4, "reorder": 1}
"""PARAM of the kinds that take a count: units per tick (foreign, garbage), ticks late (reorder)."""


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
    units: int = 0
    """Units per tick (foreign, garbage) or ticks late (reorder); 0 = the kind's default."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r}; expected one of {', '.join(KINDS)}")
        if self.target not in TARGETS:
            raise ValueError(f"unknown fault target {self.target!r}; expected one of {', '.join(TARGETS)}")
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"fault probability must be in [0, 1], got {self.probability}")
        if self.length < 1 or self.delay_ticks < 1 or (self.start is not None and self.start < 0):
            raise ValueError(f"fault window and delay must be positive ticks: {self}")
        if self.kind == "reboot" and self.target != "all":
            raise ValueError("a reboot restarts the whole sensor node: its target is 'all'")
        if self.units < 0 or (self.units and self.kind not in DEFAULT_UNITS):
            raise ValueError(f"only {', '.join(DEFAULT_UNITS)} take a count: {self}")

    @property
    def count(self) -> int:
        """PARAM of foreign, garbage and reorder (its default when not given)."""
        return self.units or DEFAULT_UNITS.get(self.kind, 0)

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
        if self.kind in DEFAULT_UNITS:
            out["count"] = self.count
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
    counted = kind in DEFAULT_UNITS
    if extra is not None and not (kind == "delay" or counted or (kind in WINDOW_KINDS and start is None)):
        raise ValueError(f"fault rule {text!r}: {kind} takes no /PARAM here")
    if start is None and counted:
        length = DEFAULT_WINDOW_TICKS
    delay = extra if extra is not None and kind == "delay" else DEFAULT_DELAY_TICKS
    units = extra if extra is not None and counted else 0
    return FaultRule(kind, target or default_target, probability, start, length, delay, units)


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


# --- the injector --------------------------------------------------------------------------------

Tag = tuple[int, frozenset[str]]
"""A genuine unit's sample tick and the sensors it carries."""


@dataclass
class _Held:
    due: int
    raw: Any
    tag: Tag | None
    after: bool = False
    """Sent after the tick's own frames (reorder), not before them (delay)."""


@dataclass
class GroundTruth:
    """What the bench knows and the controller does not: the plant's samples and the genuine units sent.

    ``samples[t]`` maps each sensor (:data:`hil.wire.units.SENSOR_NAMES`) to what the plant
    sampled on tick ``t`` (range cm, (north, east) m, heading rad), before any fault.
    ``sent`` lists ``(tick, sample_tick, sensors)`` for every *genuine* unit put on the wire
    to the controller, in wire order: intact, carrying the plant's sample of ``sample_tick``
    (older than ``tick`` when delayed, reordered or repeated by a stuck node). Corrupted,
    garbage and foreign units are not listed.
    """

    samples: list[dict[str, Any]] = field(default_factory=list)
    sent: list[tuple[int, int, frozenset[str]]] = field(default_factory=list)
    answered: int = 0
    """Units the controller sent to another node's address (``foreign`` faults; must stay 0)."""

    def sample(self, tick: int, readings: Sequence[Reading]) -> None:
        while len(self.samples) <= tick:
            self.samples.append({})
        row = self.samples[tick]
        for reading in readings:
            if isinstance(reading, SonarReading):
                row[SONAR_NAMES[int(reading.sonar)]] = reading.range_cm
            elif isinstance(reading, PositionFix):
                row["position"] = (reading.north_m, reading.east_m)
            elif isinstance(reading, HeadingReading):
                row["heading"] = reading.heading_rad


@dataclass
class FaultInjector:
    """Applies a :class:`FaultConfig` tick by tick; counts what it did."""

    config: FaultConfig
    injected: Counter[str] = field(default_factory=Counter)
    """Per kind: frames affected (drop, delay, corrupt, duplicate, stuck, reorder, disconnect_frames,
    garbage_replaced, reboot_frames), units sent (foreign, garbage), ticks (burst_ticks, disconnect_ticks,
    reboot_ticks, foreign_ticks, garbage_ticks) and reboots; ``burst_readings`` counts readings withheld."""
    windows: list[FaultWindow] = field(default_factory=list)
    tick: int = -1
    truth: GroundTruth = field(default_factory=GroundTruth)

    def __post_init__(self) -> None:
        self._rng = {kind: random.Random(f"{self.config.seed}:{kind}") for kind in KINDS}
        self._open: dict[int, tuple[FaultRule, int]] = {}
        """Rule index → (rule, end tick) for the windows open now."""
        self._held: list[_Held] = []
        self._last_frame: dict[Hashable, tuple[Any, Tag | None]] = {}
        """Frame key → the latest frame sent and its tag (what a frozen node repeats)."""
        self._frozen: dict[int, dict[Hashable, tuple[Any, Tag | None]]] = {}
        self.reboot_due = False
        """A reboot window opened on this tick (the link restarts its node)."""

    def rng(self, kind: str) -> random.Random:
        """The generator of ``kind`` (seeded by ``(seed, kind)``)."""
        return self._rng[kind]

    # --- the tick ---------------------------------------------------------------------------

    def begin_tick(self, tick: int) -> None:
        """Open and close the windows of ``tick``; call once per tick before sending."""
        self.tick = tick
        self.reboot_due = False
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
            if rule.kind in ("burst", "disconnect", "reboot", "foreign", "garbage"):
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
        if rule.kind == "reboot":
            self.reboot_due = True
            self.injected["reboots"] += 1

    def _active(self, kind: str) -> list[tuple[int, FaultRule]]:
        return [(i, rule) for i, (rule, _) in self._open.items() if rule.kind == kind]

    def active_counts(self, kind: str) -> int:
        """Units this tick of the open ``foreign`` or ``garbage`` windows."""
        return sum(rule.count for _, rule in self._active(kind))

    @property
    def disconnected(self) -> bool:
        return bool(self._active("disconnect"))

    def due(self, after: bool = False) -> list[tuple[Any, Tag | None]]:
        """Held frames whose time has come: delayed ones (before this tick's new frames) or, with
        ``after``, reordered ones (after them)."""
        ready = [(h.raw, h.tag) for h in self._held if h.due <= self.tick and h.after == after]
        self._held = [h for h in self._held if h.due > self.tick or h.after != after]
        return ready

    # --- readings (dropout bursts) ------------------------------------------------------------

    def filter_readings(self, readings: Sequence[Reading]) -> list[Reading]:
        """``readings`` without those of a sensor in a dropout burst (the plant's sample is kept as truth)."""
        self.truth.sample(self.tick, readings)
        bursts = [rule.target for _, rule in self._active("burst")]
        if not bursts:
            return list(readings)
        kept = [reading for reading in readings if not any(_silenced(reading, t) for t in bursts)]
        self.injected["burst_readings"] += len(readings) - len(kept)
        return kept

    # --- frames -------------------------------------------------------------------------------

    def outgoing(self, raw: Any, sensors: frozenset[str] = frozenset()) -> list[tuple[Any, Tag | None]]:
        """What goes on the wire, now, for one sensor frame ``raw`` carrying ``sensors`` (may be nothing).

        Each unit comes with its :data:`Tag` when it is genuine (None when damaged).
        """
        if self.disconnected or self._active("reboot"):
            self.injected["disconnect_frames" if self.disconnected else "reboot_frames"] += 1
            return []
        unit = self._stuck(raw, (self.tick, sensors))
        if unit is None:
            return []
        raw, tag = unit
        if any(carries(raw, rule.target) for _, rule in self._active("garbage")):
            self.injected["garbage_replaced"] += 1
            return []
        if self._reorder(raw, tag):
            return []
        for kind in FRAME_KINDS:
            rule = self._hit(kind, raw)
            if rule is None:
                continue
            self.injected[kind] += 1
            if kind == "drop":
                return []
            if kind == "delay":
                self._held.append(_Held(self.tick + rule.delay_ticks, raw, tag))
                return []
            if kind == "corrupt":
                return [(corrupt(raw, self._rng["corrupt"]), None)]
            return [(raw, tag), (raw, tag)]
        return [(raw, tag)]

    def _stuck(self, raw: Any, tag: Tag) -> tuple[Any, Tag | None] | None:
        for index, rule in self._active("stuck"):
            if carries(raw, rule.target):
                self.injected["stuck"] += 1
                return self._frozen.get(index, {}).get(frame_key(raw))
        self._last_frame[frame_key(raw)] = (raw, tag)
        return raw, tag

    def _reorder(self, raw: Any, tag: Tag | None) -> bool:
        """Hold ``raw`` to be sent late (after newer frames) when a reorder window says so."""
        for index, rule in self._active("reorder"):
            start = self._open[index][1] - rule.length
            if carries(raw, rule.target) and (self.tick - start) % (rule.count + 1) == 0:
                self.injected["reorder"] += 1
                self._held.append(_Held(self.tick + rule.count, raw, tag, after=True))
                return True
        return False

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


class ForeignNode(Protocol):
    """Another node on the wire (:meth:`hil.wire.ends.LinkPair.open_foreign`)."""

    def send(self, unit: Any) -> None:
        """Send one unit of :func:`hil.wire.units.noise_unit` as this node."""

    def poll(self) -> int:
        """Drain what reached this node; the number of units the controller addressed to it."""


class FaultyLink(Link[Any]):
    """The robot end of a link with a :class:`FaultInjector` in the wire.

    A backend like any other: its raw primitives are the inner link's, with the
    injector between them. The inner link keeps its codec and counters; this one
    counts what the robot side decodes. ``tick_bytes`` is what went out on the
    current tick (for byte-stream transports that need to wait until it arrived).
    ``foreign`` opens another node on the wire for ``foreign`` faults (called once, when
    first needed; the node is polled every tick after); without it (or when it gives None) the
    foreign units go out through the robot's own transport.
    """

    name = "faulty"

    def __init__(
        self, inner: Link[Any], injector: FaultInjector, foreign: Callable[[], ForeignNode | None] | None = None
    ) -> None:
        super().__init__("robot")
        self.inner = inner
        self.injector = injector
        self.tick_bytes = 0
        self.tick_frames = 0
        self._open_foreign = foreign
        self._foreign: ForeignNode | None = None
        self._sent: frozenset[str] = frozenset()

    def begin_tick(self, tick: int) -> None:
        """Start ``tick``: open/close windows, restart a rebooting node, send the delayed frames now due."""
        self.injector.begin_tick(tick)
        self.tick_bytes = self.tick_frames = 0
        if self.injector.reboot_due:
            self.inner = restarted(self.inner)  # the old object shares the transport: not closed
        if self._foreign is not None:
            self.injector.truth.answered += self._foreign.poll()
        for raw, tag in self.injector.due():
            self._put(raw, tag)

    def send_readings(self, readings: Sequence[Reading]) -> bool:
        kept = self.injector.filter_readings(readings)
        self._sent = frozenset(_name(reading) for reading in kept)
        foreign = self.injector.active_counts("foreign")
        self._noise("foreign", foreign // 2)  # another node's frames before and after the robot's
        ok = super().send_readings(kept)
        self._noise("foreign", foreign - foreign // 2)
        self._noise("garbage", self.injector.active_counts("garbage"))
        for raw, tag in self.injector.due(after=True):
            self._put(raw, tag)
        return ok

    def _noise(self, kind: str, count: int) -> None:
        injector = self.injector
        if count <= 0 or injector.disconnected:
            return
        injector.injected[kind] += count
        node = self._foreign_node() if kind == "foreign" else None
        for _ in range(count):
            unit = noise_unit(self.inner, kind, injector.rng(kind))
            if node is None:
                self._put(unit, None)
            else:
                node.send(unit)
                self.tick_frames += 1

    def set_foreign(self, open_node: Callable[[], ForeignNode | None]) -> None:
        """Where ``foreign`` faults come from: a node ``open_node`` opens when first needed."""
        self._open_foreign = open_node

    def _foreign_node(self) -> ForeignNode | None:
        if self._foreign is None and self._open_foreign is not None:
            self._foreign = self._open_foreign()
            self._open_foreign = None
        return self._foreign

    def _put(self, raw: Any, tag: Tag | None) -> None:
        self.inner._send_raw(raw)
        self.tick_frames += 1
        if tag is not None:
            self.injector.truth.sent.append((self.injector.tick, tag[0], tag[1]))
        data = getattr(raw, "data", None)
        if isinstance(data, bytes | bytearray):
            self.tick_bytes += len(data)

    def _send_raw(self, raw: Any) -> None:
        for out, tag in self.injector.outgoing(raw, sensors_of(raw, self._sent)):
            self._put(out, tag)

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


def _name(reading: Reading) -> str:
    """The :data:`hil.wire.units.SENSOR_NAMES` entry of ``reading``'s sensor."""
    if isinstance(reading, SonarReading):
        return SONAR_NAMES[int(reading.sonar)]
    return "position" if isinstance(reading, PositionFix) else "heading"
