"""A secured link end's freshness values, kept across restarts: the next one it sends, the last it accepted.

A secured frame is taken only when its 32-bit freshness value (FV) is newer than the last one accepted for
its PDU, and a receiver never adopts a new base (docs/SECURITY.md). So both ends must remember their values
over a restart, or a restarted sender is locked out and a restarted receiver takes replayed frames.
:class:`Freshness` keeps them in one small JSON file (written atomically), cheaply and without ever reusing a
value:

* **send**: the file holds a value reserved ahead of the next one sent (:data:`TX_RESERVE`); a restart
  resumes from it, so at most :data:`TX_RESERVE` values are skipped and none is sent twice;
* **receive**: the last accepted value per PDU is stored every :data:`RX_EVERY` cycles and at a clean
  close. After an unclean stop each is taken as :data:`RX_EVERY` higher, so no frame the receiver may have
  accepted before the crash is accepted again (the price: up to :data:`RX_EVERY` cycles of STOP).

Without a path the values live in memory only (the HIL bench, whose two ends start together).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Final

from controller.files import write_json_atomic

FV_MODULUS: Final = 1 << 32
TX_RESERVE: Final = 1024
"""Send values reserved ahead in the file (102 s at 10 Hz): one write per :data:`TX_RESERVE` / 2 cycles."""
RX_EVERY: Final = 10
"""Cycles between stores of the last accepted values (one second at 10 Hz)."""
FORMAT: Final = "pqlf-freshness 1"


class FreshnessFileError(ValueError):
    """A freshness file that cannot be read as one (named, with what is wrong)."""


class Freshness:
    """One link end's freshness values (see the module docstring); ``path`` None keeps them in memory."""

    def __init__(self, path: str | os.PathLike[str] | None = None) -> None:
        self.path = None if path is None else Path(path)
        self.next_tx = 0
        """The FV of the next cycle this end sends."""
        self.last_tx: int | None = None
        """The FV taken last (:meth:`take_tx`), for the other frames of the same cycle."""
        self.restored_rx: dict[int, int] = {}
        """The last accepted FV per PDU as restored at start (raised by :data:`RX_EVERY` after an unclean stop)."""
        self._reserved = 0
        self._rx_cycles = 0
        self._rx: dict[int, int] = {}
        if self.path is not None:
            self._load()
            self._store(clean=False)  # running: a crash from now on is an unclean stop

    def _load(self) -> None:
        assert self.path is not None
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return
        try:
            state = json.loads(text)
            if state.get("format") != FORMAT:
                raise ValueError(f"format {state.get('format')!r}, expected {FORMAT!r}")
            tx = int(state["tx"])
            rx = {int(key): int(value) for key, value in dict(state["rx"]).items()}
            clean = bool(state["clean"])
        except (ValueError, KeyError, TypeError, AttributeError) as error:
            raise FreshnessFileError(f"{self.path}: not a freshness file ({error}); refusing to guess") from None
        margin = 0 if clean else RX_EVERY
        self.next_tx = tx % FV_MODULUS
        self.restored_rx = {key: (value + margin) % FV_MODULUS for key, value in rx.items()}
        self._rx = dict(self.restored_rx)

    def _store(self, clean: bool) -> None:
        if self.path is None:
            return
        if not clean:
            self._reserved = (self.next_tx + TX_RESERVE) % FV_MODULUS
        tx = self.next_tx if clean else self._reserved
        rx = {str(key): value for key, value in sorted(self._rx.items())}
        write_json_atomic(self.path, {"format": FORMAT, "tx": tx, "rx": rx, "clean": clean})

    def take_tx(self) -> int:
        """The FV for this cycle's frames; advances :attr:`next_tx` (and the file's reservation when due)."""
        value = self.next_tx
        self.last_tx = value
        self.next_tx = (value + 1) % FV_MODULUS
        if self.path is not None and (self._reserved - self.next_tx) % FV_MODULUS < TX_RESERVE // 2:
            self._store(clean=False)
        return value

    def current_tx(self) -> int:
        """The FV this cycle's frames carry: the one taken last, or a new one when none was taken yet."""
        return self.take_tx() if self.last_tx is None else self.last_tx

    def note_rx(self, last_accepted: Mapping[int, int]) -> None:
        """One receive cycle done: remember the receiver's last accepted values, stored every :data:`RX_EVERY`."""
        self._rx = dict(last_accepted)
        self._rx_cycles += 1
        if self._rx_cycles % RX_EVERY == 0:
            self._store(clean=False)

    def after_crash(self) -> Freshness:
        """The values this end restarts from after an unclean stop (a crash, a node's reboot): with a path, the
        file read back; in memory, what a file would give back at most: the send value :data:`TX_RESERVE` ahead
        (never one already sent) and every receive value :data:`RX_EVERY` higher (no frame taken twice)."""
        if self.path is not None:
            return Freshness(self.path)
        restarted = Freshness()
        restarted.next_tx = (self.next_tx + TX_RESERVE) % FV_MODULUS
        restarted.restored_rx = {key: (value + RX_EVERY) % FV_MODULUS for key, value in self._rx.items()}
        restarted._rx = dict(restarted.restored_rx)
        return restarted

    def close(self) -> None:
        """A clean stop: store the exact values (the next start loses nothing)."""
        self._store(clean=True)
