"""The CAN link (python-can): the frames of ``controller/pqlf.dbc`` on any python-can interface.

``can.Bus(interface=..., channel=..., bitrate=...)`` exactly as python-can takes them,
so SocketCAN, vendor interfaces and the in-process ``virtual`` bus (the default, and
what the tests and the HIL bench use) work unchanged. Each role installs receive
filters for the frames it expects (controller: sensor ids; robot: command and status
ids). Every poll drains the receive queue until it is empty (bounded per poll); frames
another node sends, which the filters drop, are counted as the event ``"foreign_id"`` and
never end the drain early (see :meth:`CanLink._read_one`). Sends never block — on
``virtual`` a receiver whose queue is full makes the send fail, which is counted as
``"send_error"``. Frames: :mod:`controller.codecs.can_codec`.

With a ``key`` the link is secured (docs/SECURITY.md): it sends and takes only the CAN FD ``*_SEC`` frames,
rejects every plain frame as ``"unauthenticated"`` (its filters let them in to count them), and keeps its
freshness values in a :class:`~controller.freshness.Freshness` (a file when given one).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, Final

import can

from controller.codecs import can_codec as codec
from controller.codecs.common import group_readings
from controller.errors import LinkError
from controller.freshness import Freshness
from controller.link import ControllerStatus, Link, Role
from controller.messages import Reading, SteeringCommand
from controller.security import Key

DEFAULT_INTERFACE: Final = "virtual"
DEFAULT_BITRATE: Final = 500_000
VIRTUAL_QUEUE: Final = 1024
"""Receive queue of a ``virtual`` bus: large enough for many ticks, small enough to notice a dead peer."""
MAX_FRAMES_PER_POLL: Final = 4096


def _filters(role: Role, secured: bool = False) -> list[dict[str, Any]]:
    """The role's frame ids; a secured link also lets in their plain ids, to reject and count them."""
    names = list(codec.SENSOR_FRAMES if role == "controller" else codec.CONTROLLER_FRAMES)
    if secured:
        names += [name + codec.SECURED_SUFFIX for name in names]
    return [{"can_id": codec.frame_id(name), "can_mask": 0x7FF, "extended": False} for name in names]


class CanLink(Link[can.Message]):
    """CAN backend of :class:`~controller.link.Link` (see the module docstring)."""

    name = "can"

    def __init__(
        self, bus: can.BusABC, role: Role = "controller", key: Key | None = None, freshness: Freshness | None = None
    ) -> None:
        """Use an open ``bus`` (the link owns it and shuts it down on close); secured with ``key``.

        ``freshness`` (secured only) restores and keeps this end's freshness values; None: in memory.
        """
        super().__init__(role)
        self.bus = bus
        self.key = key
        self.freshness = (freshness or Freshness()) if key is not None else None
        self._sensors = codec.CanSensorDecoder(self.events, clock=self.poll_count, key=key)
        self._commands = codec.CanCommandDecoder(self.events, clock=self.poll_count, key=key)
        self._encoder = codec.CanSensorEncoder(key)
        if self.freshness is not None:
            receiver = self._sensors if role == "controller" else self._commands
            for frame_id, value in self.freshness.restored_rx.items():
                receiver.counters.restore(frame_id, value)
        self.last_status: ControllerStatus | None = None
        """Robot role: the latest controller status received."""

    @classmethod
    def open(
        cls,
        interface: str = DEFAULT_INTERFACE,
        channel: str = "bench",
        bitrate: int | None = DEFAULT_BITRATE,
        role: Role = "controller",
        filtered: bool = True,
        key: Key | None = None,
        freshness: Freshness | None = None,
        **bus_options: Any,
    ) -> CanLink:
        """Open ``can.Bus(interface=..., channel=..., bitrate=...)``; raises :class:`LinkError`.

        ``filtered`` installs the role's receive filters (turn off to see every frame on a
        shared bus counted as ``"unknown_id"``); ``bus_options`` go to ``can.Bus`` as they are. With
        ``key`` the bus is opened for CAN FD (``fd=True``) and the link is secured.
        """
        if role not in ("controller", "robot"):
            raise ValueError(f"role must be 'controller' or 'robot', got {role!r}")
        options = dict(bus_options)
        if interface == "virtual":
            options.setdefault("rx_queue_size", VIRTUAL_QUEUE)
        if bitrate is not None:
            options["bitrate"] = bitrate
        if filtered:
            options.setdefault("can_filters", _filters(role, secured=key is not None))
        if key is not None:
            options.setdefault("fd", True)
        try:
            bus = can.Bus(interface=interface, channel=channel, **options)
        except (can.CanError, OSError, ValueError, ImportError) as error:
            raise LinkError(f"cannot open CAN {interface}:{channel}: {error}") from error
        return cls(bus, role, key, freshness)

    # --- transport ----------------------------------------------------------------------------

    def _receive_raw(self) -> Iterable[can.Message]:
        frames = []
        try:
            for _ in range(MAX_FRAMES_PER_POLL):
                message, passed = self._read_one()
                if message is None:
                    break
                if passed:
                    frames.append(message)
                else:
                    self.events["foreign_id"] += 1
        except can.CanError as error:
            raise LinkError(f"CAN receive failed: {error}") from error
        return frames

    def _read_one(self) -> tuple[can.Message | None, bool]:
        """The next waiting frame (None: the queue is empty) and whether it passes the bus's filters.

        ``bus.recv(timeout=0)`` cannot be used to drain: it answers None both for an empty queue
        and for a frame its software filter dropped (``virtual`` and other interfaces without
        hardware filters), so another node's traffic would end the drain early and leave our
        frames queued for later ticks. python-can's own primitives tell the two apart: this is
        ``BusABC.recv`` without its retry loop. Interfaces that filter in the kernel or the
        adapter (SocketCAN) report ``already_filtered`` and never show us foreign frames.
        """
        message, already_filtered = self.bus._recv_internal(timeout=0)
        return message, message is not None and (already_filtered or self.bus._matches_filters(message))

    def _send_raw(self, raw: can.Message) -> None:
        try:
            self.bus.send(raw, timeout=0)
        except can.CanError as error:
            raise LinkError(f"CAN send failed: {error}") from error

    def _close(self) -> None:
        if self.freshness is not None:
            self.freshness.close()
        self.bus.shutdown()

    @staticmethod
    def _message(frame: tuple[int, bytes]) -> can.Message:
        frame_id, data = frame
        return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, is_fd=len(data) > 8)

    def _after_drain(self) -> None:
        if self.freshness is not None:
            receiver = self._sensors if self.role == "controller" else self._commands
            self.freshness.note_rx(receiver.counters.last_accepted())

    # --- controller role ----------------------------------------------------------------------

    def _decode(self, raw: can.Message) -> list[Reading]:
        if not (raw.is_extended_id or raw.is_remote_frame or raw.is_error_frame):  # the usual data frame
            return self._sensors.decode(raw.arbitration_id, raw.data)
        return self._sensors.decode(
            raw.arbitration_id,
            raw.data,
            is_extended=raw.is_extended_id,
            is_remote=raw.is_remote_frame,
            is_error=raw.is_error_frame,
        )

    def _encode_command(self, command: SteeringCommand) -> list[can.Message]:
        if self.freshness is None:
            return [self._message(codec.encode_command(command))]
        return [self._message(codec.encode_command(command, self.key, self.freshness.take_tx()))]

    def _encode_status(self, status: ControllerStatus) -> list[can.Message]:
        if self.freshness is None:
            return [self._message(codec.encode_status(status))]
        return [self._message(codec.encode_status(status, self.key, self.freshness.current_tx()))]

    # --- robot role ---------------------------------------------------------------------------

    def _decode_command(self, raw: can.Message) -> list[SteeringCommand]:
        decoded = self._commands.decode(
            raw.arbitration_id,
            raw.data,
            is_extended=raw.is_extended_id,
            is_remote=raw.is_remote_frame,
            is_error=raw.is_error_frame,
        )
        if isinstance(decoded, ControllerStatus):
            self.last_status = decoded
            self.events["status"] += 1
            return []
        return [decoded]

    def _encode_readings(self, readings: Sequence[Reading]) -> list[can.Message]:
        if self.freshness is not None:
            self._encoder.cycle = self.freshness.take_tx()
        return [self._message(frame) for frame in self._encoder.encode(group_readings(readings))]
