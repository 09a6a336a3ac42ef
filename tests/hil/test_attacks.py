"""The attack matrix: an attacker without the key moves nothing, and a jam only stops the robot."""

from __future__ import annotations

import pytest

from controller.keys import random_key
from hil import attacks

ROWS = ("follower", "replay after", "downgrade", "jam")


@pytest.mark.parametrize("kind", ["can", "serial"])
def test_no_attack_is_accepted_or_moves_the_robot_and_a_jam_stops_and_resumes(kind: str) -> None:
    key, foreign = random_key(), random_key()
    chosen = [a for a in attacks.attacks(foreign) if a.name.startswith(ROWS)]
    assert len(chosen) == len(ROWS)
    for attack in chosen:
        row = attacks.run_row(kind, attack, key)
        assert row.injected >= attacks.ATTACK_TICKS and row.accepted == 0 and row.motion_ticks == 0, row
        if attack.jam:
            assert row.ticks_to_stop is not None and row.ticks_to_stop <= 3 and row.ticks_to_resume == 1, row
        else:
            assert row.ticks_to_stop is None, row
        assert attacks.verdict(row)


def test_commands_forged_to_the_robot_are_refused() -> None:
    for row in attacks.robot_rows("can", random_key()):
        assert row.injected == attacks.ATTACK_TICKS and row.accepted == 0 and row.motion_ticks == 0, row


def test_a_row_with_an_accepted_frame_fails() -> None:
    row = attacks.Row("can", "x", injected=40, accepted=1)
    assert not attacks.verdict(row)


@pytest.mark.parametrize("kind", ["can", "serial"])
def test_the_c_step_accepts_no_attack_and_a_jam_stops_and_resumes(kind: str) -> None:
    """The rows against the C step (``--firmware host``), whose link layer (CRC, MAC, freshness) is in C."""
    key, foreign = random_key(), random_key()
    for attack in [a for a in attacks.attacks(foreign) if a.name.startswith(ROWS)]:
        row = attacks.run_row(kind, attack, key, firmware="host")
        assert row.controller == "host" and row.injected >= attacks.ATTACK_TICKS, row
        assert row.accepted == 0 and row.motion_ticks == 0 and attacks.verdict(row), row


@pytest.mark.parametrize("kind", ["can", "serial"])
def test_the_c_rows_count_a_forgery_made_with_the_real_key(kind: str) -> None:
    """An attacker who has the key is not one the links defend against: its frames are taken, and the C
    step's count of accepted frames (``pqlf_state.accepted``) shows it, so a C row can fail."""
    key = random_key()
    forger = next(a for a in attacks.attacks(key) if a.name == "wrong key")
    row = attacks.run_row(kind, forger, key, firmware="host")
    assert row.accepted > 0 and row.motion_ticks > 0 and not attacks.verdict(row), row
