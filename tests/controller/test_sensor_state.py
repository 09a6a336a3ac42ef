"""Sensor state: tick of arrival, staleness, plausibility of ranges, positions and headings."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller import failsafe
from controller.failsafe import Failsafe
from controller.messages import HeadingReading, PositionFix, Sonar, SonarReading
from controller.sensor_state import INVALID_RANGE_CM, SensorLimits, SensorState


def good(ranges=(80, 80, 80), position=(0.0, 0.0), heading=0.0):
    return [
        *(SonarReading(s, r) for s, r in zip(Sonar, ranges, strict=True)),
        PositionFix(*position),
        HeadingReading(heading),
    ]


def test_fresh_data_is_usable():
    state = SensorState()
    state.update(good((10, 50, 700)), tick=0)
    assert state.evaluate(0) == ()
    assert state.ranges_cm() == (10, 50, 700)
    assert state.ages(0) == (0, 0, 0, 0, 0)


def test_everything_missing_at_start():
    assert set(SensorState().evaluate(0)) == {
        "sonar_missing:left",
        "sonar_missing:front",
        "sonar_missing:right",
        failsafe.POSITION_MISSING,
        failsafe.HEADING_MISSING,
    }


@pytest.mark.parametrize("stale_ticks", [1, 3, 5])
def test_a_reading_is_usable_for_stale_ticks_ticks(stale_ticks):
    state = SensorState(SensorLimits(stale_ticks=stale_ticks))
    state.update(good(), tick=10)
    for tick in range(10, 10 + stale_ticks):
        assert state.evaluate(tick) == ()
    reasons = state.evaluate(10 + stale_ticks)
    assert "sonar_stale:front" in reasons
    assert failsafe.POSITION_STALE in reasons
    assert failsafe.HEADING_STALE in reasons


def test_one_silent_sonar_is_named():
    state = SensorState()
    state.update(good(), tick=0)
    for tick in (1, 2, 3):
        state.update([r for r in good() if not (isinstance(r, SonarReading) and r.sonar is Sonar.RIGHT)], tick)
    assert state.evaluate(3) == ("sonar_stale:right",)
    assert state.ages(3)[:3] == (0, 0, 3)


@pytest.mark.parametrize("value", [INVALID_RANGE_CM, 766, 1000, -1])
def test_implausible_ranges(value):
    state = SensorState()
    state.update(good(), tick=0)
    state.update([SonarReading(Sonar.LEFT, value)], tick=1)
    assert state.evaluate(1) == ("implausible_range:left",)
    assert state.rejected["implausible_range:left"] == 1
    state.update([SonarReading(Sonar.LEFT, 40)], tick=2)
    assert state.evaluate(2) == ()


def test_0xffff_is_invalid_even_when_the_maximum_allows_it():
    state = SensorState(SensorLimits(max_range_cm=0xFFFF))
    state.update(good((0xFFFF, 80, 80)), tick=0)
    assert state.evaluate(0) == ("implausible_range:left",)


def test_range_limits_are_inclusive():
    state = SensorState(SensorLimits(min_range_cm=5, max_range_cm=500))
    state.update(good((5, 500, 4)), tick=0)
    assert state.evaluate(0) == ("implausible_range:right",)


def test_latest_reading_of_a_tick_wins():
    state = SensorState()
    state.update([*good(), SonarReading(Sonar.FRONT, INVALID_RANGE_CM), SonarReading(Sonar.FRONT, 33)], tick=0)
    assert state.evaluate(0) == ()
    assert state.ranges_cm()[1] == 33


@pytest.mark.parametrize(
    "fix",
    [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 0.0), (2000.0, 0.0), (0.0, -1000.5)],
)
def test_implausible_positions(fix):
    state = SensorState()
    state.update([*good(), PositionFix(*fix)], tick=0)
    assert state.evaluate(0) == (failsafe.IMPLAUSIBLE_POSITION,)


def test_a_jump_faster_than_the_robot_is_implausible_and_never_becomes_the_reference():
    limits = SensorLimits(max_speed_mps=1.0, position_jump_margin_m=0.05, period_s=0.1)
    state = SensorState(limits)
    state.update(good(position=(0.0, 0.0)), tick=0)
    state.update(good(position=(0.14, 0.0)), tick=1)  # 0.1 m/tick + 0.05 margin: fine
    assert state.evaluate(1) == ()
    state.update(good(position=(5.0, 0.0)), tick=2)  # teleport
    assert state.evaluate(2) == (failsafe.IMPLAUSIBLE_POSITION,)
    state.update(good(position=(0.2, 0.0)), tick=3)  # measured from the last good fix (tick 1)
    assert state.evaluate(3) == ()


def test_a_genuine_relocation_is_accepted_once_the_allowance_has_grown():
    state = SensorState(SensorLimits(max_speed_mps=1.0, position_jump_margin_m=0.0, period_s=0.1))
    state.update(good(position=(0.0, 0.0)), tick=0)
    state.update(good(position=(1.0, 0.0)), tick=5)  # 5 ticks × 0.1 m < 1 m
    assert state.evaluate(5) == (failsafe.IMPLAUSIBLE_POSITION,)
    state.update(good(position=(1.0, 0.0)), tick=10)  # 10 ticks × 0.1 m = 1 m
    assert state.evaluate(10) == ()


@pytest.mark.parametrize("heading", [math.nan, math.inf, -math.inf])
def test_non_finite_heading_is_implausible(heading):
    state = SensorState()
    state.update([*good(), HeadingReading(heading)], tick=0)
    assert state.evaluate(0) == (failsafe.IMPLAUSIBLE_HEADING,)


def test_heading_is_wrapped():
    state = SensorState()
    state.update(good(heading=3 * math.pi / 2), tick=0)
    assert state.heading_rad == pytest.approx(-math.pi / 2)


def test_a_sonar_only_controller_needs_no_position():
    state = SensorState(SensorLimits(require_position=False, require_heading=False))
    state.update([SonarReading(s, 50) for s in Sonar], tick=0)
    assert state.evaluate(0) == ()
    assert not state.position_usable(0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"stale_ticks": 0},
        {"min_range_cm": 10, "max_range_cm": 5},
        {"workspace_ne_m": (1.0, -1.0, 0.0, 1.0)},
        {"workspace_ne_m": (0.0, math.inf, 0.0, 1.0)},
        {"max_speed_mps": -1.0},
        {"period_s": math.nan},
    ],
)
def test_bad_limits_raise_value_error(kwargs):
    with pytest.raises(ValueError):
        SensorLimits(**kwargs)


def test_failsafe_counts_ticks_by_reason_and_aggregate():
    fs = Failsafe()
    assert fs.assess(("sonar_stale:left", failsafe.POSITION_STALE))
    assert fs.assess(("sonar_stale:right",))
    assert not fs.assess(())
    assert fs.counts["sonar_stale"] == 2
    assert fs.counts["sonar_stale:left"] == 1
    assert fs.counts[failsafe.POSITION_STALE] == 1
    assert (fs.stop_events, fs.resumes) == (0, 1)  # started stopped
    assert fs.assess((failsafe.HEADING_MISSING,))
    assert fs.stop_events == 1


def test_failsafe_aggregate_counts_ticks_not_sonars():
    fs = Failsafe()
    stale = tuple(failsafe.sonar_reason(failsafe.SONAR_STALE, s) for s in Sonar)
    for _ in range(4):
        assert fs.assess((*stale, failsafe.sonar_reason(failsafe.IMPLAUSIBLE_RANGE, Sonar.LEFT)))
    assert fs.counts[failsafe.SONAR_STALE] == 4  # four ticks, however many sonars were stale
    assert fs.counts[failsafe.IMPLAUSIBLE_RANGE] == 4
    assert all(fs.counts[key] == 4 for key in stale)


readings = st.one_of(
    st.builds(SonarReading, st.sampled_from(list(Sonar)), st.integers(-(2**20), 2**20)),
    st.builds(PositionFix, st.floats(allow_nan=True), st.floats(allow_nan=True)),
    st.builds(HeadingReading, st.floats(allow_nan=True)),
)


@given(st.lists(st.lists(readings, max_size=8), max_size=6))
def test_nothing_unusable_passes_evaluate(ticks):
    """Whatever arrives, a tick that evaluate clears has plausible ranges and a fresh, finite position."""
    limits = SensorLimits()
    state = SensorState(limits)
    for tick, batch in enumerate(ticks):
        state.update(batch, tick)
        if state.evaluate(tick) == ():
            assert all(limits.min_range_cm <= r <= limits.max_range_cm for r in state.ranges_cm())
            assert state.position_usable(tick) and state.heading_usable(tick)
            assert state.position is not None and all(math.isfinite(v) for v in state.position)
            assert state.heading_rad is not None and math.isfinite(state.heading_rad)
