"""The secured C step ≡ the Python Controller on authenticated traffic with an attacker's frames mixed in.

The small version of ``make sil-equivalence``'s keyed runs (``python -m hil.firmware.oracle --keyed``): the
same in-memory key for the Python link and the C step, the robot's frames made by the secured encoders,
forgeries, guessed MACs, bit flips with the CRC fixed, replays, plain frames, truncated frames, garbage and
reflections among them; every output byte and every rejection count compared.
"""

from __future__ import annotations

import random
from pathlib import Path

from controller.firmware import FirmwareStep
from controller.keys import random_key
from hil.firmware.compare import frames_difference, random_config
from hil.firmware.oracle import PythonStep, run_oracle, secured_can_run, secured_traffic
from hil.firmware.serial_oracle import PythonSerialStep, secured_serial_run, secured_serial_traffic

ATTACKS_CAN = {"mac", "unauthenticated", "alive_repeat", "alive_backwards", "unexpected_type", "dlc", "checksum"}
ATTACKS_SERIAL = {"mac", "unauthenticated", "seq_repeat", "seq_backwards", "unexpected_type", "length", "checksum"}


def test_keyed_can_traffic_with_attacks_is_byte_identical(library: Path) -> None:
    result = run_oracle(4000, seed=3, library=library, run=secured_can_run, name="can-keyed")
    assert result.differing_bytes == 0, result.first_difference
    assert result.ticks == 4000 and result.frames > 4000
    assert set(result.rejected) >= ATTACKS_CAN  # every attack reached its check in both


def test_keyed_serial_traffic_with_attacks_is_byte_identical(library: Path) -> None:
    result = run_oracle(4000, seed=3, library=library, run=secured_serial_run, name="serial-keyed")
    assert result.differing_bytes == 0, result.first_difference
    assert result.ticks == 4000 and result.frames >= 4000
    assert set(result.rejected) >= ATTACKS_SERIAL


def test_the_genuine_secured_frames_drive_the_robot() -> None:
    """The keyed traffic is not all rejected: the robot's authentic frames make every mode occur."""
    rng, key, attacker = random.Random(7), random_key("test"), random_key("attacker")
    modes: set[int] = set()
    for _ in range(12):
        config = random_config(rng)
        model = PythonStep(config, key=key)
        for tick, frames in enumerate(secured_traffic(rng, config, 1500, key, attacker)):
            modes.add(model.step(frames, tick)[0][1][0])
        serial = PythonSerialStep(config, key=key)
        for tick, data in enumerate(secured_serial_traffic(rng, config, 500, key, attacker)):
            modes.add(serial.step(data, tick)[5])
        if modes == {0, 1, 2, 3}:
            break
    assert modes == {0, 1, 2, 3}  # STOP, AVOID, GOAL, ARRIVED


def test_the_keyed_oracle_notices_a_step_under_another_key(library: Path) -> None:
    """A C step keyed otherwise rejects the robot's frames as ``mac`` and tags its own differently."""
    rng, key, attacker = random.Random(2), random_key("test"), random_key("attacker")
    config = random_config(rng)
    model, firmware = PythonStep(config, key=key), FirmwareStep(library, config)
    firmware.set_key(random_key("other"))
    differing = sum(
        frames_difference(model.step(f, k), firmware.step(f, k))
        for k, f in enumerate(secured_traffic(rng, config, 300, key, attacker))
    )
    assert differing > 0
    assert firmware.rejected["mac"] > 100
    assert "mac" not in model.link.rejected or model.link.rejected["mac"] < firmware.rejected["mac"]


def test_the_step_counts_every_frame_taken_or_rejected(library: Path) -> None:
    """``pqlf_state.accepted`` (the attack matrix's count for the C step): every CAN frame is taken or rejected."""
    rng, key, attacker = random.Random(11), random_key("test"), random_key("attacker")
    config = random_config(rng)
    firmware, offered = FirmwareStep(library, config), 0
    firmware.set_key(key)
    for tick, frames in enumerate(secured_traffic(rng, config, 1000, key, attacker)):
        firmware.step(frames, tick)
        offered += len(frames)
    assert firmware.accepted > 1000 and firmware.accepted + sum(firmware.rejected.values()) == offered
