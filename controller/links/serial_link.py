"""The serial link (pyserial): one port with binary frames, or MaxBotix ASCII per sonar.

Two wirings (frames: :mod:`controller.codecs.serial_codec`). ``binary``: one port (``"main"``); the robot
sends SONAR and POSE frames, the controller COMMAND and STATUS frames. ``maxbotix``: one port per sonar
(``"left"``, ``"front"``, ``"right"``; MaxBotix ASCII, 9600 baud, sensor → controller only; ``model`` xl,
lv or hrlv, converted to cm on receipt; the link's ``sonar_floor_cm`` is the model's floor, or the
``floor`` option's) and a command port (``"cmd"``) that carries binary frames both
ways: POSE in, COMMAND and STATUS out.

Ports never block (:func:`open_port`): a write that cannot go out at once is a
:class:`~controller.errors.LinkError`, counted as ``"send_error"``. Any object with ``read(n)``,
``write(data)`` and ``close()`` works as a port (e.g. :class:`PtyMaster`, the other end of a pty, for
the robot side of a bench). Bytes may arrive split or merged: the deframers keep a partial frame for the
next poll, and report it as ``"truncated"`` when that poll brings no byte at all. Garbage is counted once
per run; a MaxBotix stream resynchronises on the next ``R``, a binary one on the next sync.

With a ``key`` the binary frames are secured (docs/SECURITY.md): only TYPE | 0x40 frames are sent and
taken, a plain frame is rejected as ``"unauthenticated"``. MaxBotix sonars cannot carry a MAC: a secured
``maxbotix`` link opens only with ``unauthenticated_sonars=True``, and their ranges are then not authenticated.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Final, Literal, Protocol

import serial

from controller.codecs import serial_codec as codec
from controller.codecs.common import CounterCheck, CounterSource, group_readings
from controller.errors import FrameError, LinkError
from controller.freshness import Freshness
from controller.link import ControllerStatus, Link, Role
from controller.messages import RANGE_MAX_CM, Reading, Sonar, SonarReading, SteeringCommand
from controller.security import Key

SerialFormat = Literal["binary", "maxbotix"]
MAIN: Final = "main"
CMD: Final = "cmd"
SONAR_PORTS: Final = {"left": Sonar.LEFT, "front": Sonar.FRONT, "right": Sonar.RIGHT}
BINARY_BAUD: Final = 115200
MAXBOTIX_BAUD: Final = 9600
_READ_CHUNK: Final = 4096
_MAX_READS: Final = 64
"""Reads per port per poll (bounds a poll against a port that never runs dry)."""


class Port(Protocol):
    """The part of ``serial.Serial`` the link uses."""

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes, /) -> int | None: ...

    def close(self) -> None: ...


@dataclass(frozen=True, slots=True)
class Chunk:
    """The serial link's raw unit: a frame, a reading or a framing error, with its port."""

    port: str
    data: bytes | codec.BinaryFrame | FrameError


class PtyMaster:
    """The master end of a pty as a :class:`Port` (non-blocking), for the robot side of a bench."""

    def __init__(self, fd: int) -> None:
        os.set_blocking(fd, False)
        self.fd = fd

    def read(self, size: int = 1) -> bytes:
        """Up to ``size`` bytes, b"" when none are waiting; raises :class:`LinkError` on an I/O error."""
        try:
            return os.read(self.fd, size)
        except BlockingIOError:
            return b""
        except OSError as error:
            raise LinkError(f"pty read failed: {error}") from error

    def write(self, data: bytes, /) -> int:
        """Write everything or raise :class:`LinkError`."""
        try:
            written = os.write(self.fd, data)
        except OSError as error:
            raise LinkError(f"pty write failed: {error}") from error
        if written != len(data):
            raise LinkError(f"pty took {written} of {len(data)} bytes")
        return written

    def close(self) -> None:
        os.close(self.fd)


def pty_pair() -> tuple[PtyMaster, str]:
    """A new pty: the master as a :class:`Port` and the slave's path (for ``serial:<path>``)."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.close(slave)
    return PtyMaster(master), path


def open_port(url: str, baud: int) -> serial.SerialBase:
    """``serial.serial_for_url`` without blocking; raises :class:`LinkError` when it cannot be opened.

    Any device name or pyserial URL (``/dev/ttyUSB0``, a pty path, ``loop://``, ``socket://host:port``, …),
    opened with ``timeout=0`` and ``write_timeout=0``: reads never block, and a write that cannot go out
    at once fails. ``loop://`` gets no write timeout: it emulates the baud rate's transmit time and
    would refuse every write with a timeout of 0; its buffer is in memory and never blocks.
    """
    write_timeout = None if url.startswith("loop://") else 0
    try:
        return serial.serial_for_url(url, baudrate=baud, timeout=0, write_timeout=write_timeout)
    except (serial.SerialException, OSError, ValueError) as error:
        raise LinkError(f"cannot open serial port {url!r}: {error}") from error


class SerialLink(Link[Chunk]):
    """Serial backend of :class:`~controller.link.Link` (see the module docstring)."""

    name = "serial"

    def __init__(
        self,
        ports: Mapping[str, Port],
        fmt: SerialFormat = "binary",
        role: Role = "controller",
        max_range_cm: int = codec.MAXBOTIX_MAX_CM,
        model: str = codec.DEFAULT_MAXBOTIX_MODEL,
        floor_cm: int | None = None,
        simulate_floor: bool = False,
        key: Key | None = None,
        freshness: Freshness | None = None,
        unauthenticated_sonars: bool = False,
    ) -> None:
        """Use already open ``ports``; raises ``ValueError`` when they do not fit ``fmt``, ``model`` is unknown,
        ``floor_cm`` is outside 0..765, or a secured MaxBotix link was not allowed its unauthenticated sonars.

        MaxBotix only: ``floor_cm`` overrides the model's floor as :attr:`sonar_floor_cm` (None: the model's);
        ``simulate_floor`` (robot role) sends readings as the model does, anything nearer than its floor as
        the floor (False: the ideal sensor, whole cm down to 0, the bench's default).
        """
        super().__init__(role)
        expected = {MAIN} if fmt == "binary" else {*SONAR_PORTS, CMD}
        if fmt not in ("binary", "maxbotix") or set(ports) != expected:
            raise ValueError(f"format {fmt!r} needs ports {sorted(expected)}, got {sorted(ports)}")
        self.format: SerialFormat = fmt
        self.ports = dict(ports)
        self.max_range_cm = max_range_cm
        spec = codec.maxbotix_model(model)
        self.model = spec.name
        """The MaxBotix family on the sonar ports (:data:`~controller.codecs.serial_codec.MAXBOTIX_MODELS`)."""
        if floor_cm is not None and (isinstance(floor_cm, bool) or not 0 <= floor_cm < codec.MAXBOTIX_MAX_CM):
            raise ValueError(f"floor must be whole cm in 0..{codec.MAXBOTIX_MAX_CM - 1}, got {floor_cm!r}")
        if fmt == "maxbotix":
            self.sonar_floor_cm = spec.floor_cm if floor_cm is None else floor_cm
        elif floor_cm is not None:
            raise ValueError("floor is a MaxBotix option: the binary frames carry whole cm of any sensor")
        self.simulate_floor = simulate_floor
        if key is not None and fmt == "maxbotix" and not unauthenticated_sonars:
            raise ValueError(
                "MaxBotix sonars send plain ASCII and cannot be authenticated: a secured maxbotix link needs "
                "unauthenticated_sonars=allow (its ranges are then unauthenticated; docs/SECURITY.md)"
            )
        self.key = key
        self.freshness = (freshness or Freshness()) if key is not None else None
        self.unauthenticated_sonars = key is not None and fmt == "maxbotix"
        """Secured, but the sonar ranges are not authenticated (allowed explicitly)."""
        """Robot role, MaxBotix: readings as the model sends them, floor included (False: the ideal sensor)."""
        self._frame_port = MAIN if fmt == "binary" else CMD
        self._binary = codec.BinaryDeframer(codec.MAX_PAYLOAD if key is None else codec.MAX_SECURED_PAYLOAD)
        self._ascii = {name: codec.MaxbotixDeframer() for name in SONAR_PORTS if fmt == "maxbotix"}
        self._seq_in: CounterCheck[int]
        if key is None:
            self._seq_in = CounterCheck(256, "seq", self.events, clock=self.poll_count)
        else:  # the secured frames' 32-bit freshness value: only newer values pass, never a resync
            self._seq_in = CounterCheck(codec.FV_MODULUS, "seq", self.events, clock=self.poll_count, confirm=False)
        if self.freshness is not None:
            for frame_type, value in self.freshness.restored_rx.items():
                self._seq_in.restore(frame_type, value)
        self._seq_out: CounterSource[int] = CounterSource(256)
        self.last_status: ControllerStatus | None = None
        """Robot role: the latest controller status received."""

    @classmethod
    def open(
        cls,
        urls: Mapping[str, str],
        fmt: SerialFormat = "binary",
        role: Role = "controller",
        baud: int | None = None,
        cmd_baud: int = BINARY_BAUD,
        model: str = codec.DEFAULT_MAXBOTIX_MODEL,
        floor_cm: int | None = None,
        key: Key | None = None,
        freshness: Freshness | None = None,
        unauthenticated_sonars: bool = False,
    ) -> SerialLink:
        """Open every port of ``urls`` (names as in :meth:`__init__`); raises :class:`LinkError`.

        ``baud`` defaults to 115200 for the binary port and 9600 for MaxBotix sonar ports;
        ``cmd_baud`` is the MaxBotix wiring's command port.
        """
        opened: dict[str, Port] = {}
        try:
            for name, url in urls.items():
                default = BINARY_BAUD if name == MAIN else MAXBOTIX_BAUD
                rate = cmd_baud if name == CMD else (baud or default)
                opened[name] = open_port(url, rate)
            return cls(
                opened,
                fmt,
                role,
                model=model,
                floor_cm=floor_cm,
                key=key,
                freshness=freshness,
                unauthenticated_sonars=unauthenticated_sonars,
            )
        except (LinkError, ValueError):
            for port in opened.values():
                port.close()
            raise

    # --- transport ----------------------------------------------------------------------------

    def _read_all(self, port: Port) -> bytes:
        data = bytearray()
        try:
            for _ in range(_MAX_READS):
                piece = port.read(_READ_CHUNK)
                if not piece:
                    break
                data += piece
        except (serial.SerialException, OSError) as error:
            raise LinkError(f"serial read failed: {error}") from error
        return bytes(data)

    def _receive_raw(self) -> Iterable[Chunk]:
        chunks = [Chunk(self._frame_port, item) for item in self._binary.feed(self._read_all(self._port()))]
        if self.role == "controller":
            for name, deframer in self._ascii.items():
                chunks.extend(Chunk(name, item) for item in deframer.feed(self._read_all(self.ports[name])))
        return chunks

    def _port(self) -> Port:
        return self.ports[self._frame_port]

    def _send_raw(self, raw: Chunk) -> None:
        if not isinstance(raw.data, bytes):
            raise LinkError("only bytes can be sent")
        try:
            written = self.ports[raw.port].write(raw.data)
        except (serial.SerialException, OSError) as error:
            raise LinkError(f"serial write failed: {error}") from error
        if written is not None and written != len(raw.data):
            raise LinkError(f"port {raw.port} took {written} of {len(raw.data)} bytes")

    def _close(self) -> None:
        if self.freshness is not None:
            self.freshness.close()
        for port in self.ports.values():
            port.close()

    def _after_drain(self) -> None:
        if self.freshness is not None:
            self.freshness.note_rx(self._seq_in.last_accepted())

    def _authentic(self, frame: codec.BinaryFrame) -> tuple[codec.BinaryFrame, int]:
        """The plain frame and its counter (SEQ, or the freshness value of a secured frame)."""
        if self.key is None:
            return frame, frame.seq
        return codec.authenticate_frame(frame, self.key)

    # --- controller role ----------------------------------------------------------------------

    def _decode(self, raw: Chunk) -> list[Reading]:
        item = raw.data
        if isinstance(item, FrameError):
            raise item
        if isinstance(item, bytes):
            range_cm = codec.parse_maxbotix(item, self.model)
            self.events["range_invalid"] += range_cm == RANGE_MAX_CM  # above what the model can send
            return [SonarReading(SONAR_PORTS[raw.port], range_cm)]
        item, counter = self._authentic(item)
        readings = codec.decode_sensor_frame(item, None)
        self._seq_in.check(item.type, counter)
        if item.type == codec.FrameType.SONAR:
            self.events["range_invalid"] += sum(
                1 for r in readings if isinstance(r, SonarReading) and r.range_cm == RANGE_MAX_CM
            )
        return readings

    def _encode_command(self, command: SteeringCommand) -> list[Chunk]:
        if self.freshness is None:
            return [Chunk(self._frame_port, codec.encode_command_frame(command))]
        fv = self.freshness.take_tx()
        return [Chunk(self._frame_port, codec.encode_command_frame(command, self.key, fv))]

    def _encode_status(self, status: ControllerStatus) -> list[Chunk]:
        if self.freshness is None:
            return [Chunk(self._frame_port, codec.encode_status_frame(status))]
        fv = self.freshness.current_tx()
        return [Chunk(self._frame_port, codec.encode_status_frame(status, self.key, fv))]

    # --- robot role ---------------------------------------------------------------------------

    def _decode_command(self, raw: Chunk) -> list[SteeringCommand]:
        item = raw.data
        if isinstance(item, FrameError):
            raise item
        if isinstance(item, bytes):
            raise FrameError("unexpected_type", "MaxBotix reading sent to the robot")
        item, counter = self._authentic(item)
        decoded = codec.decode_controller_frame(item, secured=self.key is not None)
        self._seq_in.check(item.type, counter)
        if isinstance(decoded, ControllerStatus):
            self.last_status = decoded
            self.events["status"] += 1
            return []
        return [decoded]

    def _encode_readings(self, readings: Sequence[Reading]) -> list[Chunk]:
        batch = group_readings(readings)
        if self.format == "maxbotix":
            chunks = [
                Chunk(name, codec.encode_maxbotix(value, self.max_range_cm, self.model, self.simulate_floor))
                for name, sonar in SONAR_PORTS.items()
                if (value := batch.ranges_cm[int(sonar)]) is not None
            ]
            _, seq = self._cycle_seqs()  # every cycle, sent or not (as below)
            if batch.position is not None or batch.heading is not None:
                chunks.append(Chunk(CMD, codec.encode_pose_frame(batch.position, batch.heading, seq, self.key)))
            return chunks
        # SEQ counts cycles, also for a frame not sent: a gap, not a pause, for a silent sensor
        seq_sonar, seq_pose = self._cycle_seqs()
        frames = codec.encode_sensor_frames(batch, seq_sonar, seq_pose, self.key)
        return [Chunk(MAIN, frame) for frame in frames]

    def _cycle_seqs(self) -> tuple[int, int]:
        """This cycle's SONAR and POSE counters: SEQ each (plain), or the sender's one freshness value."""
        if self.freshness is None:
            return self._seq_out.next(codec.FrameType.SONAR), self._seq_out.next(codec.FrameType.POSE)
        fv = self.freshness.take_tx()
        return fv, fv
