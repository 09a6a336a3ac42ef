"""Suite-wide rules: tests write only under their temporary folders (a session that adds or changes a file
in the working tree's build/ fails, naming the files), and a test that needs a trained and exported model
is ``slow`` (``make test-fast`` leaves it to ``make test``). The trained PQLF export is shared here by the
firmware and evaluation tests."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

BUILD = Path(__file__).resolve().parents[1] / "build"
HEAVY_FIXTURES = {
    "default_export": "trains the default perceptron and runs the whole export",
    "kernel_export": "trains a perceptron and exports its kernel",
    "pqlf_kernel_export": "trains a PQLF network and exports its kernel",
    "trained": "trains the default perceptron",
    "exported": "exports a trained perceptron",
    "trained_q_network": "trains a PQLF Q-network",
    "q_export": "trains and exports a PQLF Q-network",
    "evidence_export": "trains and exports a PQLF evidence policy",
    "export_fixture": "one of the kernel exports, chosen by parameter",
    "perceptron": "trains a perceptron for the Q-learners' prior",
}
"""Fixtures that cost tens of seconds: every test that uses one is marked ``slow``."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if HEAVY_FIXTURES.keys() & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)


def _snapshot() -> dict[Path, int]:
    if not BUILD.is_dir():
        return {}
    return {path: path.stat().st_mtime_ns for path in BUILD.rglob("*") if path.is_file()}


@pytest.fixture(scope="session", autouse=True)
def _nothing_written_into_the_tree() -> Iterator[None]:
    before = _snapshot()
    yield
    written = sorted(str(p.relative_to(BUILD.parent)) for p, t in _snapshot().items() if before.get(p) != t)
    assert not written, f"tests wrote into the working tree (use tmp_path): {written[:10]}"


@pytest.fixture(scope="session")
def pqlf_kernel_export(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A briefly trained PQLF Q-network (5 inputs: ranges, goal bearing and distance), exported: its folder."""
    from dataclasses import replace

    from export.pipeline import export_model
    from training import pqlf
    from training.perceptron import PerceptronConfig
    from training.perceptron import train as train_perceptron

    perceptron = train_perceptron(replace(PerceptronConfig(), max_epochs=40), seed=0).network
    config = replace(pqlf.PqlfConfig(), episodes=3, max_steps=200, warmup_steps=20, buffer_size=5000)
    state = pqlf.train(config, 0, perceptron)
    artifacts = tmp_path_factory.mktemp("pqlf-kernel") / "artifacts"
    pqlf.to_network(state.params, state.prior, config, 0, config.episodes).save(artifacts / "pqlf" / "model.json")
    export_model(artifacts / "pqlf", artifacts)
    return artifacts
