"""The shipped PQLF network (training.pqlf_evidence: prior + overruled bins) through the export path.

Fixed point must answer exactly as the learned policy on every whole-cm reading (the firmware is the policy,
not an approximation of it), fit the Cortex-M budget and run bit-exact on the host and the emulated M4.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from controller.fixed_point import FixedPointModel
from export.build import build_all, check_vectors, run_host, run_qemu
from tests.export.test_pqlf_export import FLASH_BUDGET, RAM_BUDGET, export_q_network
from training import pqlf_evidence

CONFIG = pqlf_evidence.EvidenceConfig()
DECISIONS = {(1, b): 2 for b in range(3, 10)} | {(4, 4): 2, (4, 7): 2, (5, 6): 5, (3, 5): 5, (7, 5): 1, (2, 9): 6}
"""A policy of the kind training finds: drive on beside one side, a few multi-sonar bins."""


@pytest.fixture(scope="module")
def evidence_export(tmp_path_factory):
    root = tmp_path_factory.mktemp("evidence")
    policy = pqlf_evidence.EvidencePolicy(pqlf_evidence.pattern_classes(pqlf_evidence.table_patterns()), DECISIONS)
    network = pqlf_evidence.to_network(policy, pqlf_evidence.table_patterns(), CONFIG, seed=0)
    result = export_q_network(root, network)
    fixed = FixedPointModel.load(root / "artifacts")
    vectors = check_vectors(fixed)
    build_all(root / "artifacts", root / "firmware", vectors, verify=False)
    return policy, result, fixed, vectors, root / "firmware"


def test_fixed_point_is_the_learned_policy_on_every_whole_cm_reading(evidence_export):
    policy, _, fixed, _, _ = evidence_export
    readings = [*range(0, 26), 40, 99, 300]
    goals = [(-3141, 0), (0, 150), (1200, 3000)]  # bearing mrad, distance cm: the policy ignores the goal
    got = [fixed.predict([*lfr, *g]) for lfr in itertools.product(readings, repeat=3) for g in goals]
    want = [policy.decide(lfr, CONFIG) for lfr in itertools.product(readings, repeat=3) for _ in goals]
    assert got == want


def test_fits_the_cortex_m_budget(evidence_export):
    _, result, _, _, _ = evidence_export
    cortex = result.manifest["firmware"]["cortex"]
    for cpu in ("cortex-m4", "cortex-m0"):
        assert 0 < cortex[cpu]["flash_bytes"] <= FLASH_BUDGET and 0 < cortex[cpu]["ram_bytes"] <= RAM_BUDGET
    assert cortex["cortex-m0"]["float_symbols"] == []


def test_host_c_and_the_m4_are_bit_exact(evidence_export):
    _, _, fixed, vectors, firmware = evidence_export
    host = run_host(firmware / "host_runner", vectors, raw=True)
    assert [row[1:] for row in host] == [fixed.infer(v) for v in vectors]
    qemu = run_qemu(firmware / "pqlf_qemu_cortex_m4.elf", timeout=60.0)
    assert qemu.returncode == 0 and qemu.passed and qemu.mismatches == 0, qemu.output[-2000:]
    assert qemu.ids == [fixed.predict(v) for v in vectors] and np.all(np.asarray(qemu.ids) >= 0)
