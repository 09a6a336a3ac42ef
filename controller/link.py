"""One interface for every link (serial, CAN, MAVLink, replay), after python-can's ``BusABC``.

A backend implements only the raw primitives: :meth:`Link._receive_raw` (what
arrived since the last call, without blocking) and :meth:`Link._send_raw`.
The shared :meth:`Link.poll` owns decoding, the frame checks and the counters,
once for everyone: a frame that fails its checks raises :class:`FrameError`
inside the codec, is counted under its reason here, and never reaches the
controller. Nothing in :meth:`poll` or :meth:`send_command` raises for bad
data; transport failures are counted under ``"link_error"``.

Every link has a *role*. ``"controller"`` (the default) receives sensor frames (:meth:`Link.poll`) and
sends commands (:meth:`Link.send_command`) and the controller status (:meth:`Link.send_status`).
``"robot"`` is the other end of the same wire, used by the HIL bench and the tests: it sends sensor
frames (:meth:`Link.send_readings`) and receives commands (:meth:`Link.poll_commands`). Both ends share
the codecs and the counting.
"""

from __future__ import annotations

import abc
import enum
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Final, Generic, Literal, TypeVar

from controller.errors import FrameError, LinkError
from controller.messages import Mode, Reading, SteeringCommand
from controller.security import Key

RawT = TypeVar("RawT")
ItemT = TypeVar("ItemT")

Role = Literal["controller", "robot"]
"""Which end of the wire a link is: the controller or the robot (HIL bench, tests)."""
ROLES: Final[tuple[Role, ...]] = ("controller", "robot")


class FaultFlag(enum.IntFlag):
    """Why the controller is stopped, as one byte in the status frame."""

    NONE = 0
    SONAR = 0x01
    """A sonar is missing, stale or implausible."""
    POSITION = 0x02
    """The position fix is missing, stale or implausible."""
    HEADING = 0x04
    """The heading is missing, stale or implausible."""
    FRAME = 0x08
    """Frames were rejected since the last status."""
    LONG_LOOP = 0x10
    """A tick took longer than 1.2 periods since the last status."""
    INTERNAL = 0x80
    """The tick degraded to STOP on an internal error."""


@dataclass(frozen=True, slots=True)
class ControllerStatus:
    """The controller's health, sent by :meth:`Link.send_status` (CAN and binary serial carry it)."""

    tick: int
    mode: Mode
    faults: FaultFlag = FaultFlag.NONE
    rejected_frames: int = 0
    """Frames rejected so far (saturates at 65535 on the wire)."""
    long_loops: int = 0
    """Long loops so far (saturates at 65535 on the wire)."""


class Link(abc.ABC, Generic[RawT]):
    """Base of every link. ``RawT`` is the backend's unit of transport (bytes, ``can.Message``, ...)."""

    name: str = "link"
    key: Key | None = None
    """The link key of a secured link (every frame authenticated, docs/SECURITY.md); None: plain frames."""
    sonar_floor_cm: int = 0
    """The floor of the sonars behind this link (cm): what they report for anything nearer, so a reading at
    it means "this near or nearer". 0 (an ideal sensor) unless the link knows its sensors: MaxBotix ASCII
    (``serial:maxbotix``) has its model's. A controller whose ``sonar_floor_cm`` is None takes this one."""

    def __init__(self, role: Role = "controller") -> None:
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {role!r}")
        self.role: Role = role
        self.rejected: Counter[str] = Counter()
        """Frames rejected, by reason."""
        self.accepted: Counter[str] = Counter()
        """Frames accepted, by kind."""
        self.events: Counter[str] = Counter()
        """Things noticed in accepted frames that did not reject them (counter jumps, clamped values)."""
        self.sent = 0
        """Commands (controller role) or reading batches (robot role) sent successfully."""
        self.rx_ticks = 0
        """Calls of :meth:`poll` / :meth:`poll_commands`: the receiver's tick that dates frames (counter checks)."""
        self.raw_tap: Callable[[str, Any], None] | None = None
        """Called with ("rx", unit) for every raw unit received, before its checks, and ("tx", unit) for every unit
        sent (an MCAP trace keeps them); None: nothing is tapped."""
        self._closed = False

    # --- what a backend implements -------------------------------------------------------

    @abc.abstractmethod
    def _receive_raw(self) -> Iterable[RawT]:
        """Everything received since the last call, without blocking. May raise :class:`LinkError`."""

    @abc.abstractmethod
    def _decode(self, raw: RawT) -> list[Reading]:
        """Readings carried by one raw unit; raises :class:`FrameError` when it fails a check."""

    @abc.abstractmethod
    def _encode_command(self, command: SteeringCommand) -> list[RawT]:
        """The raw units that carry ``command``."""

    @abc.abstractmethod
    def _send_raw(self, raw: RawT) -> None:
        """Transmit one raw unit. May raise :class:`LinkError`."""

    def _close(self) -> None:
        """Release the transport (override when there is one)."""

    def _encode_status(self, status: ControllerStatus) -> list[RawT]:
        """The raw units that carry ``status``; the default sends nothing (no status frame)."""
        return []

    # --- what a backend implements for the robot role ----------------------------------------

    def _decode_command(self, raw: RawT) -> list[SteeringCommand]:
        """Commands carried by one raw unit; raises :class:`FrameError` when it fails a check.

        The default rejects everything under ``"unsupported"`` (a link without a robot side).
        """
        raise FrameError("unsupported", f"{self.name} link has no robot side")

    def _encode_readings(self, readings: Sequence[Reading]) -> list[RawT]:
        """The raw units that carry ``readings``; raises :class:`LinkError` by default (no robot side)."""
        raise LinkError(f"{self.name} link has no robot side")

    # --- the shared part ----------------------------------------------------------------

    def _drain(self, decode: Callable[[RawT], list[ItemT]]) -> list[ItemT]:
        """Receive, decode and count; the common body of :meth:`poll` and :meth:`poll_commands`."""
        items: list[ItemT] = []
        self.rx_ticks += 1
        try:
            raws = list(self._receive_raw())
        except LinkError:
            self.rejected["link_error"] += 1
            return items
        self._tap("rx", raws)
        for raw in raws:
            try:
                decoded = decode(raw)
            except FrameError as error:
                self.rejected[error.reason] += 1
                continue
            for item in decoded:
                self.accepted[type(item).__name__] += 1
            items.extend(decoded)
        self._after_drain()
        return items

    def _after_drain(self) -> None:
        """After every poll: a secured link notes its receiver's freshness values (override)."""

    def _transmit(self, raws: Callable[[], list[RawT]]) -> bool:
        """Encode and send; False when nothing (or not everything) went out. Never raises.

        A value the codec cannot carry (``ValueError``: non-finite, outside the wire's
        range) is counted under ``"encode_error"`` and nothing is sent; a transport
        failure (:class:`LinkError`) under ``"send_error"``.
        """
        try:
            encoded = raws()
        except ValueError:
            self.rejected["encode_error"] += 1
            return False
        try:
            for raw in encoded:
                self._send_raw(raw)
                self._tap("tx", (raw,))
        except LinkError:
            self.rejected["send_error"] += 1
            return False
        return True

    def _tap(self, direction: str, raws: Iterable[Any]) -> None:
        tap = self.raw_tap
        if tap is not None:
            for raw in raws:
                tap(direction, raw)

    def poll_count(self) -> int:
        """:attr:`rx_ticks`, as the clock of the codecs' counter checks."""
        return self.rx_ticks

    def poll(self) -> list[Reading]:
        """Decode and check everything received since the last poll. Never raises for bad data."""
        return self._drain(self._decode)

    def send_command(self, command: SteeringCommand) -> bool:
        """Encode and send; returns False (and counts) when the transport failed."""
        ok = self._transmit(lambda: self._encode_command(command))
        self.sent += ok
        return ok

    def send_status(self, status: ControllerStatus) -> bool:
        """Send the controller status when the link has a status frame (CAN, binary serial).

        Returns False (and counts under ``"send_error"``) when the transport failed; True
        otherwise, also on links that carry no status. Never raises for a transport failure.
        """
        return self._transmit(lambda: self._encode_status(status))

    # --- the robot side (HIL bench, tests) --------------------------------------------------

    def poll_commands(self) -> list[SteeringCommand]:
        """Robot role: the commands received since the last call. Never raises for bad data."""
        return self._drain(self._decode_command)

    def send_readings(self, readings: Sequence[Reading]) -> bool:
        """Robot role: encode and send sensor readings; False (and counted) on a transport failure."""
        ok = self._transmit(lambda: self._encode_readings(readings))
        self.sent += ok
        return ok

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._close()

    def __enter__(self) -> Link[RawT]:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
