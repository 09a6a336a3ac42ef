"""The fault matrix: the new fault kinds, the escape definition, and every fault × link row."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Final

import pytest

from hil.fault_matrix import FAULTS, MatrixFault, escapes, main, run_cell
from hil.wire.faults import FaultConfig, FaultRule, GroundTruth

pytestmark = pytest.mark.usefixtures("no_leaks")


PLAIN_TOO: Final = frozenset({"corrupt", "stuck", "garbage burst", "reboot"})
"""Rows also run plain (--insecure): those whose secured behaviour differs (mac rejections, secured ids, the
reboot's restored freshness value against the plain counter's confirmation)."""


def _cells() -> list[Any]:
    return [
        pytest.param(fault, link, secured, id=f"{fault.name.replace(' ', '_')}-{link}{'' if secured else '-plain'}")
        for fault in FAULTS
        for link in ("can", "serial", "mavlink")
        for secured in (True, False)
        if secured or fault.name in PLAIN_TOO
    ]


@pytest.mark.parametrize(("fault", "link", "secured"), _cells())
def test_every_fault_on_every_link_stops_resumes_and_never_acts_on_a_bad_frame(
    fault: MatrixFault, link: str, secured: bool, tmp_path: Path
) -> None:
    row = run_cell(fault, link, seed=1, steps=160, trace_dir=tmp_path, secured=secured)
    assert row["result"] == "PASS", row["failures"]
    assert row["secured"] is secured


def test_on_a_secured_link_faults_show_as_the_secured_receiver_sees_them(tmp_path: Path) -> None:
    by_name = {fault.name: fault for fault in FAULTS}
    corrupt = run_cell(by_name["corrupt"], "can", 1, 160, tmp_path)
    # the CRC-8 covers bytes 0..6: a flip in FreshnessHigh or the MAC is caught by the MAC alone
    assert corrupt["rejected"]["mac"] > 0 and corrupt["rejected"]["checksum"] > 0
    assert not corrupt["rejected"].get("unauthenticated")
    for link in ("can", "serial"):
        reboot = run_cell(by_name["reboot"], link, 1, 160, tmp_path)
        # the node restores its freshness value ahead of what it sent: taken at once, no confirmation
        assert reboot["ticks_to_resume"] <= 1 and not reboot["events"].get("reboot"), reboot
        assert not reboot["rejected"].get("unauthenticated") and not reboot["rejected"].get("mac")
        assert any(v for k, v in reboot["events"].items() if k.endswith("_jump"))


def test_a_secured_node_that_restarts_its_freshness_value_is_locked_out(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from controller.freshness import Freshness

    monkeypatch.setattr(Freshness, "after_crash", lambda self: Freshness())  # the node forgets: FV from 0
    row = run_cell({fault.name: fault for fault in FAULTS}["reboot"], "can", 1, 160, tmp_path)
    assert row["result"] == "FAIL" and row["ticks_to_resume"] is None  # never resyncs, by design
    assert row["rejected"]["alive_backwards"] > 10 and not row["events"].get("reboot")
    assert row["escapes"] == 0


@pytest.mark.parametrize(
    ("text", "rule"),
    [
        ("foreign=@100+20/3", FaultRule("foreign", "all", 0.0, 100, 20, units=3)),
        ("garbage.sonar=0.01", FaultRule("garbage", "sonar", 0.01, None, 5)),
        ("reorder=@10+6", FaultRule("reorder", "all", 0.0, 10, 6)),
        ("reboot=@50+4", FaultRule("reboot", "all", 0.0, 50, 4)),
        ("reboot=0.01/7", FaultRule("reboot", "all", 0.01, None, 7)),
    ],
)
def test_new_fault_kinds_parse(text: str, rule: FaultRule) -> None:
    assert FaultConfig.parse(text).rules == (rule,)


@pytest.mark.parametrize("text", ["reboot.sonar=@5+2", "garbage=@5+0", "foreign=@5+2/-1", "drop=@5+2/3"])
def test_bad_new_fault_specs_raise_value_error(text: str) -> None:
    with pytest.raises(ValueError):
        FaultConfig.parse(text)


def _truth(sent: list[tuple[int, int]], ticks: int = 8) -> GroundTruth:
    """Every sensor sampled as ``tick`` (ranges 100 + tick), genuine units ``(arrival, sample)`` for all."""
    names = frozenset({"left", "front", "right", "position", "heading"})
    samples = [
        {"left": 100 + t, "front": 100 + t, "right": 100 + t, "position": (0.01 * t, 0.0), "heading": 0.1 * t}
        for t in range(ticks)
    ]
    return GroundTruth(samples, [(arrival, sample, names) for arrival, sample in sent])


def _row(tick: int, used: int, mode: str = "GOAL") -> dict[str, Any]:
    """A trace record of ``tick`` whose every reading is the sample of tick ``used``."""
    value = 100 + used
    inputs = {"ranges_cm": [value] * 3, "position_ne_m": [0.01 * used, 0.0], "heading_rad": 0.1 * used, "ages": {}}
    return {"tick": tick, "inputs": inputs, "decision": {"mode": mode}}


def test_escapes_are_zero_when_the_controller_drives_on_the_newest_fresh_sample() -> None:
    truth = _truth([(t, t) for t in range(6)])
    assert escapes([_row(t, t) for t in range(6)], truth)["ticks"] == 0
    # missing the newest for a tick or two is fine while the older one is fresh and nothing newer arrived
    gap = _truth([(0, 0), (1, 1), (3, 3)])
    assert escapes([_row(0, 0), _row(1, 1), _row(2, 1), _row(3, 3)], gap)["ticks"] == 0


def test_escapes_count_stale_superseded_and_not_genuine_readings_on_driving_ticks_only() -> None:
    delayed = _truth([(0, 0), (4, 1)])  # sample 1 arrives at tick 4: three ticks old
    assert escapes([_row(4, 1)], delayed)["by_kind"] == {"stale": 5}
    reordered = _truth([(0, 0), (1, 1), (2, 2), (2, 1)])  # tick 1's frame sent after tick 2's
    assert escapes([_row(2, 1)], reordered)["by_kind"] == {"superseded": 5}
    foreign = _truth([(0, 0)])
    found = escapes([_row(0, 5)], foreign)  # a value the plant never sent
    assert found["ticks"] == 1 and found["by_kind"] == {"not_genuine": 5}
    assert escapes([_row(4, 1, mode="STOP")], delayed)["ticks"] == 0, "stopping on bad data is what must happen"


def test_the_new_kinds_reach_the_controller_as_the_link_sees_them(tmp_path: Path) -> None:
    by_name = {fault.name: fault for fault in FAULTS}
    serial = run_cell(by_name["foreign traffic"], "serial", 1, 160, tmp_path)
    assert serial["rejected"]["garbage"] == serial["injected"] == 40  # NMEA between binary frames
    mavlink = run_cell(by_name["foreign traffic"], "mavlink", 1, 160, tmp_path)
    assert mavlink["events"]["foreign_address"] == 40  # another UDP sender: dropped unparsed, never answered
    reboot = run_cell(by_name["reboot"], "mavlink", 1, 160, tmp_path)
    assert reboot["rejected"]["time_backwards"] > 0 and reboot["events"]["reboot"] >= 1
    assert reboot["injected_all"]["reboot_ticks"] == 6


def test_the_matrix_cli_writes_json_and_markdown_and_fails_on_a_failing_row(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "m.json"
    assert main(["--json", str(target), "--links", "serial", "--faults", "none", "drop", "--steps", "140"]) == 0
    assert "| drop | serial |" in target.with_suffix(".md").read_text()
    report = json.loads(target.read_text())
    assert report["config"]["authenticated"] and all(row["secured"] for row in report["rows"])
    assert main(["--json", str(target), "--links", "serial", "--faults", "drop", "--steps", "140", "--insecure"]) == 0
    assert not json.loads(target.read_text())["rows"][0]["secured"]
    assert "plain (--insecure)" in target.with_suffix(".md").read_text()
    monkeypatch.setattr("hil.fault_matrix.STOP_WITHIN", 0)  # no controller can STOP within 0 ticks: a failing row
    assert main(["--json", str(target), "--links", "serial", "--faults", "drop", "--steps", "140"]) == 1
