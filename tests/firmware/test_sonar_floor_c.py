"""The C step applies the sonar floor as the Python model does: a front obstacle at 10 cm, read at the XL's 20 cm
or the HRLV's 30 cm floor, gives AVOID with the floor configured and GOAL without it (the defect); its default
is the generated one, the Python config's; and bench trials with a simulated floor run the same commands."""

from __future__ import annotations

import ctypes
from dataclasses import replace
from pathlib import Path

import pytest

from controller.firmware import Config, FirmwareStep, Frame, integer_config
from controller.loop import ControllerConfig
from controller.messages import Mode
from controller.policies import TablePolicy
from hil.firmware.oracle import PythonStep, crafted
from hil.lockstep import run_lockstep
from hil.trial import TrialSpec

GOAL_AHEAD = (5.0, 0.0)
"""North of a robot at the origin heading north: with nothing blocked it steers to the goal."""


def tick_frames(ranges: tuple[int, int, int], alive: int) -> list[Frame]:
    left, front, right = ranges
    return [
        crafted("SONAR_RANGES", {"Left": left, "Front": front, "Right": right, "AliveCounter": alive}),
        crafted("POSITION", {"North": 0, "East": 0, "AliveCounter": alive}),
        crafted("HEADING", {"Heading": 0, "AliveCounter": alive}),
    ]


@pytest.mark.parametrize("floor", [20, 30], ids=["xl", "hrlv"])
def test_the_c_step_avoids_a_reading_at_the_floor(library: Path, floor: int) -> None:
    config = ControllerConfig(goal_ne=GOAL_AHEAD, sonar_floor_cm=floor)
    for cm, step_floor, mode in ((floor, floor, Mode.AVOID), (floor, 0, Mode.GOAL), (floor + 1, floor, Mode.GOAL)):
        step = FirmwareStep(library, replace(config, sonar_floor_cm=step_floor))
        model = PythonStep(replace(config, sonar_floor_cm=step_floor))
        frames = tick_frames((100, cm, 100), 0)
        out = step.step(frames, 0)
        assert (step.decision.mode, step.decision.class_id) == (mode, 1 if mode is Mode.AVOID else 0), (cm, step_floor)
        assert out == model.step(frames, 0)


def test_the_c_defaults_are_the_python_configs(library: Path) -> None:
    """pqlf_config_defaults: every field as integer_config converts the shipped ControllerConfig (the floor 0)."""
    lib = ctypes.CDLL(str(library))
    defaults = Config()
    lib.pqlf_config_defaults(ctypes.byref(defaults))
    expected = integer_config(ControllerConfig(goal_ne=(0.0, 0.0)))

    def plain(value: object) -> object:
        return list(value) if isinstance(value, ctypes.Array) else value

    for name, _ in Config._fields_:
        assert plain(getattr(defaults, name)) == plain(getattr(expected, name)), name
    assert defaults.sonar_floor_cm == 0


@pytest.mark.parametrize("link", ["can", "serial"])
def test_a_sil_trial_with_the_hrlv_floor_commands_what_the_model_commands(link: str, tmp_path: Path) -> None:
    """Development seed, a cluttered room: the robot comes within the floor; the C step avoids there as the model."""
    spec = TrialSpec("regular", 150, 10_004, link, step_limit=600, sonar="hrlv")
    model = run_lockstep(spec, TablePolicy())
    firmware = run_lockstep(replace(spec, firmware="host"), TablePolicy())
    assert firmware["_commands"] == model["_commands"] and len(model["_commands"]) > 100
    ideal = run_lockstep(replace(spec, sonar="ideal", firmware="host"), TablePolicy())
    assert ideal["_commands"] != firmware["_commands"], "the floor changed nothing: the trial tests nothing"
