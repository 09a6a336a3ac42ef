"""The bare-metal Cortex-M4 image on QEMU mps2-an386 gives the reference's ids (never skipped)."""

from __future__ import annotations

from export.build import build_qemu_image, run_qemu
from export.c_codegen import vectors_header

TIMEOUT_S = 60.0


def test_m4_image_matches_the_reference_on_every_vector(default_export):
    result = run_qemu(default_export.firmware / "pqlf_qemu_cortex_m4.elf", timeout=TIMEOUT_S)
    assert result.returncode == 0, result.output[-2000:]
    assert result.passed and result.mismatches == 0
    vectors = default_export.vectors
    assert len(result.ids) == len(vectors) == 10_512
    assert result.ids == [default_export.fixed.predict(v) for v in vectors]
    assert result.raw == [default_export.fixed.infer(v) for v in vectors[: len(result.raw)]]
    assert len(result.raw) == 16


def test_image_reports_failure_when_an_expected_id_is_wrong(default_export, tmp_path):
    """The image's own check and its exit status are live: one wrong expectation fails the run."""
    vectors = default_export.vectors[:600]
    expected = [default_export.fixed.predict(v) for v in vectors]
    expected[550] = (expected[550] + 1) % 8
    raw = [default_export.fixed.infer(v) for v in vectors[:4]]
    src = default_export.firmware / "src"
    work = tmp_path / "src"
    work.mkdir()
    for path in src.iterdir():
        if path.is_file():
            (work / path.name).write_bytes(path.read_bytes())
    image = build_qemu_image(work, tmp_path, vectors_header(vectors, expected, raw))
    result = run_qemu(image, timeout=TIMEOUT_S)
    assert result.returncode != 0
    assert result.mismatches == 1 and not result.passed
    assert "FAIL" in result.output
