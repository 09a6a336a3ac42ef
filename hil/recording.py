"""CAN recording with python-can's logger, and replaying a recording into a controller.

:class:`CanTap` is a third bus on the bench's ``virtual`` channel: it hears every frame
both ends send, in the order they were sent. In lockstep it is drained synchronously
and every frame is stamped with the *simulated* time (sensor frames of tick k at
``k·period + (i + 1) µs``, the controller's frames of tick k at ``k·period + period/2 +
i µs``: never on a tick boundary, which a log's time rounding could move across), so
the same run gives a byte-identical ``.blf``. In real time a ``can.Notifier`` feeds
the logger with the bus's own timestamps. The file is written under a temporary name
in the target folder and renamed at the end (a reader never sees half a log).

:func:`replay_can_log` feeds the sensor frames of a recording, tick by tick
(tick = ⌊timestamp / period⌋), to a fresh controller over a fresh ``virtual`` bus on a
simulated clock, and returns the command frames it sends, to compare with the recorded
ones (:func:`recorded_commands`).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, Final

import can

from controller.codecs import can_codec
from controller.files import give_umask_mode
from controller.loop import Controller, ControllerConfig, SimulatedClock, run_loop
from controller.policies import Policy
from controller.trace import Trace
from hil.wire.ends import open_can_pair

RECORD_SUFFIXES: Final = (".blf", ".asc")
SENSOR_IDS: Final = frozenset(can_codec.frame_id(name) for name in can_codec.SENSOR_FRAMES)
COMMAND_ID: Final = can_codec.frame_id(can_codec.STEERING_CMD)
_US: Final = 1e-6


def check_record_path(path: str | os.PathLike[str]) -> Path:
    """``path`` if it ends in .blf or .asc; raises ``ValueError`` otherwise."""
    target = Path(path)
    if target.suffix.lower() not in RECORD_SUFFIXES:
        raise ValueError(f"CAN recordings are .blf or .asc files, got {target.name!r}")
    return target


class CanTap:
    """Listens on a ``virtual`` channel and writes what it hears with ``can.Logger``."""

    def __init__(self, channel: str, path: str | os.PathLike[str], realtime: bool = False) -> None:
        self.path = check_record_path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=self.path.suffix, dir=self.path.parent)
        os.close(fd)
        self._tmp = Path(tmp)
        self.bus = can.Bus(interface="virtual", channel=channel, rx_queue_size=0)
        self.writer: Any = can.Logger(str(self._tmp))
        self.frames = 0
        self._notifier = can.Notifier(self.bus, [self.writer]) if realtime else None
        self._closed = False

    def drain(self, t_s: float) -> int:
        """Lockstep: write every frame heard since the last drain, stamped ``t_s + i µs``."""
        count = 0
        while (message := self.bus.recv(timeout=0)) is not None:
            message.timestamp = round(t_s + count * _US, 6)
            message.channel = None  # the logger's own channel 1, not the bench's channel name
            self.writer.on_message_received(message)
            count += 1
        self.frames += count
        return count

    def close(self, keep: bool = True) -> Path | None:
        """Stop, flush and rename into place (``keep``), or throw the recording away."""
        if self._closed:
            return self.path if keep else None
        self._closed = True
        if self._notifier is not None:
            self._notifier.stop()
        self.bus.shutdown()
        self.writer.stop()
        if keep:
            give_umask_mode(self._tmp)
            os.replace(self._tmp, self.path)
            return self.path
        self._tmp.unlink(missing_ok=True)
        return None


def read_log(path: str | os.PathLike[str]) -> list[can.Message]:
    """Every message of a ``.blf`` or ``.asc`` recording."""
    with can.LogReader(str(check_record_path(path))) as reader:
        return list(reader)


def recorded_commands(messages: list[can.Message]) -> list[bytes]:
    """The STEERING_CMD frames' data, in order."""
    return [bytes(m.data) for m in messages if m.arbitration_id == COMMAND_ID]


def sensor_frames_by_tick(messages: list[can.Message], period_ns: int) -> dict[int, list[can.Message]]:
    """Robot→controller frames grouped by tick (⌊timestamp / period⌋)."""
    ticks: dict[int, list[can.Message]] = {}
    for message in messages:
        if message.arbitration_id in SENSOR_IDS:
            tick = int(round(message.timestamp * 1e9) // period_ns)
            ticks.setdefault(tick, []).append(message)
    return ticks


def replay_can_log(
    path: str | os.PathLike[str], policy: Policy, config: ControllerConfig, trace: Trace | None = None
) -> list[bytes]:
    """Replay a recording into a fresh controller (lockstep); returns its command frames' data."""
    messages = read_log(path)
    frames = sensor_frames_by_tick(messages, config.period_ns)
    ticks = len(recorded_commands(messages)) - 1  # the last one is the shutdown STOP
    with open_can_pair() as pair:
        feeder = can.Bus(interface="virtual", channel=pair.controller_url.split(":", 2)[2], rx_queue_size=0)
        pair.robot.close()  # the feeder is the robot now: raw frames as recorded
        try:
            controller = Controller(pair.controller, policy, config, trace)

            def feed(tick: int) -> None:
                for message in frames.get(tick, ()):
                    feeder.send(
                        can.Message(
                            arbitration_id=message.arbitration_id,
                            data=bytes(message.data),
                            is_extended_id=message.is_extended_id,
                        )
                    )

            clock = SimulatedClock(0, lambda now_ns: feed(now_ns // config.period_ns))
            feed(0)
            run_loop(controller, clock, max_ticks=max(ticks, 0))
            controller.shutdown(clock.now_ns())
            out = []
            while (message := feeder.recv(timeout=0)) is not None:
                if message.arbitration_id == COMMAND_ID:
                    out.append(bytes(message.data))
            return out
        finally:
            feeder.shutdown()
