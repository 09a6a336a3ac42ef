"""The bench's scripts run and their output has the promised shape (figures are not checked here)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil import speed
from hil import timing as realtime_check

pytestmark = pytest.mark.usefixtures("no_leaks")


def test_the_speed_script_reports_ticks_per_second(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert speed.main(["--ticks", "200", "--policy", "table", "--json", str(tmp_path / "speed.json")]) == 0
    assert "simulated ticks/s" in capsys.readouterr().out
    result = json.loads((tmp_path / "speed.json").read_text())
    assert result["ticks"] >= 200 and result["ticks_per_s"] > 0 and result["plant_only_ticks_per_s"] > 0
    assert result["link"] == "can" and isinstance(result["meets_target"], bool)


@pytest.mark.slow
@pytest.mark.parametrize("link", ["can", "serial", "mavlink"])
def test_the_realtime_check_reports_period_error_and_long_loops(
    link: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Ten real ticks (1 s) per link: the plant in a thread (CAN) or a process (serial, MAVLink)."""
    out = tmp_path / "rt.json"
    argv = ["--ticks", "10", "--link", link, "--policy", "table", "--json", str(out), "--faults", "drop=@4+3"]
    assert realtime_check.main(argv) == 0
    assert "period error: p50" in capsys.readouterr().out
    result = json.loads(out.read_text())
    assert result["ticks"] == 10 and result["link"] == link
    assert set(result["period_error_ns"]) == {"p50", "p99", "max"}
    per_tick = {"can": 3, "serial": 2, "mavlink": 5}[link]  # sensor frames a tick (+ MAVLink heartbeats)
    assert isinstance(result["long_loops"], int) and result["faults"]["drop"] >= 3 * per_tick
    assert result["failsafe"]["sonar_stale"] >= 1  # the dropped window stopped it
    assert result["robot"]["commands_received"] >= 8
