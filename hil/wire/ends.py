"""The wires of the bench: both ends of a CAN, serial or MAVLink link, opened through ``controller.links``.

* ``can``: python-can ``virtual`` on a channel of its own (one process).
* ``serial``: a pty pair from ``os.openpty()``; the controller opens the slave by its
  path (``serial:/dev/pts/N``), the robot end is the master (``PtyMaster``).
* ``mavlink``: UDP on 127.0.0.1 only; the controller listens (``udpin:``), the robot
  sends to it (``udpout:``).

A pty hands bytes over through the kernel's flip buffer, a little later than the write
returns, and UDP on loopback may be delivered by the kernel's softirq thread after the
send returns; :meth:`LinkPair.wait_sensors` and :meth:`LinkPair.wait_commands` wait
(bounded) until what was sent is readable at the other end (pty: FIONREAD counts the
bytes; UDP: the socket turns readable, then a short settle for the datagrams behind the
first), so lockstep stays deterministic. CAN ``virtual`` delivers during the send.
"""

from __future__ import annotations

import fcntl
import itertools
import os
import select
import socket
import struct
import termios
import time
import tty
from dataclasses import dataclass, field
from typing import Any, Final

import can

from controller.link import Link
from controller.links import FV_MEMORY, SerialLink, open_link
from controller.links.serial_link import PtyMaster
from controller.security import Key
from hil.wire.faults import ForeignNode
from hil.wire.units import RawDatagram

LINK_KINDS: Final = ("can", "serial", "mavlink")
LOOPBACK: Final = "127.0.0.1"
WAIT_LIMIT_S: Final = 1.0
"""Longest wait for bytes in flight on a pty (never reached unless the far end is gone)."""
UDP_SETTLE_S: Final = 200e-6
"""After the first datagram is readable, time for the rest of the same tick's (in order, same batch)."""
COMMAND_FRAME_BYTES: Final = 17
"""A binary COMMAND frame: sync 2, header 3, payload 10, CRC 2."""
SECURED_COMMAND_FRAME_BYTES: Final = COMMAND_FRAME_BYTES + 11
"""A COMMAND_SEC frame: 3 more bytes of freshness value and an 8-byte MAC."""

_channels = itertools.count()


def _pending(fd: int) -> int:
    """Bytes waiting to be read on ``fd`` (FIONREAD), without reading them."""
    buf = fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0")
    return int(struct.unpack("i", buf)[0])


def _wait_pending(fd: int, count: int) -> bool:
    deadline = time.monotonic() + WAIT_LIMIT_S
    while _pending(fd) < count:
        if time.monotonic() > deadline:
            return False
        time.sleep(20e-6)
    return True


def _wait_readable(sock_fd: int) -> bool:
    ready, _, _ = select.select([sock_fd], [], [], WAIT_LIMIT_S)
    time.sleep(UDP_SETTLE_S)
    return bool(ready)


def _socket_fd(link: Link[Any]) -> int | None:
    """The UDP socket under a pymavlink connection (``connection.port``), if there is one."""
    port = getattr(getattr(link, "connection", None), "port", None)
    fileno = getattr(port, "fileno", None)
    return None if fileno is None else int(fileno())


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind((LOOPBACK, 0))
        return int(probe.getsockname()[1])


class CanForeignNode:
    """Another node on a ``virtual`` CAN channel: its own bus, no filters (it hears everything)."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)

    def send(self, unit: Any) -> None:
        self.bus.send(unit, timeout=0)

    def poll(self) -> int:
        """Drain the queue; CAN is a broadcast bus, so nothing is addressed to this node (0)."""
        while self.bus.recv(timeout=0) is not None:
            pass
        return 0

    def close(self) -> None:
        self.bus.shutdown()


class UdpForeignNode:
    """Another UDP sender on 127.0.0.1 talking to the controller's port (a port of its own)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOOPBACK, 0))
        self.sock.setblocking(False)
        self.target = (LOOPBACK, port)

    def send(self, unit: Any) -> None:
        self.sock.sendto(unit.data if isinstance(unit, RawDatagram) else bytes(unit), self.target)

    def poll(self) -> int:
        """Datagrams the controller sent to this sender since the last poll (it should send none)."""
        received = 0
        while True:
            try:
                self.sock.recv(65536)
            except BlockingIOError:
                return received
            received += 1

    def close(self) -> None:
        self.sock.close()


@dataclass
class LinkPair:
    """Both ends of one wire; close it (or use ``with``) to release buses, ports and sockets."""

    kind: str
    controller: Link[Any]
    robot: Link[Any]
    controller_url: str
    robot_url: str
    _slave_fd: int | None = None
    _master_fd: int | None = None
    _udp_fds: tuple[int, int] | None = None
    """(controller socket, robot socket) of a MAVLink pair."""
    _closed: bool = field(default=False)
    _foreign: list[CanForeignNode | UdpForeignNode] = field(default_factory=list)

    def open_foreign(self) -> ForeignNode | None:
        """Another node on this wire (CAN: a bus node; MAVLink: a UDP sender); None for serial,
        whose one line has no second transmitter (foreign bytes go out through the robot's port)."""
        node: CanForeignNode | UdpForeignNode
        if self.kind == "can":
            node = CanForeignNode(self.controller_url.split(":", 2)[2])
        elif self.kind == "mavlink":
            node = UdpForeignNode(int(self.controller_url.rsplit(":", 1)[1]))
        else:
            return None
        self._foreign.append(node)
        return node

    def wait_sensors(self, sent_bytes: int, sent_frames: int) -> bool:
        """Wait until what the robot sent this tick is readable by the controller; False on timeout."""
        if sent_frames <= 0:
            return True
        if self._udp_fds is not None:
            return _wait_readable(self._udp_fds[0])
        if self._slave_fd is None or sent_bytes <= 0:
            return True
        return _wait_pending(self._slave_fd, sent_bytes)

    def wait_commands(self) -> bool:
        """Wait until a command frame is readable at the robot end (pty, UDP); False on timeout."""
        if self._udp_fds is not None:
            return _wait_readable(self._udp_fds[1])
        if self._master_fd is None:
            return True
        secured = self.controller.key is not None
        return _wait_pending(self._master_fd, SECURED_COMMAND_FRAME_BYTES if secured else COMMAND_FRAME_BYTES)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for node in self._foreign:
            node.close()
        for link in (self.robot, self.controller):
            link.close()
        if self._slave_fd is not None:
            os.close(self._slave_fd)

    def __enter__(self) -> LinkPair:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _security(key: Key | None) -> dict[str, Any]:
    """``open_link`` options that secure both ends with ``key`` (freshness in memory: both start fresh)."""
    return {} if key is None else {"key": key, "fv": FV_MEMORY}


def _open_ends(controller_url: str, robot_url: str, key: Key | None = None) -> tuple[Link[Any], Link[Any]]:
    """The controller end, then the robot end (the first closed again if the second fails)."""
    controller = open_link(controller_url, role="controller", **_security(key))
    try:
        return controller, open_link(robot_url, role="robot", **_security(key))
    except BaseException:
        controller.close()
        raise


def open_can_pair(channel: str | None = None, key: Key | None = None) -> LinkPair:
    """Both ends on a fresh ``virtual`` channel (or ``channel``); secured with ``key``."""
    name = channel or f"pqlf-hil-{os.getpid()}-{next(_channels)}"
    url = f"can:virtual:{name}"
    controller, robot = _open_ends(url, url, key)
    return LinkPair("can", controller, robot, url, url)


def open_serial_pair(key: Key | None = None) -> LinkPair:
    """A pty: the controller on ``serial:<slave path>``, the robot on the master; secured with ``key``."""
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no CR/LF translation even before the controller opens it
    path = os.ttyname(slave)
    url = f"serial:{path}"
    try:
        controller = open_link(url, role="controller", **_security(key))
    except BaseException:
        os.close(master)
        os.close(slave)
        raise
    robot = SerialLink({"main": PtyMaster(master)}, "binary", "robot", key=key)
    return LinkPair("serial", controller, robot, url, f"pty-master:{path}", slave, master)


def open_mavlink_pair(port: int | None = None, key: Key | None = None) -> LinkPair:
    """UDP on 127.0.0.1: the controller listens on ``port``, the robot sends to it; both sign with ``key``."""
    port = port or free_udp_port()
    controller_url = f"mavlink:udpin:{LOOPBACK}:{port}"
    robot_url = f"mavlink:udpout:{LOOPBACK}:{port}"
    controller, robot = _open_ends(controller_url, robot_url, key)
    fds = _socket_fd(controller), _socket_fd(robot)
    udp = (fds[0], fds[1]) if fds[0] is not None and fds[1] is not None else None
    return LinkPair("mavlink", controller, robot, controller_url, robot_url, _udp_fds=udp)


def open_pair(kind: str, key: Key | None = None) -> LinkPair:
    """Both ends of a ``kind`` link (one of :data:`LINK_KINDS`), secured with ``key``; raises ``ValueError``
    for an unknown kind."""
    if kind == "can":
        return open_can_pair(key=key)
    if kind == "serial":
        return open_serial_pair(key)
    if kind == "mavlink":
        return open_mavlink_pair(key=key)
    raise ValueError(f"unknown link {kind!r}; choose one of {', '.join(LINK_KINDS)}")
