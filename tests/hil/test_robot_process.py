"""Two processes, as a user runs them: ``python -m hil.robot`` serves the simulated robot on a pty and
prints the controller's command line; ``python -m controller`` in another process drives it."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from hil.robot import build_parser

pytestmark = pytest.mark.slow  # a controller and a robot process per link, in real time


def _command_line(robot: subprocess.Popen[str]) -> list[str]:
    assert robot.stdout is not None
    for _ in range(5):
        line = robot.stdout.readline()
        if "python -m controller" in line:
            return shlex.split(line.strip())
    raise AssertionError("the robot printed no controller command line")


@pytest.mark.parametrize("link", ["serial", "mavlink"])
def test_the_controller_drives_the_robot_from_another_process(tmp_path: Path, link: str) -> None:
    outcome, stats = tmp_path / "robot.json", tmp_path / "stats.json"
    robot_argv = [sys.executable, "-m", "hil.robot", "--link", link, "--ticks", "40", "--json", str(outcome)]
    if link == "mavlink":
        robot_argv += ["--port", "14587"]
    robot = subprocess.Popen(robot_argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        command = _command_line(robot)
        assert command[:3] == ["python", "-m", "controller"]
        controller_argv = [sys.executable, *command[1:], "--ticks", "50", "--stats-json", str(stats)]
        if "--policy" not in command:
            controller_argv += ["--policy", "table"]  # tests never read build/
        done = subprocess.run(controller_argv, capture_output=True, text=True, timeout=60, check=False)
        assert done.returncode == 0, done.stderr
        assert robot.wait(timeout=30) == 0, robot.stderr.read() if robot.stderr else ""
    finally:
        robot.kill()
        robot.wait()
    report = json.loads(outcome.read_text())
    decisions = json.loads(stats.read_text())["decisions"]
    assert report["commands_received"] >= 30 and report["distance_m"] > 0.5
    assert decisions.get("GOAL", 0) + decisions.get("AVOID", 0) > decisions.get("STOP", 0)


def test_the_robot_help_names_its_defaults() -> None:
    text = build_parser().format_help()
    assert re.search(r"--port .*\(default: 14551\)", " ".join(text.split()))
