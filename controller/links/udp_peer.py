"""The one address a UDP MAVLink link talks to (pymavlink's ``udpin`` answers every sender ever heard).

pymavlink's ``mavudp`` remembers every address a datagram came from and sends each
output to all of them, for ever: a stranger (or a port scan) gets the commands, and the
send time grows with the number of senders. :class:`UdpPeer` remembers one address:

* ``udpout``: the configured destination, fixed; datagrams from anywhere else are foreign.
* ``udpin`` (and broadcast): the first address a message *from the peer's system id* came
  from. Datagrams from any other address are foreign while that peer is alive; after
  :data:`PEER_TIMEOUT_POLLS` polls without a message from it (the robot restarted on another
  port), the next address a peer message comes from takes its place.

Foreign datagrams are dropped unparsed and counted by the link; outputs go to the peer only
(none before one is known).
"""

from __future__ import annotations

import socket
from typing import Final

Address = tuple[str, int]

PEER_TIMEOUT_POLLS: Final = 30
"""Polls (3 s at 100 ms) without a message from the peer before another address may replace it."""


class UdpPeer:
    """Which address is the peer, and the writer pymavlink's ``MAVLink.send`` writes through."""

    def __init__(self, sock: socket.socket, fixed: Address | None = None, timeout_polls: int = PEER_TIMEOUT_POLLS):
        """``fixed``: the one address to talk to (``udpout``); None learns it (``udpin``)."""
        if timeout_polls < 1:
            raise ValueError(f"timeout_polls must be at least 1, got {timeout_polls}")
        self._sock = sock
        self.address: Address | None = fixed
        """The peer's address (None until one is heard, on a learning link)."""
        self._fixed = fixed is not None
        self._timeout = timeout_polls
        self._silent = 0
        self._heard = False

    def admits(self, address: Address) -> bool:
        """Whether a datagram from ``address`` is parsed (the peer's, or a candidate while there is none)."""
        if address == self.address:
            return True
        return not self._fixed and (self.address is None or self._silent >= self._timeout)

    def heard(self, address: Address) -> bool:
        """A message from the peer's system came from ``address``; True when that made it the peer address."""
        changed = address != self.address
        self.address = address
        self._heard = True
        self._silent = 0
        return changed

    def end_poll(self) -> None:
        """One poll is over: count it as silent when the peer sent nothing."""
        if not self._heard:
            self._silent += 1
        self._heard = False

    def write(self, buf: bytes) -> int:
        """Send one datagram to the peer (nothing before one is known); raises ``OSError``."""
        if self.address is None:
            return 0
        return self._sock.sendto(buf, self.address)
