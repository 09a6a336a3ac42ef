"""One interface for every link (serial, CAN, MAVLink, replay), after python-can's ``BusABC``.

A backend implements only the raw primitives: :meth:`Link._receive_raw` (what
arrived since the last call, without blocking) and :meth:`Link._send_raw`.
The shared :meth:`Link.poll` owns decoding, the frame checks and the counters,
once for everyone: a frame that fails its checks raises :class:`FrameError`
inside the codec, is counted under its reason here, and never reaches the
controller. Nothing in :meth:`poll` or :meth:`send_command` raises for bad
data; transport failures are counted under ``"link_error"``.
"""

from __future__ import annotations

import abc
from collections import Counter
from collections.abc import Iterable
from typing import Generic, TypeVar

from controller.errors import FrameError, LinkError
from controller.messages import Reading, SteeringCommand

RawT = TypeVar("RawT")


class Link(abc.ABC, Generic[RawT]):
    """Base of every link. ``RawT`` is the backend's unit of transport (bytes, ``can.Message``, ...)."""

    name: str = "link"

    def __init__(self) -> None:
        self.rejected: Counter[str] = Counter()
        """Frames rejected, by reason."""
        self.accepted: Counter[str] = Counter()
        """Frames accepted, by kind."""
        self.sent = 0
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

    # --- the shared part ----------------------------------------------------------------

    def poll(self) -> list[Reading]:
        """Decode and check everything received since the last poll. Never raises for bad data."""
        readings: list[Reading] = []
        try:
            raws = list(self._receive_raw())
        except LinkError:
            self.rejected["link_error"] += 1
            return readings
        for raw in raws:
            try:
                decoded = self._decode(raw)
            except FrameError as error:
                self.rejected[error.reason] += 1
                continue
            for reading in decoded:
                self.accepted[type(reading).__name__] += 1
            readings.extend(decoded)
        return readings

    def send_command(self, command: SteeringCommand) -> bool:
        """Encode and send; returns False (and counts) when the transport failed."""
        try:
            for raw in self._encode_command(command):
                self._send_raw(raw)
        except LinkError:
            self.rejected["send_error"] += 1
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._close()

    def __enter__(self) -> Link[RawT]:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
