"""MaxBotix ASCII sonars: ``R`` + digits + CR per reading, one port per sonar, by model.

Pure functions and a stream deframer; nothing here touches a port. The binary frames are
:mod:`controller.codecs.serial_codec`'s (which re-exports these names for its callers).
Rejection reasons: ``"garbage"`` (bytes outside a reading), ``"length"`` (too many digits),
``"range"`` (a reading outside the model's range).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from controller.codecs.common import check_range_cm
from controller.errors import FrameError
from controller.messages import RANGE_MAX_CM, SONAR_MAX_CM

# --- MaxBotix ASCII ---------------------------------------------------------------------------------
#
# ``R`` + ASCII digits + CR, per model (MAXBOTIX_MODELS): XL-MaxSonar three digits in cm (``R020``..``R765``,
# 765 = nothing seen), LV-MaxSonar three digits in inches (6..255), HRLV/HRXL-MaxSonar four digits in mm
# (300..5000); converted to whole cm here, at the boundary. The smallest value is each model's floor: what it
# sends for anything nearer. MaxbotixDeframer cuts a byte stream into readings and resynchronises on the
# next ``R``.

MAXBOTIX_MAX_CM: Final = SONAR_MAX_CM
"""What an XL-MaxSonar reports when it sees nothing (its largest reading)."""
_R: Final = ord("R")
_CR: Final = 0x0D
_TOKEN_MAX: Final = 8
"""A reading is at most this long before its CR (``R`` + digits); longer runs are garbage."""


@dataclass(frozen=True)
class MaxbotixModel:
    """One MaxBotix family's serial output, as its datasheet gives it (9600 8N1, ``R`` + digits + CR).

    ``min_raw`` is the sensor's *floor*: the closest it reports, and what it reports for anything nearer
    (so a reading at the floor means "this near or nearer"); ``max_raw`` the farthest, also what it sends
    when it sees nothing. Readings become whole cm at the boundary, rounded to nearest (``cm_of``); a
    reading above ``max_raw`` is one the sensor cannot send and becomes 0xFFFF (no measurement), except
    for the cm models, whose value passes unchanged to the sensor state (which refuses anything above
    765 cm). A reading below the floor is read as it is (the ideal sensor of the bench sends them).
    """

    name: str
    digits: int
    unit: str
    """``"cm"``, ``"in"`` or ``"mm"``."""
    min_raw: int
    max_raw: int

    @property
    def floor_cm(self) -> int:
        """The floor in whole cm, as a reading at it is read (``cm_of(min_raw)``): what the controller's
        ``sonar_floor_cm`` is on this model's link."""
        return self.cm_of(self.min_raw)

    def cm_of(self, raw: int) -> int:
        """``raw`` (in :attr:`unit`) in whole cm."""
        if self.unit == "cm":
            return raw
        if raw > self.max_raw:
            return RANGE_MAX_CM
        return (raw * 254 + 50) // 100 if self.unit == "in" else (raw + 5) // 10

    def raw_of(self, range_cm: int, floor: bool = True) -> int:
        """What the sensor sends for an object at ``range_cm``: rounded to its unit, at most ``max_raw``,
        and at least its floor ``min_raw`` (``floor=False``: the ideal sensor, down to 0)."""
        raw = range_cm if self.unit == "cm" else round(range_cm / 2.54) if self.unit == "in" else range_cm * 10
        return max(self.min_raw if floor else 0, min(raw, self.max_raw))


MAXBOTIX_MODELS: Final = {
    "xl": MaxbotixModel("xl", 3, "cm", 20, MAXBOTIX_MAX_CM),
    "lv": MaxbotixModel("lv", 3, "in", 6, 255),
    "hrlv": MaxbotixModel("hrlv", 4, "mm", 300, 5000),
}
"""The families and their floors (datasheets; docs/LINKS.md). ``xl``: XL-MaxSonar-EZ/AE (MB12x0), cm
20..765, 765 = nothing seen, anything nearer than 20 cm reads 20 (floor 20 cm). ``lv``: LV-MaxSonar-EZ
(MB10x0), inches 6..255, 255 = nothing seen, anything nearer than 6 in reads 6 (floor 15 cm).
``hrlv``: HRLV-MaxSonar-EZ and 5 m HRXL-MaxSonar-WR (MB1003.., MB73x0), four digits in mm 300..5000,
5000 = nothing seen, anything nearer than 300 mm reads 300 (floor 30 cm). Without the floor rule the
XL and the HRLV never report a sonar blocked (< 20 cm): ``ControllerConfig.sonar_floor_cm``."""
DEFAULT_MAXBOTIX_MODEL: Final = "xl"


def encode_maxbotix(
    range_cm: int, max_cm: int = MAXBOTIX_MAX_CM, model: str = DEFAULT_MAXBOTIX_MODEL, floor: bool = True
) -> bytes:
    """``R`` + digits + CR of ``model`` for an object at ``range_cm``, as the sensor sends it: a range
    above ``max_cm`` reads as ``max_cm``, the other models keep to their datasheet maximum, and anything
    nearer than the model's floor reads as the floor (``floor=False``: the ideal sensor, which sends
    nearer ranges as they are; the bench's default).

    Raises ``ValueError`` for a negative range, 0xFFFF (a MaxBotix cannot say "invalid"), an
    unknown ``model`` or ``max_cm`` above 999.
    """
    if not 0 <= max_cm <= 999:
        raise ValueError(f"max_cm must be in 0..999, got {max_cm}")
    value = check_range_cm(range_cm)
    if value == RANGE_MAX_CM:
        raise ValueError("0xFFFF cannot be said in MaxBotix ASCII")
    spec = maxbotix_model(model)
    if spec.unit == "cm":
        raw = max(spec.min_raw, min(value, max_cm)) if floor else min(value, max_cm)
    else:
        raw = spec.raw_of(min(value, max_cm), floor)
    return b"R%0*d\r" % (spec.digits, raw)


def maxbotix_model(name: str) -> MaxbotixModel:
    """The model called ``name``; raises ``ValueError`` naming the choices."""
    try:
        return MAXBOTIX_MODELS[name]
    except KeyError:
        raise ValueError(f"MaxBotix model must be one of {', '.join(MAXBOTIX_MODELS)}, got {name!r}") from None


def parse_maxbotix(token: bytes, model: str = DEFAULT_MAXBOTIX_MODEL) -> int:
    """The range in whole cm of one reading of ``model``: ``R`` + its digits (3, or 4 for hrlv) + CR.

    Raises :class:`FrameError`: ``"garbage"`` (not starting with ``R``, or a non-digit),
    ``"truncated"`` (no CR, or too few digits), ``"length"`` (too many); ``ValueError`` for an
    unknown ``model``.
    """
    spec = maxbotix_model(model)
    if not token or token[0] != _R:
        raise FrameError("garbage", "a MaxBotix reading starts with R")
    if token[-1] != _CR:
        raise FrameError("truncated", "no CR")
    digits = token[1:-1]
    if not digits.isdigit():
        raise FrameError("garbage" if digits else "truncated", f"{digits!r} is not {spec.digits} digits")
    if len(digits) != spec.digits:
        raise FrameError("truncated" if len(digits) < spec.digits else "length", f"{len(digits)} digits")
    return spec.cm_of(int(digits))


class MaxbotixDeframer:
    """Cuts one sonar's ASCII stream into readings; resynchronises on the next ``R``.

    :meth:`feed` returns, in stream order, the complete tokens (``R`` … CR, to be checked by
    :func:`parse_maxbotix`) and the :class:`FrameError` of everything else: ``"garbage"``
    (bytes before an ``R``, one error per run, or an ``R`` followed by more than 8 bytes
    without CR), ``"truncated"`` (a reading cut by the next ``R``, or a partial reading that
    got no byte during one :meth:`feed`). Never raises.
    """

    def __init__(self) -> None:
        self._buf = bytearray()

    @property
    def pending(self) -> int:
        return len(self._buf)

    def feed(self, data: bytes) -> list[bytes | FrameError]:
        """Add ``data`` (possibly empty) and return what became complete."""
        if not data:
            if not self._buf:
                return []
            self._buf.clear()
            return [FrameError("truncated", "partial reading and then silence")]
        self._buf += data
        out: list[bytes | FrameError] = []
        while self._step(out):
            pass
        return out

    def _step(self, out: list[bytes | FrameError]) -> bool:
        buf = self._buf
        if not buf:
            return False
        if buf[0] != _R:
            start = buf.find(b"R")
            end = len(buf) if start < 0 else start
            out.append(FrameError("garbage", f"{end} bytes outside a reading"))
            del buf[:end]
            return bool(buf)
        end = _first_terminator(buf)
        if end < 0:
            if len(buf) > _TOKEN_MAX:
                out.append(FrameError("garbage", "R without CR"))
                start = buf.find(b"R", 1)
                del buf[: len(buf) if start < 0 else start]
                return True
            return False
        if buf[end] == _R:
            out.append(FrameError("truncated", "reading cut by the next R"))
            del buf[:end]
            return True
        out.append(bytes(buf[: end + 1]))
        del buf[: end + 1]
        return True


def _first_terminator(buf: bytearray) -> int:
    """Index of the first CR or ``R`` after the leading ``R`` (within the token limit), or -1."""
    for index in range(1, min(len(buf), _TOKEN_MAX + 1)):
        if buf[index] in (_CR, _R):
            return index
    return -1
