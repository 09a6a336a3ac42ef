"""--executor: a dask LocalCluster on loopback gives the process pool's results; bad specs are refused."""

from __future__ import annotations

import argparse
from dataclasses import replace

import pytest

from evaluation.cli import parse_args
from evaluation.executors import check_spec, open_executor
from evaluation.trials import Trial, TrialResult, run_trials

pytestmark = pytest.mark.slow  # starts a dask cluster


def untimed(results: list[TrialResult]) -> list[TrialResult]:
    return [replace(r, mean_decide_s=0.0) for r in results]


def test_dask_local_cluster_equals_process_pool(tmp_path):
    trials = [Trial(m, kind, 50, s, str(tmp_path), max_ticks=300) for m in ("table", "bug2")
              for kind in ("free", "random") for s in (0, 1)]  # fmt: skip
    with open_executor("dask:local", 2) as executor:
        assert executor is not None
        on_dask = run_trials(trials, executor)
    assert untimed(on_dask) == untimed(run_trials(trials, workers=2))


def test_process_spec_keeps_the_default_pool():
    with open_executor("process", 2) as executor:
        assert executor is None
    assert parse_args(["--out", "x"]).executor == "process"
    assert parse_args(["--out", "x", "--executor", "dask:tcp://127.0.0.1:8786"]).executor.startswith("dask:")


@pytest.mark.parametrize("spec", ["dask", "dask:", "threads", ""])
def test_bad_spec_is_refused(spec, capsys):
    with pytest.raises(argparse.ArgumentTypeError, match="dask:local"):
        check_spec(spec)
    with pytest.raises(SystemExit) as exit_info:
        parse_args(["--out", "x", "--executor", spec])
    assert exit_info.value.code == 2
    assert "dask:local" in capsys.readouterr().err
