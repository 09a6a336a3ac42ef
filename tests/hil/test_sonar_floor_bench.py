"""The bench simulates a sonar model's floor: the plant reads anything nearer as the floor, the controller takes a
reading at the floor as blocked; the ideal sensor (the default) is the plant as it always was."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.messages import RANGE_MAX_CM, Mode
from controller.policies import TablePolicy
from controller.trace import read_trace
from hil.cli import build_parser, options_from_args
from hil.lockstep import run_lockstep
from hil.trial import IDEAL_SONAR, SONAR_MODELS, TrialSpec, controller_config, plant_with_sonar, sonar_floor_cm
from sim_stub.plant import PlantConfig

pytestmark = pytest.mark.usefixtures("no_leaks")


def test_the_ideal_sensor_is_the_plant_and_the_controller_as_they_were() -> None:
    spec = TrialSpec("free", 50, 3)
    assert spec.sonar == IDEAL_SONAR and SONAR_MODELS == ("ideal", "xl", "lv", "hrlv")
    assert plant_with_sonar(PlantConfig(), IDEAL_SONAR) == PlantConfig()
    assert spec.make_plant().config == PlantConfig()
    assert controller_config(spec.scenario()) == controller_config(spec.scenario(), IDEAL_SONAR)
    assert controller_config(spec.scenario()).sonar_floor_cm is None  # the link's: 0 on the bench's links


@pytest.mark.parametrize(("sonar", "floor"), [("xl", 20), ("lv", 15), ("hrlv", 30)])
def test_each_model_sets_the_plants_and_the_controllers_floor(sonar: str, floor: int) -> None:
    spec = TrialSpec("free", 50, 3, sonar=sonar)
    assert sonar_floor_cm(sonar) == floor
    assert spec.make_plant().config.sonar.min_range_cm == floor
    assert controller_config(spec.scenario(), sonar).sonar_floor_cm == floor


def test_an_unknown_sonar_is_refused() -> None:
    with pytest.raises(ValueError, match="ideal, xl, lv, hrlv"):
        sonar_floor_cm("ez0")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--sonar", "ez0"])


def test_the_cli_passes_the_sonar_on() -> None:
    assert options_from_args(build_parser().parse_args([])).sonar == IDEAL_SONAR
    assert options_from_args(build_parser().parse_args(["--sonar", "hrlv"])).sonar == "hrlv"
    assert options_from_args(build_parser().parse_args(["--sonar", "xl", "--firmware", "host"])).sonar == "xl"


def test_an_hrlv_trial_reads_nothing_below_30_cm_and_avoids_at_30(tmp_path: Path) -> None:
    """Development seed, a cluttered room: the robot comes within the HRLV's floor and must avoid there."""
    spec = TrialSpec("regular", 150, 10_004, step_limit=600, sonar="hrlv", trace_path=tmp_path / "t.jsonl")
    run_lockstep(spec, TablePolicy())
    records = read_trace(tmp_path / "t.jsonl").records
    at_floor = 0
    for record in records[:-1]:  # the last is the final STOP
        ranges = [r for r in (record.left_cm, record.front_cm, record.right_cm) if r not in (None, RANGE_MAX_CM)]
        assert all(r >= 30 for r in ranges), "the plant reads anything nearer as the floor"
        if record.mode != Mode.STOP and any(r == 30 for r in ranges):
            at_floor += 1
            assert record.mode == Mode.AVOID, f"tick {record.tick}: a reading at the floor is blocked"
    assert at_floor > 0, "the trial never came within the floor: it tests nothing"
