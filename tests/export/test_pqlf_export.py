"""The PQLF Q-network through the export path: integer units, ONNX parity, host C and Cortex-M4 bit-exact.

The Q-network is the real thing at a tiny budget: ``training.pqlf``'s perceptron-prior fit
(the table as prior, a few thousand states), no Q-learning episodes — a fraction of a second.
It is laid out like a PQLF run's artefacts: ``artifacts/pqlf/model.json`` and the exported
files in ``artifacts/``.
"""

from __future__ import annotations

import math
import os
import subprocess
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import onnx
import pytest

from controller.fixed_point import GOAL_INPUTS, FixedPointModel
from controller.mlp import DenseReluNetwork
from controller.policies import PolicyInput, make_policy
from controller.units import round_half_away
from export.build import build_all, check_vectors, run_host, run_qemu, vectors_text
from export.c_codegen import model_header
from export.host_c import run, tool
from export.onnx_export import firmware_inputs, run_onnx
from export.pipeline import ExportResult, export_model

PER_UNIT = np.array([1.0, 1.0, 1.0, 1000.0, 100.0])
"""cm, cm, cm, rad → mrad, m → cm (controller.units)."""
FLASH_BUDGET = 4096
RAM_BUDGET = 512


def prior_q_network(seed: int) -> DenseReluNetwork:
    from training import pqlf

    config = replace(pqlf.PqlfConfig(), buffer_size=64)
    state = pqlf.new_state(config, seed, None)  # the table as the prior
    # a learned part that is not zero, as after training, so both halves go through the export
    state.params[2][:] = np.random.default_rng([seed, 7]).normal(0.0, 0.02, state.params[2].shape)
    return pqlf.to_network(state.params, state.prior, config, seed, 0)


def hidden_units(network: DenseReluNetwork) -> int:
    return int(network.layers[0].weight.shape[0])


@dataclass(frozen=True)
class QExport:
    network: DenseReluNetwork
    artifacts: Path
    firmware: Path
    result: ExportResult
    fixed: FixedPointModel
    vectors: list[list[int]]


def export_q_network(root: Path, network: DenseReluNetwork) -> ExportResult:
    model_dir = root / "artifacts" / "pqlf"
    model_dir.mkdir(parents=True)
    network.save(model_dir / "model.json")
    return export_model(model_dir, root / "artifacts")


@pytest.fixture(scope="module")
def q_export(tmp_path_factory: pytest.TempPathFactory) -> QExport:
    root = tmp_path_factory.mktemp("pqlf")
    network = prior_q_network(seed=0)
    result = export_q_network(root, network)
    fixed = FixedPointModel.load(root / "artifacts")
    vectors = check_vectors(fixed)
    build_all(root / "artifacts", root / "firmware", vectors, verify=False)
    return QExport(network, root / "artifacts", root / "firmware", result, fixed, vectors)


def expected_box(network: DenseReluNetwork) -> tuple[list[int], list[int]]:
    low = [math.ceil(v) for v in network.input_low * PER_UNIT]
    high = [math.floor(v) for v in network.input_high * PER_UNIT]
    return low, high


# --- integer units ---------------------------------------------------------------------------------


def test_inputs_are_named_and_boxed_in_integer_units(q_export):
    fixed = q_export.fixed
    assert (
        fixed.input_names
        == GOAL_INPUTS
        == (
            "left_cm",
            "front_cm",
            "right_cm",
            "goal_bearing_mrad",
            "goal_distance_cm",
        )
    )
    low, high = expected_box(q_export.network)
    assert (list(fixed.input_low), list(fixed.input_high)) == (low, high)
    assert (low[3], high[3]) == (-3141, 3141)  # ±π rad, inside the trained range
    units = {entry["name"]: entry for entry in fixed.metadata["inputs"]}
    assert units["goal_bearing_mrad"]["from"] == "goal_bearing_rad" and units["goal_bearing_mrad"]["per_unit"] == 1000
    assert units["goal_distance_cm"]["from"] == "goal_distance_m" and units["goal_distance_cm"]["per_unit"] == 100
    assert {entry["rounding"] for entry in units.values()} == {"half-away-from-zero"}
    manifest = q_export.result.manifest["fixed_point"]
    assert manifest["input_names"] == list(GOAL_INPUTS) and manifest["inputs"] == fixed.metadata["inputs"]
    assert manifest["calibration"].startswith("uniform sample of the input box")


def test_header_documents_the_units_and_the_goal_entry_point(q_export):
    header = (q_export.artifacts / "pqlf_model.h").read_text()
    low, high = expected_box(q_export.network)
    assert f"input 3 goal_bearing_mrad: [{low[3]}, {high[3]}]" in header and "lround(rad * 1000)" in header
    assert f"input 4 goal_distance_cm: [{low[4]}, {high[4]}]" in header and "lround(m * 100)" in header
    assert "#define PQLF_N_INPUTS 5" in header and "#define PQLF_HAS_GOAL_INPUTS 1" in header
    n = hidden_units(q_export.network)
    assert f"static const int16_t pqlf_w0[{n}][5]" in header and "#define PQLF_HAS_CLASS_TABLE 1" in header
    assert "uint8_t pqlf_classify_goal(" in (q_export.artifacts / "pqlf_infer.h").read_text()


def test_unit_scaling_is_folded_into_layer_0(q_export):
    """Fixed-point outputs at integer inputs track the float network at the same point in rad and m."""
    fixed, network = q_export.fixed, q_export.network
    low, high = expected_box(network)
    ints = np.random.default_rng(3).integers(low, np.array(high) + 1, size=(2000, 5))
    real = np.array([fixed.infer(row) for row in ints.tolist()]) * fixed.output_scale
    expected = network.forward(ints / PER_UNIT)
    # int16 weights with one scale per layer: the prior's steep ramp units set the scale, so the
    # small weights keep ~2 % of the output range; the decisions are checked beyond that margin below.
    assert np.max(np.abs(real - expected)) <= 0.03 * np.ptp(expected)
    sample = q_export.result.manifest["accuracy"]["uniform_sample"]
    assert sample["agreement_beyond_margin"] == 1.0 and sample["n_beyond_margin"] >= 0.5 * sample["n"]
    # overall agreement depends on how many states sit within the quantisation error of a tie (the
    # prior ties the non-chosen classes); beyond that margin it is exact, asserted above
    assert sample["float_fixed_agreement"] >= 0.95


# --- ONNX ------------------------------------------------------------------------------------------


def test_onnx_parity_in_float_units_with_clamping_inside(q_export):
    model = onnx.load(q_export.artifacts / "model.onnx")
    onnx.checker.check_model(model, full_check=True)
    network = q_export.network
    rng = np.random.default_rng(4)
    inside = rng.uniform(network.input_low, network.input_high, (2500, 5))
    outside = rng.uniform(network.input_low - 50, network.input_high + 50, (500, 5))
    x = np.concatenate([inside, outside, np.array(q_export.vectors[:3125], dtype=np.float64) / PER_UNIT])
    got = run_onnx((q_export.artifacts / "model.onnx").read_bytes(), x)
    expected = network.forward(firmware_inputs(network, x))  # floored ranges, goal in mrad and cm
    assert np.max(np.abs(got - expected)) <= 1e-5 * max(1.0, np.max(np.abs(expected)))
    assert np.array_equal(got.argmax(axis=1), expected.argmax(axis=1))
    assert q_export.result.manifest["accuracy"]["onnx_parity"]["max_rel_diff"] <= 1e-5


# --- host C and Cortex-M4 --------------------------------------------------------------------------


def test_check_vectors_cover_every_clamp_edge_combination(q_export):
    vectors = q_export.vectors
    low, high = expected_box(q_export.network)
    assert len(vectors) == 5**5 + 17 + 2000
    for i in range(5):
        column = {v[i] for v in vectors}
        assert {low[i] - 1, low[i], high[i], high[i] + 1, -(2**31), 2**31 - 1} <= column
    assert vectors == check_vectors(q_export.fixed)  # seeded


def test_host_c_is_bit_exact_on_every_vector(q_export):
    """Raw outputs and ids; the runner also checks ``pqlf_classify_goal`` against ``pqlf_infer`` (exit 3)."""
    host = run_host(q_export.firmware / "host_runner", q_export.vectors, raw=True)
    assert [row[1:] for row in host] == [q_export.fixed.infer(v) for v in q_export.vectors]
    assert [row[0] for row in host] == [q_export.fixed.predict(v) for v in q_export.vectors]


def test_sanitized_host_c_is_clean_and_exact(q_export):
    done = subprocess.run(
        [str(q_export.firmware / "host_runner_sanitized")],
        input=vectors_text(q_export.vectors),
        capture_output=True,
        text=True,
        env={**os.environ, "ASAN_OPTIONS": "detect_leaks=0", "UBSAN_OPTIONS": "halt_on_error=1"},
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert [int(v) for v in done.stdout.split()] == [q_export.fixed.predict(v) for v in q_export.vectors]


def test_m4_image_under_qemu_is_bit_exact(q_export):
    result = run_qemu(q_export.firmware / "pqlf_qemu_cortex_m4.elf", timeout=60.0)
    assert result.returncode == 0 and result.passed and result.mismatches == 0, result.output[-2000:]
    assert result.ids == [q_export.fixed.predict(v) for v in q_export.vectors]
    assert len(result.raw) == 16
    assert result.raw == [q_export.fixed.infer(v) for v in q_export.vectors[:16]]


def test_firmware_sizes_of_the_five_input_build_are_in_the_manifest(q_export):
    cortex = q_export.result.manifest["firmware"]["cortex"]
    for cpu in ("cortex-m4", "cortex-m0"):
        sizes = cortex[cpu]
        assert 0 < sizes["flash_bytes"] <= FLASH_BUDGET and 0 < sizes["ram_bytes"] <= RAM_BUDGET
        n = hidden_units(q_export.network)  # 5xn + nx8 int16 weights and n+8 int32 biases are in there
        assert sizes["kernel_rodata_bytes"] >= 2 * (5 * n + n * 8) + 4 * (n + 8)
        assert (
            sizes["worst_stack_bytes"]
            == sizes["stack_bytes"]["pqlf_classify_goal"]
            > sizes["stack_bytes"]["pqlf_infer"]
        )
        assert "pqlf_classify_cm" not in sizes["stack_bytes"]
    assert cortex["cortex-m0"]["float_symbols"] == []


def test_the_whole_controller_with_the_q_network_is_measured(q_export):
    """The step calls pqlf_classify_goal: the manifest has the whole controller's sizes and cost with it."""
    controller = q_export.result.manifest["firmware"]["controller"]
    assert "skipped" not in controller
    kernel_flash = q_export.result.manifest["firmware"]["cortex"]["cortex-m4"]["flash_bytes"]
    assert controller["cortex"]["cortex-m4"]["flash_bytes"] > kernel_flash + 2048  # step + kernel + model
    assert controller["cortex"]["cortex-m4"]["float_symbols"] == []
    ticks, table = controller["instructions"]["ticks"], controller["instructions"]["ticks_table_policy"]
    assert ticks["blocked"]["instructions"] > table["blocked"]["instructions"]  # the network was asked


# --- determinism -----------------------------------------------------------------------------------


def test_same_model_gives_byte_identical_artefacts(q_export, tmp_path):
    export_q_network(tmp_path, q_export.network)
    names = sorted(p.relative_to(q_export.artifacts).as_posix() for p in q_export.artifacts.rglob("*") if p.is_file())
    assert "pqlf_model.h" in names and "manifest.json" in names and "pqlf/model.json" in names
    for name in names:
        assert (tmp_path / "artifacts" / name).read_bytes() == (q_export.artifacts / name).read_bytes(), name
    assert model_header(q_export.fixed) == (q_export.artifacts / "pqlf_model.h").read_text()


# --- the controller runs it ------------------------------------------------------------------------


def observations(n: int, seed: int) -> list[PolicyInput]:
    """Ranges and goals inside and beyond the trained box (clamped), incl. bearings of exactly ±π."""
    rng = np.random.default_rng(seed)
    result = [
        PolicyInput(
            tuple(int(v) for v in rng.integers(0, 260, 3)),
            float(rng.uniform(-math.pi, math.pi)),
            float(rng.uniform(0.0, 40.0)),
        )
        for _ in range(n)
    ]
    result += [PolicyInput((80, 90, 100), b, d) for b in (math.pi, -math.pi) for d in (0.0, 1e9, math.inf)]
    return result


def float_margin(network: DenseReluNetwork, obs: PolicyInput) -> tuple[int, float]:
    q = network.forward(np.array([*obs.ranges_cm, obs.goal_bearing_rad, min(obs.goal_distance_m, 1e6)]))
    top = np.sort(q)
    return int(np.argmax(q)), float(top[-1] - top[-2])


@pytest.mark.parametrize("backend", ["fixed", "onnx", "mlp"])
def test_controller_backends_decide_as_the_float_model(q_export, backend):
    """Where the float margin is well above the quantisation error, every backend takes the same class."""
    policy = make_policy(backend, q_export.artifacts)
    margin = 4 * q_export.result.manifest["accuracy"]["uniform_sample"]["max_abs_output_diff"]
    clear = [
        (o, best) for o in observations(600, seed=5) for best, m in [float_margin(q_export.network, o)] if m > margin
    ]
    assert len(clear) >= 300  # most states, so the comparison says something
    assert [policy.decide(o) for o, _ in clear] == [best for _, best in clear]


def test_the_fixed_backend_is_the_integer_reference_on_converted_inputs(q_export):
    """Bearing in mrad and distance in cm, rounded half away from zero; the model clamps the rest."""
    policy = make_policy("fixed", q_export.artifacts)
    for o in observations(200, seed=6):
        if math.isinf(o.goal_distance_m):
            continue
        bearing, distance = round_half_away(o.goal_bearing_rad * 1000), round_half_away(o.goal_distance_m * 100)
        assert policy.decide(o) == q_export.fixed.predict([*o.ranges_cm, bearing, distance])


# --- Python's rounding is C's lround ---------------------------------------------------------------

LROUND_C = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
int main(void)
{
    char line[128];
    while (fgets(line, sizeof line, stdin) != NULL) {
        printf("%ld\n", lround(strtod(line, NULL)));
    }
    return 0;
}
"""


def test_half_away_rounding_matches_c99_lround(tmp_path):
    (tmp_path / "lround.c").write_text(LROUND_C)
    binary = tmp_path / "lround"
    run([tool("gcc"), "-std=c99", "-O2", "-Wall", "-Werror", "-o", str(binary), str(tmp_path / "lround.c"), "-lm"])
    rng = np.random.default_rng(7)
    bearings = [(k + 0.5) / 1000 for k in range(-3200, 3200, 7)] + list(rng.uniform(-math.pi, math.pi, 2000))
    distances = [(k + 0.5) / 100 for k in range(0, 3100, 3)] + list(rng.uniform(0, 40, 2000))
    scaled = [b * 1000 for b in bearings] + [d * 100 for d in distances]
    scaled += [0.5, -0.5, 1.5, -1.5, 2.5, -2.5, 0.49999999999999994, -0.49999999999999994, 4503599627370495.5]
    out = run([str(binary)], stdin="".join(f"{float(v).hex()}\n" for v in scaled))
    assert [int(v) for v in out.split()] == [round_half_away(float(v)) for v in scaled]
