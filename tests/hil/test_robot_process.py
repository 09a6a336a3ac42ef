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


def test_the_robot_process_signs_and_drives_only_for_the_key(tmp_path: Path) -> None:
    """``python -m hil.robot --link mavlink --key FILE``, driven by a signed controller loop in this process
    (the controller CLI's ``--key`` is the URL plumbing's). A controller without the key reads the robot's
    signed frames (MAVLink lets an unkeyed receiver) but its unsigned commands never move the robot."""
    from controller.keys import generate_key, load_key
    from controller.links import open_link
    from controller.loop import Controller, ControllerConfig, MonotonicClock, run_loop
    from controller.policies import TablePolicy

    key_file, outcome, fresh = generate_key(tmp_path / "robot.key"), tmp_path / "robot.json", tmp_path / "robot.fv"
    robot_argv = [sys.executable, "-m", "hil.robot", "--link", "mavlink", "--port", "14589", "--ticks", "30",
                  "--key", str(key_file), "--freshness", str(fresh), "--json", str(outcome)]  # fmt: skip
    robot = subprocess.Popen(robot_argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        command = _command_line(robot)
        assert command[command.index("--key") + 1] == str(key_file)
        goal = (float(v) for v in command[command.index("--goal") + 1].split(","))
        config = ControllerConfig(goal_ne=(next(goal), next(goal)))
        unkeyed = open_link("mavlink:udpin:127.0.0.1:14589?peer=1")
        try:
            run_loop(Controller(unkeyed, TablePolicy(), config), MonotonicClock(), max_ticks=10)
        finally:
            unkeyed.close()
        link = open_link("mavlink:udpin:127.0.0.1:14589?peer=1", key=load_key(key_file))
        try:
            controller = Controller(link, TablePolicy(), config)
            run_loop(controller, MonotonicClock(), max_ticks=45)
        finally:
            link.close()
        assert robot.wait(timeout=30) == 0, robot.stderr.read() if robot.stderr else ""
    finally:
        robot.kill()
        robot.wait()
    report = json.loads(outcome.read_text())
    assert report["commands_received"] >= 20 and report["distance_m"] > 0.3
    assert report["link_rejected"]["unsigned"] >= 8  # the unkeyed controller's commands and heartbeats
    assert set(report["link_rejected"]) == {"unsigned"}
    decisions = controller.decision_counts  # STOP once the robot has ended its 30 ticks
    assert link.rejected == {} and decisions["GOAL"] + decisions["AVOID"] >= 25
    assert json.loads(fresh.read_text())["clean"] is True
