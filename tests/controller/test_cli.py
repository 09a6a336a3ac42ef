"""``python -m controller``: --help documents every flag; short real runs exit cleanly with statistics;
SIGTERM/SIGINT send a final STOP and flush the trace. Subprocesses, bounded in time."""

from __future__ import annotations

import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller.cli import build_parser
from controller.messages import HeadingReading, PositionFix, Sonar, SonarReading
from controller.replay import ReplayTick, write_recording

ROOT = Path(__file__).resolve().parents[2]


def controller_cmd(*args):
    return [sys.executable, "-m", "controller", *map(str, args)]


def env():
    return {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


@pytest.fixture
def recording(tmp_path):
    entries = []
    for tick in range(40):
        front = 10 if tick == 3 else 90
        entries.append(
            ReplayTick(
                tick,
                (
                    SonarReading(Sonar.LEFT, 80),
                    SonarReading(Sonar.FRONT, front),
                    SonarReading(Sonar.RIGHT, 80),
                    PositionFix(0.01 * tick, 0.0),
                    HeadingReading(math.radians(10.0)),
                ),
            )
        )
    return write_recording(tmp_path / "input.jsonl", entries)


def test_help_mentions_every_flag_and_the_url_scheme():
    result = subprocess.run(
        controller_cmd("--help"), capture_output=True, text=True, timeout=60, cwd=ROOT, env=env(), check=True
    )
    flags = [opt for action in build_parser()._actions for opt in action.option_strings if opt.startswith("--")]
    assert len(flags) > 15
    for flag in flags:
        assert flag in result.stdout, flag
    for scheme in ("serial:", "can:", "mavlink:", "replay:"):
        assert scheme in result.stdout


def test_short_run_exits_cleanly_with_stats_and_a_final_stop(tmp_path, recording):
    trace = tmp_path / "trace.jsonl"
    stats = tmp_path / "stats.json"
    result = subprocess.run(
        controller_cmd(
            "--link", f"replay:{recording}", "--goal", "5,0", "--policy", "table", "--ticks", 5,
            "--period-ms", 20, "--trace", trace, "--deterministic-trace", "--stats-json", stats,
            "--status-s", 0.04,
        ),
        capture_output=True, text=True, timeout=60, cwd=ROOT, env=env(),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "stopped by ticks; final STOP sent: yes" in out
    assert "ticks 5, long loops" in out and "compute:" in out
    assert "tick 0 GOAL" in out  # a status line
    header, *records = [json.loads(line) for line in trace.read_text().splitlines()]
    assert header == {"schema": "pqlf-trace", "version": 2, "deterministic": True, "link_authenticated": False}
    assert [r["decision"]["mode"] for r in records] == ["GOAL", "GOAL", "GOAL", "AVOID", "GOAL", "STOP"]
    assert records[-1]["decision"]["reason"] == "shutdown" and records[-1]["command"]["sent"] is True
    report = json.loads(stats.read_text())
    assert report["loop"]["ticks"] == 5 and report["final_stop_sent"] is True


@pytest.mark.parametrize("keyed", [False, True], ids=["plain", "keyed"])
def test_a_plain_link_is_announced_as_unauthenticated_and_a_keyed_one_is_not(tmp_path, keyed):
    from controller.keys import generate_key

    trace, stats = tmp_path / "trace.jsonl", tmp_path / "stats.json"
    key = ["--key", generate_key(tmp_path / "link.key")] if keyed else []
    result = subprocess.run(
        controller_cmd(
            "--link", f"can:virtual:cli-{os.getpid()}", *key, "--goal", "5,0", "--policy", "table",
            "--ticks", 3, "--period-ms", 20, "--trace", trace, "--stats-json", stats, "--status-s", 0,
        ),
        capture_output=True, text=True, timeout=60, cwd=ROOT, env=env(),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    warnings = [line for line in result.stderr.splitlines() if "not authenticated" in line]
    assert len(warnings) == (0 if keyed else 1)
    assert json.loads(trace.read_text().splitlines()[0])["link_authenticated"] is keyed
    assert json.loads(stats.read_text())["link_authenticated"] is keyed
    assert not keyed or b"".join(p.read_bytes() for p in tmp_path.glob("link.key")) not in result.stderr.encode()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_signal_sends_stop_flushes_the_trace_and_exits_cleanly(tmp_path, recording, sig):
    trace = tmp_path / "trace.jsonl"
    proc = subprocess.Popen(
        controller_cmd(
            "--link", f"replay:{recording}", "--goal", "5,0", "--policy", "table", "--period-ms", 20,
            "--trace", trace, "--status-s", 0.02,
        ),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env(),
    )  # fmt: skip
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 30)
        assert ready, "no status line within 30 s"
        assert proc.stdout is not None and proc.stdout.readline().startswith("tick 0 ")
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert f"stopped by {sig.name}; final STOP sent: yes" in out
    assert "period error:" in out
    records = [json.loads(line) for line in trace.read_text().splitlines()[1:]]
    assert len(records) >= 2
    assert records[-1]["decision"]["mode"] == "STOP" and records[-1]["decision"]["reason"] == "shutdown"
    assert records[-1]["command"] == {"steering_deg": 0.0, "speed_mps": 0.0, "sent": True}
    assert "compute_ns" in records[0]["timing"]


def test_bad_arguments_and_missing_model(tmp_path, recording):
    bad_goal = subprocess.run(
        controller_cmd("--link", f"replay:{recording}", "--goal", "5"),
        capture_output=True, text=True, timeout=60, cwd=ROOT, env=env(),
    )  # fmt: skip
    assert bad_goal.returncode == 2
    no_model = subprocess.run(
        controller_cmd(
            "--link", f"replay:{recording}", "--goal", "5,0", "--model", tmp_path / "none", "--ticks", 1
        ),
        capture_output=True, text=True, timeout=60, cwd=ROOT, env=env(),
    )  # fmt: skip
    assert no_model.returncode == 1 and "error:" in no_model.stderr
    no_file = subprocess.run(
        controller_cmd("--link", f"replay:{tmp_path}/absent.jsonl", "--goal", "5,0", "--policy", "table"),
        capture_output=True, text=True, timeout=60, cwd=ROOT, env=env(),
    )  # fmt: skip
    assert no_file.returncode == 1 and "cannot open" in no_file.stderr


def test_short_run_on_a_virtual_can_bus(tmp_path):
    """No robot on the bus: every tick is STOP (sensors missing), and the run still ends cleanly."""
    stats = tmp_path / "stats.json"
    result = subprocess.run(
        controller_cmd(
            "--link", "can:virtual:pqlf-cli-test", "--goal", "5,0", "--policy", "table", "--ticks", 5,
            "--period-ms", 20, "--stats-json", stats,
        ),
        capture_output=True, text=True, timeout=60, cwd=ROOT, env=env(),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "final STOP sent: yes" in result.stdout
    report = json.loads(stats.read_text())
    assert report["loop"]["ticks"] == 5
    assert report["failsafe"]["sonar_missing"] == 5  # ticks, not sonars


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_sigterm_on_a_real_link_the_robot_receives_the_final_stop():
    """MAVLink on loopback: the robot end makes the controller drive, SIGTERM, the last command is STOP."""
    from controller.links import open_link

    port = free_udp_port()
    proc = subprocess.Popen(
        controller_cmd(
            "--link", f"mavlink:udpin:127.0.0.1:{port}", "--goal", "5,3", "--policy", "table",
            "--period-ms", 20, "--status-s", 0,
        ),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env(),
    )  # fmt: skip
    robot = open_link(f"mavlink:udpout:127.0.0.1:{port}", role="robot")
    sensors = [
        SonarReading(Sonar.LEFT, 80),
        SonarReading(Sonar.FRONT, 80),
        SonarReading(Sonar.RIGHT, 80),
        PositionFix(0.0, 0.0),
        HeadingReading(0.0),
    ]
    received = []
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and sum(c.speed_mps > 0 for c in received) < 3:
            robot.send_readings(sensors)
            received += robot.poll_commands()
            time.sleep(0.01)
        assert sum(c.speed_mps > 0 for c in received) >= 3, "the controller never drove"
        proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 30
        while proc.poll() is None and time.monotonic() < deadline:
            robot.send_readings(sensors)
            received += robot.poll_commands()
            time.sleep(0.01)
        out, err = proc.communicate(timeout=30)
        time.sleep(0.05)
        received += robot.poll_commands()
    finally:
        robot.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "stopped by SIGTERM; final STOP sent: yes" in out
    assert received[-1].speed_mps == 0.0 and received[-1].steering_deg == 0.0
    assert received[-2].speed_mps > 0  # it was driving right up to the signal
