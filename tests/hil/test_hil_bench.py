"""The bench end to end: the paper's success criterion on Free 50, the CLI, its JSON and plots."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from controller.policies import TablePolicy
from hil.bench import BenchOptions, run_bench
from hil.cli import main
from hil.recording import read_log
from sim_stub.plant import PlantConfig
from sim_stub.sensors import SonarConfig

pytestmark = pytest.mark.usefixtures("no_leaks")


@pytest.mark.slow
def test_table_policy_on_free_50_succeeds_in_at_least_90_percent_of_30_trials(tmp_path: Path) -> None:
    options = BenchOptions("free", 50, 30, "can", seed=0, json_path=tmp_path / "free50.json", progress=False)
    report = run_bench(options, TablePolicy())
    agg = report["aggregate"]
    assert agg["trials"] == 30
    assert agg["success_rate"] >= 0.9, agg
    trials = report["trials"]
    assert agg["collisions"] == sum(t["collisions"]["total"] for t in trials)
    assert agg["collisions"] == agg["collisions_static"] + agg["collisions_dynamic"]
    for trial in trials:
        assert not (trial["success"] and trial["collisions"]["total"]), trial["scenario"]
        assert trial["success"] == (trial["reached_goal"] and trial["collisions"]["total"] == 0)
    written = json.loads((tmp_path / "free50.json").read_text())
    assert written["aggregate"] == json.loads(json.dumps(agg))
    assert len(list((tmp_path / "free50.traces").glob("*.jsonl"))) == 30


def test_the_cli_prints_the_table_and_writes_json_record_traces_and_plots(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    argv = [
        "--world", "free", "--obstacles", "50", "--trials", "2", "--link", "can", "--seed", "5",
        "--json", str(out / "run.json"), "--record", str(out / "run.blf"), "--plot", str(out / "plots"),
        "--faults", "drop=0.02", "--steps", "300", "--no-progress", "--policy", "table",
    ]  # fmt: skip
    assert main(argv) == 0
    captured = capsys.readouterr()
    printed = captured.out
    for name in ("free50-s5", "free50-s6"):  # every file written is named
        assert f"CAN recording {out / f'run-{name}.blf'}" in captured.err and f"{name}.jsonl" in captured.err
    assert "success" in printed and "free50-s5" in printed and "p99" in printed
    report = json.loads((out / "run.json").read_text())
    assert set(report) == {"config", "trials", "aggregate"}
    assert [t["scenario"] for t in report["trials"]] == ["free50-s5", "free50-s6"]
    for trial in report["trials"]:
        for key in ("success", "collisions", "moving_cost_manhattan", "moving_cost_straight", "detour_pct",
                    "steps", "compute_us", "controller", "faults", "loop"):  # fmt: skip
            assert key in trial
        assert Path(trial["trace"]).is_file() and Path(trial["plot"]).stat().st_size > 1000
        assert read_log(trial["record"])  # a readable .blf
    assert report["aggregate"]["compute_us"]["p99"] >= report["aggregate"]["compute_us"]["p50"] > 0
    assert not list(out.glob(".*.tmp*")), "no temporary files left behind"


@pytest.mark.parametrize(
    "argv",
    [["--record", "x.txt"], ["--link", "serial", "--record", "x.blf"], ["--trials", "0"], ["--faults", "nope=1"]],
)
def test_the_cli_rejects_bad_arguments(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert "error" in capsys.readouterr().err


def test_help_explains_every_flag(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for flag in ("--world", "--obstacles", "--trials", "--link", "--json", "--record", "--realtime", "--plot",
                 "--policy", "--faults", "--seed", "stuck", "disconnect"):  # fmt: skip
        assert flag in text


def test_a_collision_is_counted_in_the_trial_and_the_aggregate_and_fails_the_trial(tmp_path: Path) -> None:
    """Sonars with a 1° beam leave the robot blind to what it grazes: the plant counts every contact start."""
    narrow = PlantConfig(sonar=SonarConfig(half_angle_deg=1.0, side_half_angle_deg=1.0, rays_per_sonar=1))
    options = BenchOptions("random", 100, 1, "can", seed=1, plant=narrow, progress=False, trace_dir=tmp_path)
    report = run_bench(options, TablePolicy())
    [trial] = report["trials"]
    assert trial["collisions"]["total"] >= 1 and not trial["success"]
    assert report["aggregate"]["collisions"] == trial["collisions"]["total"]
    assert report["aggregate"]["trials_with_collision"] == 1


@pytest.mark.parametrize(("min_success", "status"), [("0", 0), ("1", 1)])
def test_min_success_sets_the_exit_status(
    tmp_path: Path, min_success: str, status: int, capsys: pytest.CaptureFixture[str]
) -> None:
    """Five ticks never reach a goal: every trial fails, which is exit 1 only when a success was asked for."""
    argv = ["--trials", "1", "--steps", "5", "--no-progress", "--json", str(tmp_path / "r.json"), "--policy", "table"]
    assert main([*argv, "--min-success", min_success]) == status
    assert ("0/1 trials succeeded, below --min-success 1" in capsys.readouterr().err) == bool(status)


def test_stops_in_a_fault_free_run_are_explained(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--trials", "1", "--steps", "400", "--seed", "0", "--policy", "table", "--no-progress"]
    assert main([*argv, "--trace-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "stops: STOP events" in out and "no fault was injected" in out and "dropout_prob" in out


def test_hil_and_the_controller_default_to_the_same_policy() -> None:
    from controller.cli import build_parser as controller_parser
    from hil.cli import build_parser as hil_parser

    assert hil_parser().get_default("policy") == controller_parser().get_default("policy") == "fixed"


def test_a_missing_model_says_how_to_build_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--trials", "1", "--model", str(tmp_path / "none"), "--no-progress"]) == 1
    assert "make export" in capsys.readouterr().err
