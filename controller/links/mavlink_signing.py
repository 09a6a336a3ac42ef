"""MAVLink 2 message signing for the MAVLink link: the secret key, the signing timestamp, and the receive check.

**Key.** MAVLink 2 signs with a 32-byte secret; a pqlf link key is 16 bytes (``controller.keys``). The
secret is ``SHA-256(SIGNING_LABEL ‖ key)``: one fixed label, so the MAVLink secret is never the AES key
itself and no other use of the key gives the same bytes. Both ends derive the same secret from the same
key file.

**Sending** is pymavlink's (``setup_signing(secret, sign_outgoing=True)``, a link id per end:
:data:`LINK_IDS`). Before each send :meth:`MavlinkSigning.before_send` moves pymavlink's timestamp up to
the wall clock (MAVLink's rule: 10 µs units since 2015-01-01 UTC, 48 bits, strictly increasing; pymavlink
otherwise only adds 1 per message after the start, and falls behind the peer's clock) and, with a
freshness file, reserves timestamps ahead on disk before using them.

**Receiving** is ours (:meth:`MavlinkSigning.check`, then :meth:`MavlinkSigning.commit` once the frame
decoded): pymavlink's ``check_signature`` stores a stream's timestamp *before* it checks the HMAC, so one
datagram with a bad signature and a timestamp near 2^48 locks the real sender out for good. Here nothing
moves until the signature verifies. In order, a frame is rejected as

* ``"unsigned"``: a MAVLink 1 frame, or a MAVLink 2 frame without the signed flag (no fallback);
* ``"signature"``: the 6-byte signature is not SHA-256(secret ‖ frame)'s (compared in constant time);
* ``"reflected"``: it verifies but comes from our own system and component (our own frames sent back);
* ``"replay"``: its timestamp is not newer than the last one accepted on its stream (link id, system,
  component);
* ``"old_timestamp"``: the first frame of a stream, more than :data:`NEW_STREAM_WINDOW` (60 s) behind our
  own clock (MAVLink's rule for a new stream; with a freshness file, known streams survive a restart).

**Freshness file** (optional, one per end; JSON, written atomically): ``tx_reserved``, a timestamp above
every one this end has used (it starts at ``max(wall clock, tx_reserved)`` and reserves
:data:`TX_RESERVE` ahead before it sends beyond), and ``streams``, the last accepted timestamp per
stream, saved every :data:`SAVE_EVERY_POLLS` polls and at close, and ``clean``, whether the link was
closed after its last save. After an unclean stop the streams are taken :data:`RESUME_MARGIN` higher
(anything the receiver may have accepted after its last save is not accepted again: up to 2 s of STOP);
after a clean close they are exact. An opened link marks its file unclean at once. Without a file the
timestamp starts from the wall clock and the streams from nothing: a frame recorded in the last minute
before a restart can then be replayed once after it.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Final, NoReturn

from pymavlink.dialects.v20 import common as mavlink2

from controller.files import write_json_atomic
from controller.link import Role
from controller.security import Key

SIGNING_LABEL: Final = b"pqlf MAVLink 2 signing key v1\x00"
"""Prefixed to the 16-byte link key before SHA-256: the 32-byte MAVLink secret."""
LINK_IDS: Final[dict[Role, int]] = {"controller": 1, "robot": 2}
"""The signing link id of each end (one byte in every signed frame)."""
EPOCH_UNIX_S: Final = 1_420_070_400
"""2015-01-01 00:00:00 UTC, MAVLink's signing epoch."""
UNITS_PER_S: Final = 100_000
"""Signing timestamps count 10 µs."""
TIMESTAMP_LIMIT: Final = 1 << 48
NEW_STREAM_WINDOW: Final = 60 * UNITS_PER_S
TX_RESERVE: Final = 60 * UNITS_PER_S
"""Timestamps reserved on disk ahead of the ones used; re-reserved when less than half is left."""
SAVE_EVERY_POLLS: Final = 10
RESUME_MARGIN: Final = 2 * UNITS_PER_S
"""Added to each loaded stream timestamp: covers what was accepted between the last save and a crash."""
FRESHNESS_SCHEMA: Final = "pqlf-mavlink-freshness"
FRESHNESS_VERSION: Final = 1

Stream = tuple[int, int, int]
"""(link id, system id, component id): whose timestamps must increase."""
_SIGNATURE_LEN: Final[int] = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN
_V2: Final = mavlink2.PROTOCOL_MARKER_V2


def secret_key(key: Key) -> bytes:
    """The 32-byte MAVLink 2 signing secret of a 16-byte link key (module docstring)."""
    return hashlib.sha256(SIGNING_LABEL + key.material()).digest()


def wall_timestamp(now_s: float) -> int:
    """A Unix time as a signing timestamp (10 µs since 2015-01-01; 0 before it)."""
    return max(0, math.floor((now_s - EPOCH_UNIX_S) * UNITS_PER_S))


def frame_signature(secret: bytes, frame: bytes) -> bytes:
    """The 6-byte MAVLink 2 signature of a signed frame: SHA-256(secret ‖ everything but the signature)."""
    return hashlib.sha256(secret + frame[:-6]).digest()[:6]


def frame_stream(frame: bytes) -> tuple[Stream, int]:
    """The stream and timestamp of a signed MAVLink 2 frame (no check)."""
    block = frame[-_SIGNATURE_LEN:]
    return (block[0], frame[5], frame[6]), int.from_bytes(block[1:7], "little")


class FreshnessFileError(ValueError):
    """A freshness file that is not one (names the file, never a key byte)."""


def _read_freshness(path: Path) -> tuple[int, dict[Stream, int], bool]:
    """(tx_reserved, streams, clean) of a freshness file; raises :class:`FreshnessFileError`, ``OSError``."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if data.get("schema") != FRESHNESS_SCHEMA or data.get("version") != FRESHNESS_VERSION:
            raise ValueError(f"not a {FRESHNESS_SCHEMA} version {FRESHNESS_VERSION} file")
        reserved = _timestamp(data["tx_reserved"])
        clean = data["clean"]
        if not isinstance(clean, bool):
            raise ValueError(f"clean is {clean!r}, not true or false")
        streams = {}
        for link_id, system, component, stamp in data["streams"]:
            if not all(isinstance(v, int) and 0 <= v <= 255 for v in (link_id, system, component)):
                raise ValueError(f"stream ids {link_id, system, component} are not bytes")
            streams[(link_id, system, component)] = _timestamp(stamp)
    except (ValueError, KeyError, TypeError, AttributeError) as error:
        raise FreshnessFileError(
            f"{path}: unreadable MAVLink freshness file ({error}); remove it to start from the wall clock"
        ) from None
    return reserved, streams, clean


def _timestamp(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < TIMESTAMP_LIMIT:
        raise ValueError(f"{value!r} is not a 48-bit timestamp")
    return value


class MavlinkSigning:
    """One end's signing: the secret, our timestamp, the streams we accept, the freshness file.

    Holds the secret; shows no byte of it (``repr``), and refuses to be pickled.
    """

    __slots__ = (
        "_clock",
        "_dirty",
        "_own",
        "_path",
        "_polls",
        "_reserved",
        "_secret",
        "_streams",
        "key",
        "save_errors",
    )

    def __init__(
        self,
        key: Key,
        own: tuple[int, int],
        freshness: Path | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        """``own``: our (system, component). Raises :class:`FreshnessFileError` or ``OSError`` for a bad file."""
        if not isinstance(key, Key):
            raise TypeError(f"a MAVLink signing key is a controller.security.Key, not {type(key).__name__}")
        self._secret = secret_key(key)
        self.key = key
        """The link key the secret was derived from (its bytes never shown)."""
        self._own = own
        self._path = freshness
        self._clock = clock
        self._reserved = 0
        self._streams: dict[Stream, int] = {}
        self._dirty = False
        self._polls = 0
        self.save_errors = 0
        """Stream saves that failed (the file then lags; the streams in memory still hold)."""
        if freshness is not None and freshness.exists():
            self._reserved, loaded, clean = _read_freshness(freshness)
            margin = 0 if clean else RESUME_MARGIN
            self._streams = {s: min(t + margin, TIMESTAMP_LIMIT - 1) for s, t in loaded.items()}
            self._save()  # unclean from now on, until close() says otherwise

    def __repr__(self) -> str:
        return f"MavlinkSigning(own={self._own}, freshness={self._path}, secret not shown)"

    def __reduce__(self) -> NoReturn:
        raise TypeError("MAVLink signing state holds a secret and is not pickled")

    # --- sending ------------------------------------------------------------------------------

    def now(self) -> int:
        """Our clock as a signing timestamp."""
        return wall_timestamp(self._clock())

    def start_timestamp(self) -> int:
        """The first timestamp to sign with: the wall clock, or above everything reserved before."""
        return max(self.now(), self._reserved)

    def setup(self, connection: Any, role: Role) -> None:
        """Sign every outgoing frame of a pymavlink ``connection`` (its parser does not check: :meth:`check` does)."""
        connection.setup_signing(
            self._secret, sign_outgoing=True, allow_unsigned_callback=None,
            initial_timestamp=self.start_timestamp(), link_id=LINK_IDS[role],
        )  # fmt: skip

    def before_send(self, mav: Any, frames: int = 1) -> None:
        """Move ``mav``'s timestamp up to the clock and reserve what ``frames`` frames will use.

        Raises ``OSError`` when the reservation cannot be written (nothing may then be sent), ``ValueError``
        when the 48-bit timestamp would run out.
        """
        stamp = max(int(mav.signing.timestamp), self.now())
        if stamp + frames >= TIMESTAMP_LIMIT:
            raise ValueError("the 48-bit MAVLink signing timestamp is exhausted")
        if self._path is not None and stamp + frames + TX_RESERVE // 2 > self._reserved:
            self._reserved = min(stamp + frames + TX_RESERVE, TIMESTAMP_LIMIT - 1)
            self._save()
        mav.signing.timestamp = stamp

    # --- receiving ----------------------------------------------------------------------------

    def check(self, frame: bytes) -> tuple[str | None, Stream, int]:
        """(reason text or None, stream, timestamp) of one whole frame; changes nothing (module docstring)."""
        if frame[0] != _V2 or not frame[2] & mavlink2.MAVLINK_IFLAG_SIGNED:
            return "unsigned frame on a signed link", (0, 0, 0), 0
        stream, stamp = frame_stream(frame)
        if not hmac.compare_digest(frame_signature(self._secret, frame), frame[-6:]):
            return "signature mismatch", stream, stamp
        if (stream[1], stream[2]) == self._own:
            return "reflected: our own system and component", stream, stamp
        last = self._streams.get(stream)
        if last is not None and stamp <= last:
            return f"replayed: timestamp {stamp} not after the stream's {last}", stream, stamp
        if last is None and stamp + NEW_STREAM_WINDOW < self.now():
            return f"old timestamp: a new stream {stamp} more than 60 s behind our clock", stream, stamp
        return None, stream, stamp

    def commit(self, stream: Stream, stamp: int) -> None:
        """A frame of ``stream`` verified and decoded: its timestamp is the stream's newest."""
        self._streams[stream] = stamp
        self._dirty = True

    def end_poll(self) -> None:
        """Save the streams every :data:`SAVE_EVERY_POLLS` polls when they moved (a failure is counted)."""
        self._polls += 1
        if self._polls % SAVE_EVERY_POLLS == 0 and self._dirty:
            try:
                self._save()
            except OSError:
                self.save_errors += 1

    def close(self) -> None:
        """Save the streams, marked clean; raises ``OSError`` when the file cannot be written."""
        self._save(clean=True)

    @property
    def streams(self) -> dict[Stream, int]:
        """The last accepted timestamp per stream (a copy)."""
        return dict(self._streams)

    def _save(self, clean: bool = False) -> None:
        if self._path is None:
            return
        streams = [[*stream, stamp] for stream, stamp in sorted(self._streams.items())]
        record = {
            "schema": FRESHNESS_SCHEMA,
            "version": FRESHNESS_VERSION,
            "tx_reserved": self._reserved,
            "streams": streams,
            "clean": clean,
        }
        write_json_atomic(self._path, record)
        self._dirty = False
