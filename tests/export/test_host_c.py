"""The host C runner against the Python integer reference: exact equality, and sanitizer-clean."""

from __future__ import annotations

import os
import subprocess

import pytest

from export.build import boundary_vectors, build_host_runner, run_host, vectors_text

SANITIZER_ENV = {
    **os.environ,
    "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=0",
    "UBSAN_OPTIONS": "halt_on_error=1",
}


def test_ids_identical_on_all_10000_dataset_samples(default_export):
    rows = default_export.vectors[512:]
    assert len(rows) == 10_000
    host = [r[0] for r in run_host(default_export.firmware / "host_runner", rows)]
    assert host == [default_export.fixed.predict(v) for v in rows]


def test_ids_identical_on_every_boundary_combination(default_export):
    vectors = boundary_vectors(3)
    assert len(vectors) == 512 and [0, 19, 65535] in vectors
    host = [r[0] for r in run_host(default_export.firmware / "host_runner", vectors)]
    assert host == [default_export.fixed.classify_cm(*v) for v in vectors]


def test_raw_output_integers_identical_on_a_sample(default_export):
    sample = default_export.vectors[::40]  # boundary and dataset rows
    host = run_host(default_export.firmware / "host_runner", sample, raw=True)
    for vector, row in zip(sample, host, strict=True):
        assert row[1:] == default_export.fixed.infer(vector), vector
        assert row[0] == default_export.fixed.predict(vector)


def test_runner_rejects_a_malformed_line(default_export):
    done = subprocess.run(
        [str(default_export.firmware / "host_runner")],
        input="10 20\n",
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2 and "expected 3 integers" in done.stderr


def _sanitized_run(runner, vectors):
    return subprocess.run(
        [str(runner)],
        input=vectors_text(vectors),
        capture_output=True,
        text=True,
        env=SANITIZER_ENV,
        check=False,
    )


def test_sanitized_runner_is_clean_on_the_boundary_set(default_export):
    vectors = boundary_vectors(3)
    done = _sanitized_run(default_export.firmware / "host_runner_sanitized", vectors)
    assert done.returncode == 0, done.stderr
    assert "runtime error" not in done.stderr and "AddressSanitizer" not in done.stderr
    assert [int(v) for v in done.stdout.split()] == [default_export.fixed.predict(v) for v in vectors]


def test_sanitizer_catches_an_overflow_when_the_clamp_is_widened(default_export, tmp_path):
    """Without the clamp to the trained range, a large input overflows int32: UBSan must say so."""
    src = default_export.firmware / "src"
    work = tmp_path / "src"
    work.mkdir()
    for path in src.iterdir():
        if path.is_file():
            (work / path.name).write_bytes(path.read_bytes())
    header = (work / "pqlf_model.h").read_text()
    widened = header.replace(
        "static const int32_t pqlf_input_high[3] = {\n    100, 100, 100\n};",
        "static const int32_t pqlf_input_high[3] = {\n    2147483647, 2147483647, 2147483647\n};",
    )
    assert widened != header
    (work / "pqlf_model.h").write_text(widened)
    # The input that drives the most positive first-layer accumulator past INT32_MAX.
    layer = default_export.fixed.layers[0]
    peaks = [b + sum(max(w, 0) * 70000 for w in row) for row, b in zip(layer.weight, layer.bias, strict=True)]
    row = layer.weight[peaks.index(max(peaks))]
    assert max(peaks) > 2**31 - 1
    runner = build_host_runner(work, tmp_path, sanitize=True)
    done = _sanitized_run(runner, [[70000 if w > 0 else 0 for w in row]])
    assert done.returncode != 0
    assert "signed integer overflow" in done.stderr


@pytest.mark.parametrize("line", ["-1 5 5", "70000 0 0", "2147483647 2147483647 -2147483648"])
def test_out_of_sensor_range_integers_saturate_like_the_reference(default_export, line):
    vector = [int(v) for v in line.split()]
    done = _sanitized_run(default_export.firmware / "host_runner_sanitized", [vector])
    assert done.returncode == 0, done.stderr
    assert int(done.stdout) == default_export.fixed.predict(vector)
