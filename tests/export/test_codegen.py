"""Generated C: guard, sha256, layout, class table from the Python table, no float, no dates, golden."""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

from controller.fixed_point import FixedLayer, FixedPointModel
from controller.steering import STEERING_TABLE
from export.c_codegen import STEER_TO_GOAL, c_int, model_header

GOLDEN = Path(__file__).parent / "golden" / "tiny_pqlf_model.h"
UPDATE_GOLDEN = os.environ.get("PQLF_UPDATE_GOLDEN") == "1"
"""Regenerate golden files only on request: PQLF_UPDATE_GOLDEN=1 pytest tests/export/test_codegen.py"""


def strip_comments(text: str) -> str:
    """C code without comments and string literals (the sha256 string is hex, not a float)."""
    return re.sub(r'"[^"\n]*"', '""', re.sub(r"/\*.*?\*/", "", text, flags=re.S))


def test_header_guard_sha_and_layout(default_export):
    header = (default_export.artifacts / "pqlf_model.h").read_text()
    sha = hashlib.sha256((default_export.artifacts / "perceptron" / "model.json").read_bytes()).hexdigest()
    assert f'#define PQLF_MODEL_SHA256 "{sha}"' in header
    assert "#ifndef PQLF_MODEL_H\n#define PQLF_MODEL_H" in header and header.rstrip().endswith(
        "#endif /* PQLF_MODEL_H */"
    )
    assert "[out][in]" in header and "half-up" in header
    assert "static const int16_t pqlf_w0[16][3]" in header and "static const int16_t pqlf_w1[8][16]" in header
    assert "#define PQLF_N_INPUTS 3" in header and "#define PQLF_N_OUTPUTS 8" in header
    assert "input 0 left_cm: [0, 100]" in header


def test_no_timestamps_and_no_float_in_generated_or_kernel_code(default_export):
    for name in ("pqlf_model.h", "pqlf_infer.h", "pqlf_infer.c"):
        text = (default_export.artifacts / name).read_text()
        assert not re.search(r"\d{4}-\d{2}-\d{2}|\d{2}:\d{2}:\d{2}", text), name
        code = strip_comments(text)
        assert not re.search(r"\b(float|double)\b|\d\.\d|\d[eE][-+]?\d", code), name
        assert not re.search(r"\b(malloc|calloc|realloc|free)\b", code), name


def test_class_table_is_generated_from_the_steering_table(default_export):
    header = (default_export.artifacts / "pqlf_model.h").read_text()
    enum = dict(re.findall(r"PQLF_CLASS_(\w+) = (\d+),", header))
    assert {name: int(value) for name, value in enum.items()} == {row.name: row.class_id for row in STEERING_TABLE}
    names = re.search(r"pqlf_class_names\[PQLF_N_CLASSES\] = \{(.*?)\};", header).group(1)
    assert [n.strip().strip('"') for n in names.split(",")] == [row.name for row in STEERING_TABLE]
    angles = re.search(r"pqlf_class_steering\[PQLF_N_CLASSES\] = \{(.*?)\};", header).group(1)
    parsed = [STEER_TO_GOAL if a.strip() == "PQLF_STEER_TO_GOAL" else int(a) for a in angles.split(",")]
    assert parsed == [STEER_TO_GOAL if row.steering_deg is None else row.steering_deg for row in STEERING_TABLE]


def tiny_model() -> FixedPointModel:
    return FixedPointModel(
        input_low=(0, -5),
        input_high=(100, 5),
        layers=(
            FixedLayer(
                ((3, -2), (-32768, 32767), (1, 1)), (10, -(2**30), 0), (1518500250, 1 << 30, 2**31 - 1), (40, 31, 62)
            ),
            FixedLayer(((1, 2, 3), (-1, -2, -3)), (0, 7), None, None),
        ),
        output_scale=0.25,
        input_names=("a", "b"),
        output_names=("u", "v"),
        model_sha256="0" * 64,
    )


def test_golden_header_for_a_tiny_model():
    text = model_header(tiny_model())
    if UPDATE_GOLDEN:
        GOLDEN.write_text(text)
    assert GOLDEN.read_text() == text, "generated C changed; rerun with PQLF_UPDATE_GOLDEN=1 if intended"
    assert "#define PQLF_HAS_CLASS_TABLE 0" in text  # two outputs: no steering table
    assert "-1073741824" in text


def test_int32_min_is_spelled_as_a_valid_c_expression():
    assert c_int(-(2**31)) == "(-2147483647 - 1)"
    assert c_int(-(2**31) + 1) == "-2147483647"


def test_generation_is_deterministic(default_export):
    fixed = FixedPointModel.load(default_export.artifacts)
    assert model_header(fixed) == (default_export.artifacts / "pqlf_model.h").read_text()


def test_tiny_model_compiles_and_matches_the_reference(tmp_path):
    from export.build import build_host_runner, run_host
    from export.c_codegen import static_source

    for name in ("pqlf_infer.h", "pqlf_infer.c", "host_runner.c", "classify_dispatch.h"):
        (tmp_path / name).write_text(static_source(name))
    (tmp_path / "pqlf_model.h").write_text(model_header(tiny_model()))
    runner = build_host_runner(tmp_path, tmp_path / "bin")
    vectors = [[a, b] for a in (-1, 0, 7, 100, 101, 65535) for b in (-6, -5, 0, 3, 5, 9)]
    host = run_host(runner, vectors, raw=True)
    assert [row[1:] for row in host] == [tiny_model().infer(v) for v in vectors]
