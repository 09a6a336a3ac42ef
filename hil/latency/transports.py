"""The real link classes over in-memory transports: no I/O wait, everything the link itself does.

``memory_end`` gives ``CanLink``, ``SerialLink`` or ``MavlinkLink`` on :class:`MemoryBus`,
:class:`MemoryPort` or :class:`MemoryMavfile`; the ``none`` link is ``controller.replay.MemoryLink``
(the in-memory queues the replay tests use) fed the readings as objects. The robot end of the same
link class pre-encodes every tick (:func:`encode_stream`) before any timing starts.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import can
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from controller.link import Link, Role
from controller.messages import (
    Reading,
    SteeringCommand,
)
from hil.latency.config import DEFAULT_LINKS, NO_CODEC

# --- links: the real link classes over in-memory transports ---------------------------------------


class MemoryBus(can.BusABC):
    """A python-can bus in memory: ``recv`` pops what :meth:`feed` queued, ``send`` keeps or counts.

    The controller's :class:`~controller.links.CanLink` runs on it unchanged (receive,
    decoding, checks, counters), minus the ``virtual`` bus's thread-safe queue and copy.
    """

    def __init__(self, keep: bool = False) -> None:
        super().__init__(channel="memory")
        self._rx: deque[can.Message] = deque()
        self.keep = keep
        self.sent: list[can.Message] = []
        self.sent_count = 0

    def feed(self, units: Sequence[can.Message]) -> None:
        self._rx.extend(units)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self._rx.popleft() if self._rx else None), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent_count += 1
        if self.keep:
            self.sent.append(msg)

    def take(self) -> list[can.Message]:
        taken, self.sent = self.sent, []
        return taken


class _SentBytes:
    """What the byte transports share: bytes fed in, writes counted (and kept when asked), taken as one unit."""

    def __init__(self, keep: bool = False) -> None:
        self._rx = b""
        self.keep = keep
        self.sent: list[bytes] = []
        self.sent_count = 0

    def feed(self, units: Sequence[bytes]) -> None:
        self._rx += b"".join(units)

    def write(self, data: bytes, /) -> int:
        self.sent_count += 1
        if self.keep:
            self.sent.append(bytes(data))
        return len(data)

    def take(self) -> list[bytes]:
        taken, self.sent = self.sent, []
        return [b"".join(taken)] if taken else []

    def close(self) -> None:
        """Nothing to release."""


class MemoryPort(_SentBytes):
    """A serial :class:`~controller.links.serial_link.Port` in memory (``read`` never blocks)."""

    def read(self, size: int = 1) -> bytes:
        data, self._rx = self._rx[:size], self._rx[size:]
        return data


class MemoryMavfile(_SentBytes, mavutil.mavfile):  # type: ignore[misc]
    """A pymavlink connection in memory: ``MavlinkLink``'s stream path (its own framer), no socket.

    Set up the way ``controller.links.mavlink_link.connect`` sets up a real one: its own
    MAVLink 2 ``common`` parser, robust parsing, no dialect auto-switching. (A UDP link parses
    each datagram on its own; the framing work per message is the same.)
    """

    def __init__(self, sysid: int, compid: int, keep: bool = False) -> None:
        mavutil.mavfile.__init__(self, None, "memory", source_system=sysid, source_component=compid, input=False)
        _SentBytes.__init__(self, keep)
        self.mav = mavlink2.MAVLink(self, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.WIRE_PROTOCOL_VERSION = "2.0"
        self.first_byte = False

    def recv(self, n: int | None = None) -> bytes:
        if n is None:
            data, self._rx = self._rx, b""
        else:
            data, self._rx = self._rx[:n], self._rx[n:]
        return data


class ReadingInjector:
    """The ``none`` link's transport: each tick's readings go straight into a ``MemoryLink``."""

    def __init__(self, link: Any) -> None:
        self._inject = link.inject

    def feed(self, units: Sequence[Reading]) -> None:
        self._inject(*units)

    def take(self) -> list[Any]:
        return []


def _no_frame(command: SteeringCommand) -> bytes:
    return b""


Transport = MemoryBus | MemoryPort | MemoryMavfile | ReadingInjector


def memory_end(name: str, role: Role, keep: bool = False) -> tuple[Link[Any], Transport]:
    """The real link class ``name`` (can, serial, mavlink) as ``role``, on a fresh in-memory transport."""
    from controller.links import CanLink, MavlinkLink, SerialLink

    if name == "can":
        bus = MemoryBus(keep)
        return CanLink(bus, role), bus
    if name == "serial":
        port = MemoryPort(keep)
        return SerialLink({"main": port}, "binary", role), port
    if name == "mavlink":
        from controller.links.mavlink_link import CONTROLLER_COMPONENT, DEFAULT_SYSID, ROBOT_COMPONENT

        compid = CONTROLLER_COMPONENT if role == "controller" else ROBOT_COMPONENT
        connection = MemoryMavfile(DEFAULT_SYSID, compid, keep)
        return MavlinkLink(connection, role), connection
    if name == NO_CODEC:
        from controller.replay import MemoryLink

        memory = MemoryLink(command_encoder=_no_frame)
        return memory, ReadingInjector(memory)
    raise ValueError(f"unknown link {name!r}; choose from {', '.join(DEFAULT_LINKS)}")


def encode_stream(name: str, stream: Sequence[Sequence[Reading]]) -> list[list[Any]]:
    """Every tick's readings as the robot end of link ``name`` puts them on the wire (frames or bytes).

    Raises ``RuntimeError`` when the robot end refuses a batch (a bench bug, never expected).
    """
    if name == NO_CODEC:
        return [list(readings) for readings in stream]
    robot, transport = memory_end(name, "robot", keep=True)
    ticks = []
    try:
        for k, readings in enumerate(stream):
            if not robot.send_readings(list(readings)):
                raise RuntimeError(f"{name} robot end refused tick {k}: {dict(robot.rejected)}")
            ticks.append(transport.take())
    finally:
        robot.close()
    return ticks
