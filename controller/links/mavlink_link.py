"""The MAVLink link (pymavlink): any ``mavutil.mavlink_connection`` URL, MAVLink 2, ``common`` dialect.

Each connection gets a MAVLink 2 ``common`` parser of its own (:func:`connect`): pymavlink's module-wide
dialect and its protocol auto-switching are left alone, so two links in one process do not disturb each
other. Every poll drains what is waiting, bounded per poll, and cuts it into messages with
:class:`~controller.links.mavlink_framing.MavlinkFramer`: on UDP each datagram on its own, from the one
peer address (:mod:`controller.links.udp_peer`); on a stream (serial, TCP) byte reads. The raw unit is
one pymavlink message object, sent with ``connection.mav.send`` (on UDP: one datagram per message).
Messages: :mod:`controller.codecs.mavlink_codec`.

HEARTBEAT both ways: each end sends one with its first output and then every ``heartbeat_every`` outputs
(commands or reading batches; 10 = 1 Hz at 100 ms). The controller's heartbeat carries ``custom_mode`` =
mode | class << 8 of its latest command and ``MAV_STATE_CRITICAL`` while the latest status has faults.

With a key (``MavlinkLink.open(..., key=Key)``) the link is signed, both ways and without fallback:
pymavlink signs every frame out, and every frame in is verified before pymavlink's parser (which then
holds no key) decodes it; unsigned and badly signed frames are rejected and counted, never acted on, and
never make a UDP address the peer (:mod:`controller.links.mavlink_signing`).
"""

from __future__ import annotations

import socket
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Final

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from controller.codecs import mavlink_codec as codec
from controller.codecs.common import group_readings
from controller.errors import LinkError
from controller.link import ControllerStatus, FaultFlag, Link, Role
from controller.links.mavlink_framing import MavlinkFramer
from controller.links.mavlink_signing import MavlinkSigning
from controller.links.udp_peer import UdpPeer
from controller.messages import Reading, SteeringCommand
from controller.security import Key

CONTROLLER_COMPONENT: Final = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
ROBOT_COMPONENT: Final = mavlink2.MAV_COMP_ID_AUTOPILOT1
DEFAULT_SYSID: Final = 1
HEARTBEAT_EVERY: Final = 10
MAX_DATAGRAMS_PER_POLL: Final = 4096
UDP_MAX_DATAGRAM: Final = 65535
MAX_READS_PER_POLL: Final = 64
STREAM_READ: Final = 4096
"""Bytes per read of a stream connection (serial, TCP); at most this many reads per poll."""


def connect(url: str, sysid: int, compid: int, baud: int = 115200) -> Any:
    """A pymavlink connection with its own MAVLink 2 parser; raises :class:`LinkError` when it fails."""
    try:
        connection = mavutil.mavlink_connection(url, baud=baud, source_system=sysid, source_component=compid)
    except (OSError, ValueError) as error:
        raise LinkError(f"cannot open MAVLink connection {url!r}: {error}") from error
    connection.mav = mavlink2.MAVLink(connection, srcSystem=sysid, srcComponent=compid)
    connection.mav.robust_parsing = True
    connection.WIRE_PROTOCOL_VERSION = "2.0"
    connection.first_byte = False  # no auto-switching of pymavlink's global dialect
    return connection


def _keyless_parser(connection: Any) -> Any:
    """A MAVLink 2 parser beside ``connection``'s: no secret key, so pymavlink checks no signature (ours does)."""
    parser = mavlink2.MAVLink(None, srcSystem=connection.mav.srcSystem, srcComponent=connection.mav.srcComponent)
    parser.robust_parsing = True
    return parser


def _udp_peer(connection: Any) -> UdpPeer | None:
    """For a UDP connection, the peer that replaces pymavlink's client list (and writes to it only)."""
    if not isinstance(connection, mavutil.mavudp):
        return None
    fixed = None
    if not (connection.udp_server or connection.broadcast):
        host, port = connection.destination_addr
        fixed = (socket.gethostbyname(host), int(port))
    peer = UdpPeer(connection.port, fixed)
    connection.mav.file = peer  # MAVLink.send writes through the peer, not through mavudp.write
    return peer


class MavlinkLink(Link[Any]):
    """MAVLink backend of :class:`~controller.link.Link` (see the module docstring).

    Defaults: the controller is system 1, component 191 (onboard computer), the robot (autopilot)
    system 1, component 1; each accepts only the peer's system id (default 1) and counts everything
    else as ``"foreign_sysid"``. For UDP, the listening end (``udpin:``) can answer only after it heard
    from the other end (``udpout:``). ``signing``: sign and verify every frame (see :meth:`open`).
    """

    name = "mavlink"

    def __init__(
        self,
        connection: Any,
        role: Role = "controller",
        peer_sysid: int | None = DEFAULT_SYSID,
        peer_compid: int | None = None,
        position: codec.PositionSource = "local",
        origin: codec.GeoOrigin | None = None,
        period_ms: int = codec.DEFAULT_PERIOD_MS,
        heartbeat_every: int = HEARTBEAT_EVERY,
        signing: MavlinkSigning | None = None,
    ) -> None:
        """Use an open pymavlink ``connection`` (see :func:`connect`); the link closes it.

        ``signing`` must already sign ``connection``'s output (:meth:`MavlinkSigning.setup`).
        """
        super().__init__(role)
        if heartbeat_every < 1:
            raise ValueError(f"heartbeat_every must be at least 1, got {heartbeat_every}")
        self.connection = connection
        self.peer_sysid = peer_sysid
        default_comp = ROBOT_COMPONENT if role == "controller" else CONTROLLER_COMPONENT
        self.peer_compid = default_comp if peer_compid is None else peer_compid
        self.position: codec.PositionSource = position
        self.origin = origin
        self.period_ms = period_ms
        self.heartbeat_every = heartbeat_every
        self._sensors = codec.MavlinkSensorDecoder(
            peer_sysid, position, origin, self.events, period_ms=period_ms, clock=self.poll_count
        )
        own = int(connection.mav.srcSystem)
        self._commands = codec.MavlinkCommandDecoder(peer_sysid, own, period_ms, self.events)
        self._outputs = 0
        self._status: ControllerStatus | None = None
        self.signing = signing
        self.key = None if signing is None else signing.key
        parser = connection.mav if signing is None else _keyless_parser(connection)
        self._framer = MavlinkFramer(parser, signing)
        self._udp = _udp_peer(connection)

    @property
    def peer_address(self) -> tuple[str, int] | None:
        """UDP: the one address outputs go to and datagrams are taken from (None: not known yet, or no UDP)."""
        return None if self._udp is None else self._udp.address

    @property
    def controller_mode(self) -> int | None:
        """Robot role: ``custom_mode`` of the controller's latest HEARTBEAT (mode | class << 8)."""
        return self._commands.controller_mode

    @classmethod
    def open(
        cls,
        url: str,
        role: Role = "controller",
        sysid: int = DEFAULT_SYSID,
        compid: int | None = None,
        peer: int | None = DEFAULT_SYSID,
        baud: int = 115200,
        key: Key | None = None,
        freshness: Path | None = None,
        **options: Any,
    ) -> MavlinkLink:
        """Connect to ``url`` as (``sysid``, ``compid``); raises :class:`LinkError` or ``ValueError``.

        ``key``: MAVLink 2 signing with that link key (secret, link id and timestamps:
        :mod:`controller.links.mavlink_signing`); every unsigned or badly signed frame is then rejected.
        ``freshness``: a file that keeps the signing timestamps across restarts (with ``key`` only; None
        starts from the wall clock).
        """
        if role not in ("controller", "robot"):
            raise ValueError(f"role must be 'controller' or 'robot', got {role!r}")
        component = (
            compid if compid is not None else (CONTROLLER_COMPONENT if role == "controller" else ROBOT_COMPONENT)
        )
        if freshness is not None and key is None:
            raise ValueError("a MAVLink freshness file needs a key (signing)")
        connection = connect(url, sysid, component, baud)
        try:
            signing = None if key is None else MavlinkSigning(key, (sysid, component), freshness)
            if signing is not None:
                signing.setup(connection, role)
            return cls(connection, role, peer, signing=signing, **options)
        except OSError as error:  # an unreadable freshness file
            connection.close()
            raise LinkError(f"cannot open MAVLink freshness file {freshness}: {error}") from error
        except ValueError:
            connection.close()
            raise
        except TypeError as error:  # an option the link does not take
            connection.close()
            raise ValueError(f"bad MAVLink link option: {error}") from error

    # --- transport ----------------------------------------------------------------------------

    def _receive_raw(self) -> Iterable[Any]:
        try:
            messages = self._receive_datagrams(self._udp) if self._udp is not None else self._receive_stream()
        except OSError as error:
            raise LinkError(f"MAVLink receive failed: {error}") from error
        for message in messages:
            if isinstance(message, mavlink2.MAVLink_bad_data):
                self.events["dropped_bytes"] += len(message.data)
        if self.signing is not None:
            errors = self.signing.save_errors
            self.signing.end_poll()
            if self.signing.save_errors > errors:
                self.events["freshness_save_error"] += self.signing.save_errors - errors
        return messages

    def _receive_datagrams(self, peer: UdpPeer) -> list[Any]:
        """Every datagram waiting, each parsed on its own; the foreign addresses' ones dropped and counted."""
        messages: list[Any] = []
        sock = self.connection.port
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, address = sock.recvfrom(UDP_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP for an earlier send; more datagrams may be waiting
                continue
            if not peer.admits(address):
                self.events["foreign_address"] += 1
                continue
            found = self._framer.datagram(data)
            if any(self._from_peer(message) for message in found) and peer.heard(address):
                self.events["peer_address"] += 1
            messages += found
        peer.end_poll()
        return messages

    def _receive_stream(self) -> list[Any]:
        """What a serial or TCP connection has waiting, framed with a bounded resync."""
        messages: list[Any] = []
        for _ in range(MAX_READS_PER_POLL):
            data = self.connection.recv(STREAM_READ)
            if not data:
                break
            messages += self._framer.feed(bytes(data))
        return messages

    def _from_peer(self, message: Any) -> bool:
        """A decoded message from the peer's system (what lets a UDP address become the peer)."""
        if isinstance(message, mavlink2.MAVLink_bad_data | mavlink2.MAVLink_unknown):
            return False
        return self.peer_sysid is None or message.get_srcSystem() == self.peer_sysid

    def _send_raw(self, raw: Any) -> None:
        try:
            if self.signing is not None:  # the timestamp follows the clock and is reserved on disk first
                self.signing.before_send(self.connection.mav)
            self.connection.mav.send(raw)
        except (OSError, ValueError) as error:
            raise LinkError(f"MAVLink send failed: {error}") from error

    def _close(self) -> None:
        try:
            if self.signing is not None:
                self.signing.close()
        except OSError:
            self.events["freshness_save_error"] += 1
        finally:
            self.connection.close()

    def _heartbeat_due(self) -> bool:
        due = self._outputs % self.heartbeat_every == 0
        self._outputs += 1
        return due

    # --- controller role ----------------------------------------------------------------------

    def _decode(self, raw: Any) -> list[Reading]:
        return self._sensors.decode(raw)

    def _encode_command(self, command: SteeringCommand) -> list[Any]:
        messages = [codec.encode_command(command, self.peer_sysid or 0, self.peer_compid, self.period_ms)]
        if self._heartbeat_due():
            critical = self._status is not None and self._status.faults != FaultFlag.NONE
            custom = int(command.mode) | command.class_id << 8
            messages.insert(0, codec.heartbeat("controller", custom, critical))
        return messages

    def _encode_status(self, status: ControllerStatus) -> list[Any]:
        """MAVLink has no status frame of ours: the status goes into the next HEARTBEAT."""
        self._status = status
        return []

    # --- robot role ---------------------------------------------------------------------------

    def _decode_command(self, raw: Any) -> list[SteeringCommand]:
        return self._commands.decode(raw)

    def _encode_readings(self, readings: Sequence[Reading]) -> list[Any]:
        batch = group_readings(readings)
        time_ms = self._outputs * self.period_ms
        messages = codec.encode_sensor_messages(batch, time_ms, self.position, self.origin)
        if self._heartbeat_due():
            messages.insert(0, codec.heartbeat("robot"))
        return messages
