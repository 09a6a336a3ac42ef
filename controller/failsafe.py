"""The failsafe: STOP whenever the sensor state is not fit to drive on, and say why.

Every tick the sensor state hands over the reasons its data may not be used
(an empty tuple when all is well). Any reason means STOP for that tick; the
first tick with no reason resumes driving — there is no latch and no hold-off,
because the staleness rule already demands fresh data from every sensor.

The reasons are the data's (``controller.sensor_state``), one per sensor and
tick, in this order of precedence: missing (never heard from), stale (heard
``stale_ticks`` or more ticks ago), implausible (its latest reading failed the
plausibility checks). Frames that failed their checks never reach the sensor
state (the link counts them in ``Link.rejected``); their sensor goes stale.

:attr:`Failsafe.counts` counts *ticks stopped*, by reason.
"""

from __future__ import annotations

from collections import Counter
from typing import Final

from controller.messages import Sonar

SONAR_MISSING: Final = "sonar_missing"
"""A sonar has never been heard from since the controller started."""
SONAR_STALE: Final = "sonar_stale"
"""A sonar's latest reading is ``stale_ticks`` or more ticks old."""
IMPLAUSIBLE_RANGE: Final = "implausible_range"
"""A sonar's latest reading is 0xFFFF (invalid / no measurement) or outside the configured range."""
POSITION_MISSING: Final = "position_missing"
POSITION_STALE: Final = "position_stale"
IMPLAUSIBLE_POSITION: Final = "implausible_position"
"""Not finite, outside the workspace, or farther from the last good fix than the robot can drive."""
HEADING_MISSING: Final = "heading_missing"
HEADING_STALE: Final = "heading_stale"
IMPLAUSIBLE_HEADING: Final = "implausible_heading"
"""Not finite."""
INTERNAL_ERROR: Final = "internal_error"
"""An unexpected exception inside the tick, counted per exception. While deciding, the tick
degrades to STOP; while sending (command or status), the next tick simply tries again."""

SONAR_REASONS: Final = (SONAR_MISSING, SONAR_STALE, IMPLAUSIBLE_RANGE)


def sonar_reason(reason: str, sonar: Sonar) -> str:
    """The per-sonar key of ``reason``: ``"sonar_stale:left"``."""
    return f"{reason}:{sonar.name.lower()}"


AGGREGATE: Final[dict[str, str]] = {sonar_reason(reason, sonar): reason for reason in SONAR_REASONS for sonar in Sonar}
"""Per-sonar key → aggregate key; reasons absent here are their own aggregate."""


class Failsafe:
    """Decides STOP from the reasons of one tick and keeps the counts."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()
        """Ticks stopped, by reason. A sonar reason is counted twice: under its per-sonar key
        (``"sonar_stale:left"``) and under its aggregate (``"sonar_stale"``), once per tick however many
        sonars share it, so ``counts["sonar_stale"]`` answers "how many ticks did a stale sonar stop us"
        and the detail key says which one. Reasons of the controller itself (``"internal_error"``) are
        counted through :meth:`note` (or directly, per exception, when the tick had already decided)."""
        self.stopped = True
        """True while stopping; the controller starts stopped (no data yet)."""
        self.stop_events = 0
        """Transitions from driving to STOP."""
        self.resumes = 0
        """Transitions from STOP back to driving."""

    def assess(self, reasons: tuple[str, ...]) -> bool:
        """Count ``reasons`` and return True when the tick must STOP (any reason at all)."""
        if reasons:
            counts = self.counts
            counts.update(reasons)
            counts.update({AGGREGATE[r] for r in reasons if r in AGGREGATE})  # once per tick, not per sonar
            if not self.stopped:
                self.stopped = True
                self.stop_events += 1
            return True
        if self.stopped:
            self.stopped = False
            self.resumes += 1
        return False

    def note(self, reason: str) -> None:
        """Count a STOP the controller decided itself (``internal_error``)."""
        self.counts[reason] += 1
        if not self.stopped:
            self.stopped = True
            self.stop_events += 1
