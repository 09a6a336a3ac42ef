"""The MAVLink attack rows, run against a real controller loop over pymavlink on 127.0.0.1."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.keys import generate_key, load_key
from controller.security import Key
from hil.attacks_mavlink import ATTACK_NAMES, ATTACKS, markdown, run_attack, run_attacks

BY_NAME = {attack.name: attack for attack in ATTACKS}
ROW_KEYS = {"link", "attack", "injected", "accepted", "motion_ticks", "ticks_to_stop", "ticks_to_resume"}


@pytest.fixture
def keys(tmp_path: Path) -> tuple[Key, Key]:
    return load_key(generate_key(tmp_path / "link.key")), load_key(generate_key(tmp_path / "attacker.key"))


def test_no_attack_on_the_signed_link_is_accepted_moves_or_stops_the_robot(keys: tuple[Key, Key]) -> None:
    key, wrong = keys
    rows = run_attacks(key, wrong)
    assert [r["attack"] for r in rows] == list(ATTACK_NAMES)
    for row in rows:
        assert set(row) >= ROW_KEYS and row["link"] == "mavlink" and row["signed"]
        assert row["injected"] > 0, row
        assert (row["accepted"], row["motion_ticks"], row["ticks_to_stop"]) == (0, 0, None), row
        assert row["ticks_to_resume"] == 0, row
        assert sum(row["rejected"].values()) >= 1, row
    fuzz = rows[ATTACK_NAMES.index("fuzz: mutated signed frames")]
    assert fuzz["injected"] >= 10_000
    assert "| mavlink | yes | bad signature, timestamp 2^48-10 | 1 | 0 | 0 | never | 0 |" in markdown(rows)


@pytest.mark.parametrize(
    "name", ["unsigned, spoofed peer address", "tampered, CRC fixed", "bad signature, timestamp 2^48-10"]
)
def test_the_same_attacks_on_the_plain_link_do_move_the_robot(keys: tuple[Key, Key], name: str) -> None:
    """The rows can fail: unsigned, the forgeries are taken and the controller drives toward the obstacle."""
    row = run_attack(BY_NAME[name], None, keys[1])
    assert row["accepted"] >= 1 and row["motion_ticks"] >= 1


def test_a_squatting_port_becomes_the_peer_of_the_plain_link_only(keys: tuple[Key, Key]) -> None:
    squat = BY_NAME["peer squat: another port with the peer's sysid, first"]
    plain = run_attack(squat, None, keys[1])
    assert plain["accepted"] == 20 and plain["motion_ticks"] > 5  # the attacker was the peer
    assert plain["ticks_to_stop"] is not None and plain["ticks_to_resume"] is not None
    signed = run_attack(squat, *keys)
    assert (signed["accepted"], signed["motion_ticks"]) == (0, 0)
    assert signed["rejected"] == {"signature": 5}  # tick 0's, heard first; then the real peer was bound
