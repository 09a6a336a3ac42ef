"""Delayed frames on the bench never make old data current, on every link.

``delay=@100+10/5`` holds every sensor frame of ticks 100-109 back five ticks: on ticks
105-109 only the frames of ticks 100-104 arrive. The controller must not drive on them: it
stays stopped (its data stays that of tick 99, aging) and resumes on tick 110 with the frames of
that tick, while the late frames of ticks 105-109 are rejected as behind the newest one.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from controller.policies import TablePolicy
from hil.lockstep import run_lockstep
from hil.trial import TrialSpec
from hil.wire.faults import FaultConfig
from sim_stub.plant import PlantConfig
from sim_stub.sensors import SonarConfig

pytestmark = pytest.mark.usefixtures("no_leaks")

QUIET = PlantConfig(sonar=SonarConfig(dropout_prob=0.0))
PREFIX = {"can": "alive", "serial": "seq", "mavlink": "time"}


def _run(link: str, spec: str, trace: Path) -> tuple[dict, dict[int, dict]]:
    trial = TrialSpec(
        "free", 50, 1, link, step_limit=160, faults=FaultConfig.parse(spec, 1), plant=QUIET, trace_path=trace
    )
    record = run_lockstep(trial, TablePolicy())
    rows = (json.loads(line) for line in trace.read_text().splitlines())
    return record, {row["tick"]: row for row in rows if "tick" in row}


@pytest.mark.parametrize("link", ["can", "serial", "mavlink"])
def test_delayed_frames_never_move_the_robot(link: str, tmp_path: Path) -> None:
    record, rows = _run(link, "delay=@100+10/5", tmp_path / "trace.jsonl")
    before = rows[99]["inputs"]
    for tick in range(105, 110):  # only the frames of ticks 100-104 arrive now
        row = rows[tick]
        assert row["decision"]["mode"] == "STOP" and row["command"]["speed_mps"] == 0.0, row
        assert row["inputs"]["position_ne_m"] == before["position_ne_m"], "an old fix became current"
        assert min(row["inputs"]["ages"].values()) == tick - 99
    resumed = rows[110]
    assert resumed["decision"]["mode"] != "STOP" and set(resumed["inputs"]["ages"].values()) == {0}
    rejected = record["controller"]["link_rejected"]
    assert rejected[f"{PREFIX[link]}_late"] > 0 and rejected[f"{PREFIX[link]}_backwards"] > 0


def test_one_delayed_sensor_stops_the_robot_while_the_others_are_fresh(tmp_path: Path) -> None:
    """Position frames two ticks late (the sonars and heading on time): the fix goes stale, never old."""
    record, rows = _run("can", "delay.position=@100+10/2", tmp_path / "trace.jsonl")
    for tick in range(100, 112):
        age = rows[tick]["inputs"]["ages"]["position"]
        assert age == tick - 99 or (tick >= 110 and age == 0), (tick, age)
    # the fixes of ticks 100-108 arrive behind schedule; the one of 109 behind tick 110's
    assert record["controller"]["link_rejected"] == {"alive_late": 9, "alive_backwards": 1}
