"""The counter rule every link shares (CounterCheck): order, schedule, and confirmed new bases."""

from __future__ import annotations

from collections import Counter

import pytest

from controller.codecs.common import CONFIRM_FRAMES, CounterCheck
from controller.errors import FrameError


class Clock:
    """The receiver's tick, set by the test."""

    def __init__(self) -> None:
        self.tick = 0

    def __call__(self) -> int:
        return self.tick


def _reason(check: CounterCheck[str], value: int) -> str | None:
    try:
        check.check("k", value)
    except FrameError as error:
        return error.reason
    return None


def test_repeats_and_backwards_steps_are_rejected_and_never_move_the_reference() -> None:
    events: Counter[str] = Counter()
    check: CounterCheck[str] = CounterCheck(256, "alive", events)
    assert [_reason(check, v) for v in (250, 251, 251, 249, 200, 123, 252, 0, 255)] == [
        None,
        None,
        "alive_repeat",
        "alive_backwards",
        "alive_backwards",
        "alive_backwards",  # 128 behind 251: the half window below
        None,
        None,  # a jump across the wrap is ahead
        "alive_backwards",
    ]
    assert events["alive_jump"] == 1
    assert _reason(check, 5) is None  # counters per key: another key is not affected either


def test_a_frame_behind_its_schedule_is_late_even_when_its_counter_is_ahead() -> None:
    clock = Clock()
    check: CounterCheck[str] = CounterCheck(256, "seq", Counter(), clock=clock)
    assert _reason(check, 10) is None
    clock.tick = 6  # five silent ticks, then the frame sent one tick after the last one
    assert _reason(check, 11) == "seq_late"
    assert _reason(check, 12) == "seq_late"
    assert _reason(check, 16) is None  # the frame of this very tick
    clock.tick = 8
    assert _reason(check, 17) is None  # one tick behind schedule: jitter
    clock.tick = 9
    assert _reason(check, 18) is None  # still on the old schedule: lateness does not accumulate


def test_a_backlog_read_at_half_its_rate_is_rejected() -> None:
    clock = Clock()
    check: CounterCheck[str] = CounterCheck(256, "alive", Counter(), clock=clock)
    verdicts = []
    for k in range(20):
        clock.tick = 2 * k  # one frame every second tick: the queue grows by one frame per two ticks
        verdicts.append(_reason(check, k))
    assert verdicts[:2] == [None, None] and set(verdicts[3:]) == {"alive_late"}


def test_a_gap_in_the_count_is_accepted_at_once() -> None:
    """A silent sensor whose counter kept counting (the cycle count) resumes on its first frame."""
    clock = Clock()
    events: Counter[str] = Counter()
    check: CounterCheck[str] = CounterCheck(256, "alive", events, clock=clock)
    assert _reason(check, 0) is None
    clock.tick = 7
    assert _reason(check, 7) is None
    assert events["alive_jump"] == 1


def test_a_reboot_is_taken_after_the_confirmation_and_counted() -> None:
    clock = Clock()
    events: Counter[str] = Counter()
    check: CounterCheck[str] = CounterCheck(256, "alive", events, clock=clock)
    assert _reason(check, 90) is None
    verdicts = []
    for k in range(CONFIRM_FRAMES):  # the sender restarts at 0, one frame per tick
        clock.tick = 1 + k
        verdicts.append(_reason(check, k))
    assert verdicts == ["alive_backwards"] * (CONFIRM_FRAMES - 1) + [None]
    assert events["reboot"] == 1
    clock.tick += 1
    assert _reason(check, CONFIRM_FRAMES) is None
    assert _reason(check, 200) == "alive_backwards"  # the old count is now behind
    assert events["reboot"] == 1


def test_old_frames_delivered_at_once_never_confirm_a_new_base() -> None:
    clock = Clock()
    events: Counter[str] = Counter()
    check: CounterCheck[str] = CounterCheck(256, "alive", events, clock=clock)
    assert _reason(check, 100) is None
    clock.tick = 1
    assert _reason(check, 101) is None
    clock.tick = 2
    assert {_reason(check, v) for v in range(60, 60 + 3 * CONFIRM_FRAMES)} == {"alive_backwards"}
    assert events["reboot"] == 0


def test_a_stream_steadily_late_is_resynchronised_only_after_the_confirmation() -> None:
    clock = Clock()
    events: Counter[str] = Counter()
    check: CounterCheck[str] = CounterCheck(256, "alive", events, clock=clock)
    assert _reason(check, 0) is None
    verdicts = []
    for k in range(1, CONFIRM_FRAMES + 1):  # from now on every frame arrives five ticks late
        clock.tick = 5 + k
        verdicts.append(_reason(check, k))
    assert verdicts == ["alive_late"] * (CONFIRM_FRAMES - 1) + [None]
    assert events["resync"] == 1


def test_the_reference_expires_after_half_a_window_of_silence() -> None:
    clock = Clock()
    check: CounterCheck[str] = CounterCheck(256, "alive", Counter(), clock=clock)
    assert _reason(check, 0) is None
    clock.tick = 200  # the count has wrapped in between: 200 ahead and 56 behind look alike
    assert _reason(check, 200) == "alive_late"


def test_timestamps_count_in_their_own_units() -> None:
    clock = Clock()
    check: CounterCheck[str] = CounterCheck(1 << 32, "time", Counter(), clock=clock, units_per_tick=100)
    assert _reason(check, 1_000) is None
    clock.tick = 1
    assert _reason(check, 1_100) is None
    clock.tick = 4
    assert _reason(check, 1_150) == "time_late"  # 250 ms behind: more than one period
    assert _reason(check, 1_400) is None


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="modulus"):
        CounterCheck(2, "x", Counter())
