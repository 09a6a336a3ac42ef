"""The latency benchmark runs end to end in a tiny configuration and writes every promised key.

A benchmark is not a test: nothing here asserts a time. What is checked is the shape of the
report (``python -m hil.latency --json FILE``), that every cell really ran the controller
(frames accepted, no STOP), and that the C kernel and the fixed-point reference agreed.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hil.latency import BACKENDS, LINKS, PAPER_TABLE4_S

pytestmark = pytest.mark.slow  # builds and runs the whole benchmark at a small budget

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

STEPS = 200
TICKS = 5
CELL_KEYS = ("p50_us", "p99_us", "max_us", "n")
HAVE_ARM = shutil.which("arm-none-eabi-gcc") is not None
HAVE_VALGRIND = shutil.which("valgrind") is not None


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A briefly trained perceptron, exported (with the Cortex-M sizes when the cross compiler is here)."""
    from export.pipeline import export_model
    from training.perceptron import PerceptronConfig, train

    root = tmp_path_factory.mktemp("latency") / "artifacts"
    model_dir = root / "perceptron"
    model_dir.mkdir(parents=True)
    train(PerceptronConfig(max_epochs=3), seed=0).network.save(model_dir / "model.json")
    export_model(model_dir, root, with_firmware=HAVE_ARM)
    return root


@pytest.fixture(scope="module")
def report(artifacts: Path) -> tuple[dict, str]:
    out = artifacts.parent / "bench"
    json_path = out / "latency.json"
    command = [
        sys.executable,
        "-m",
        "hil.latency",
        "--artifacts",
        str(artifacts),
        "--work",
        str(out),
        "--json",
        str(json_path),
        "--steps",
        str(STEPS),
        "--warmup",
        "20",
        "--rounds",
        "2",
        "--ticks",
        str(TICKS),
        "--period-ms",
        "10",
        "--callgrind-k",
        "20",
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert "Table 4" in done.stdout
    markdown = json_path.with_suffix(".md").read_text(encoding="utf-8")
    return json.loads(json_path.read_text(encoding="utf-8")), markdown


def test_every_backend_and_link_has_its_figures(report: tuple[dict, str]) -> None:
    data, _ = report
    absent_tools = {"firmware"} if not HAVE_ARM else set()
    absent_tools |= {"c_kernel"} if not HAVE_VALGRIND else set()
    assert set(data["missing"]) <= absent_tools, data["missing"]
    for backend in BACKENDS:
        for link in LINKS:
            cell = data["steps"][backend][link]
            for key in CELL_KEYS:
                assert isinstance(cell[key], (int, float)), (backend, link, key)
            assert cell["n"] == STEPS
            assert cell["p50_us"] <= cell["p99_us"] <= cell["max_us"]
            assert cell["valid"], (backend, link, cell)
            assert cell["modes"]["STOP"] == 0 and cell["frames_rejected"] == {}


def test_top_level_figures_are_written(report: tuple[dict, str]) -> None:
    data, _ = report
    assert isinstance(data["onnxruntime_call_us"], float)
    assert data["onnxruntime"]["chosen"] in data["onnxruntime"]["methods"]
    assert isinstance(data["loop"]["period_error_p99_ms"], float)
    assert data["loop"]["ticks"] == TICKS
    assert isinstance(data["loop"]["long_loops"], int)
    assert "flash_bytes" in data["firmware"] and "ram_bytes" in data["firmware"]
    if HAVE_ARM:
        assert isinstance(data["firmware"]["flash_bytes"], int)
        assert isinstance(data["firmware"]["ram_bytes"], int)
    assert "instructions_per_inference" in data["c_kernel"]
    if HAVE_VALGRIND:
        assert data["c_kernel"]["instructions_per_inference"] > 0


def test_honesty_fields(report: tuple[dict, str]) -> None:
    data, _ = report
    assert data["gc"]["disabled_during_windows"] and data["gc"]["collect_before_each_window"]
    assert data["gc"]["collections_during_windows"] == 0
    assert data["timer"]["subtracted"] is False
    assert data["environment"]["perf_counter"]["resolution_s"] > 0
    assert data["timer"]["empty_span"]["n"] > 0
    assert data["timer"]["jitter_reference"]["n"] > 0 and data["timer"]["jitter_reference"]["p99_over_p50"] >= 1
    assert all(value for key, value in data["consistency"].items() if key.startswith("c_equals_fixed"))
    assert {t["target"] for t in data["targets"]}


def test_markdown_puts_the_paper_beside_ours(report: tuple[dict, str]) -> None:
    _, markdown = report
    for (environment, obstacles), seconds in PAPER_TABLE4_S.items():
        assert f"| {environment} {obstacles} | {seconds:.3f} |" in markdown
    for backend in BACKENDS:
        assert f"| {backend} | can |" in markdown


def test_check_fails_on_a_missed_target_only(report: tuple[dict, str]) -> None:
    from hil.latency.cli import exit_status, parse_args

    data, _ = report
    assert parse_args(["--check"]).check and not parse_args([]).check
    met = {**data, "targets": [{**t, "met": True if t["met"] is not None else None} for t in data["targets"]]}
    assert exit_status(met, check=True) == 0
    missed = {**met, "targets": [{**met["targets"][0], "met": False}, *met["targets"][1:]]}
    assert exit_status(missed, check=True) == 1
    assert exit_status(missed, check=False) == 0


def test_the_c_step_rows_have_the_promised_shape(report: tuple[dict, str]) -> None:
    """The C step in a C harness (≥ 10⁵ steps), through ctypes, and as the host controller's core."""
    data, markdown = report
    harness, through_ctypes = data["c_step"]["harness"], data["c_step"]["ctypes"]
    assert harness["n"] >= 100_000 and harness["stops"] == 0 and harness["valid"]
    assert harness["frames_out"] >= harness["n"]  # a STEERING_CMD every step
    assert through_ctypes["n"] == STEPS and through_ctypes["valid"]
    for row in (harness, through_ctypes):
        assert 0 < row["p50_us"] <= row["p99_us"] <= row["max_us"]
    for link in ("can", "serial"):
        cell = data["steps"]["c_step"][link]
        assert cell["n"] == STEPS and cell["valid"] and cell["commands_sent"] > 0
        assert data["consistency"][f"c_step_equals_fixed_{link}"]  # the C core decides as the Python model
    targets = {t["target"]: t for t in data["targets"]}
    for name in (
        "C step in the C harness, p99 (µs)",
        "C harness p99 / bare onnxruntime call p99",
        "C step through ctypes p99 / bare onnxruntime call p99",
    ):
        assert isinstance(targets[name]["met"], bool) and name in markdown
    assert "C step in a C harness (no Python)" in markdown and "| c_step | can |" in markdown


def test_the_markdown_splits_each_cpus_step_into_its_stages() -> None:
    """The manifest's per-stage instructions (``firmware.controller``) reach the benchmark's Markdown, per CPU."""
    from hil.latency.firmware import step_instructions
    from hil.latency.report import _md_firmware

    stages = {"frame_checks": 850, "geometry": 560, "policy": 2100, "executor": 15, "output_frames": 344}
    m0_stop = {"instructions": 1024, "stages": {"policy": 0}}
    controller = {"instructions": {"ticks": {"blocked": {"instructions": 3885, "stages": stages}}},
                  "instructions_cortex_m0": {"ticks": {"stop": m0_stop}}}  # fmt: skip
    per_cpu = step_instructions(controller)
    assert list(per_cpu) == ["cortex-m4", "cortex-m0"]
    text = "\n".join(_md_firmware({"step_instructions": per_cpu}, {}))
    assert "| cortex-m4 | blocked | 3885 | 850 | 560 | 2100 | 15 | 344 |" in text
    assert "| cortex-m0 | stop | 1024 | – | – | 0 | – | – |" in text
    assert step_instructions({}) == {} and "pqlf_step" not in "\n".join(_md_firmware({}, {}))
