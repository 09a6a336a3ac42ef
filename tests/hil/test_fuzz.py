"""The slice of ``make fuzz`` in ``make test``: 15,000 inputs per target (1.5 %), secured ones too; 0 escapes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.fuzz import TARGETS, main, run

pytestmark = pytest.mark.usefixtures("no_leaks")

SLICE = 15_000


@pytest.mark.parametrize("target", TARGETS)
def test_fuzzing_finds_no_escape(target: str) -> None:
    result = run(target, SLICE, seed=0)
    assert result.inputs == SLICE and result.accepted > 0 and sum(result.rejected.values()) > 0
    assert result.escapes == 0, result.examples


def test_the_same_seed_fuzzes_the_same_inputs() -> None:
    first, again = run("serial-binary", 3000, seed=7), run("serial-binary", 3000, seed=7)
    assert (first.accepted, first.rejected) == (again.accepted, again.rejected)
    assert run("serial-binary", 3000, seed=8).rejected != first.rejected


def test_the_fuzzer_catches_a_decoder_that_accepts_a_bad_frame(monkeypatch: pytest.MonkeyPatch) -> None:
    from controller.codecs import can_codec

    monkeypatch.setattr(can_codec.FrameLayout, "checksum", lambda self, data: data[7])  # a decoder with no CRC check
    assert run("can", 3000, seed=0).escapes > 0


def test_the_cli_prints_a_summary_and_writes_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "fuzz" / "fuzz.json"
    assert main(["--inputs", "500", "--targets", "can", "serial-ascii", "--json", str(target)]) == 0
    report = json.loads(target.read_text())
    assert report["escapes"] == 0 and [t["target"] for t in report["targets"]] == ["can", "serial-ascii"]
    assert "0 escapes" in capsys.readouterr().out


@pytest.mark.parametrize("target", ["can-sec", "serial-sec", "mavlink-sign"])
def test_the_fuzzer_catches_a_secured_decoder_that_skips_the_mac(target: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from controller.links import mavlink_signing
    from controller.security import Key

    monkeypatch.setattr(Key, "verify", lambda self, message, tag: True)  # CAN and serial: any MAC passes
    monkeypatch.setattr(mavlink_signing.hmac, "compare_digest", lambda a, b: True)  # MAVLink: any signature
    result = run(target, 3000, seed=0)
    assert result.escapes > 0 and any("not made under the key" in e for e in result.examples), result.examples


def test_the_fuzzer_catches_a_secured_decoder_that_takes_replays(monkeypatch: pytest.MonkeyPatch) -> None:
    from controller.codecs.common import CounterCheck

    monkeypatch.setattr(CounterCheck, "check", lambda self, key, value: None)  # no freshness rule at all
    result = run("can-sec", 3000, seed=0)
    assert result.escapes > 0 and any("stale" in e for e in result.examples), result.examples
