"""What the benchmark measures and against what: backends, links, defaults, Table 4, targets, options."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Final

FORMAT: Final = "pqlf-latency/1"
BACKENDS: Final = ("table", "mlp", "fixed", "onnx", "c")
"""Policy backends: the four of ``controller.policies`` and the host C kernel through ctypes."""
PYTHON_BACKENDS: Final = ("table", "mlp", "fixed")
"""Backends whose decision is computed by Python code (the onnx and c ones call into native code)."""
C_STEP: Final = "c_step"
"""The step table's row of the host controller with the C core (python-can receive + C step + send)."""
LINKS: Final = ("can", "serial", "mavlink")
NO_CODEC: Final = "none"
"""Diagnostic link: ``controller.replay.MemoryLink`` with the readings handed over as objects (no codec)."""
DEFAULT_LINKS: Final = (*LINKS, NO_CODEC)
DEFAULT_ARTIFACTS: Final = Path("build/artifacts")
DEFAULT_WORK: Final = Path("build/bench")
DEFAULT_JSON: Final = DEFAULT_WORK / "latency.json"
GOAL_NE: Final = (6.0, 8.0)
"""Far from where the simulated robot wanders (near the origin): it never arrives."""

PAPER_TABLE4_S: Final = {
    ("Regular", 50): 0.002,
    ("Regular", 100): 0.003,
    ("Regular", 150): 0.003,
    ("Random", 50): 0.002,
    ("Random", 100): 0.007,
    ("Random", 150): 0.005,
    ("Free", 50): 0.005,
    ("Free", 100): 0.01,
    ("Free", 150): 0.013,
}
"""The paper's Table 4, "Proposed" column: mean computing time per step, s (MATLAB 2021a + CoppeliaSim)."""

TARGETS: Final = {
    "fixed_can_p99_us": 50.0,
    "fixed_can_over_onnxruntime": 3.0,
    "loop_period_error_p99_ms": 1.0,
    "loop_long_loops": 0,
    "flash_bytes": 4096,
    "ram_bytes": 512,
    "c_harness_p99_us": 5.0,
    "c_harness_over_onnxruntime": 1.0,
    "c_ctypes_over_onnxruntime": 3.0,
}


@dataclass
class Options:
    artifacts: Path = DEFAULT_ARTIFACTS
    model: Path | None = None
    work: Path = DEFAULT_WORK
    json_path: Path = DEFAULT_JSON
    markdown_path: Path | None = None
    steps: int = 10_000
    warmup: int = 1_000
    rounds: int = 5
    ticks: int = 600
    period_ms: float = 100.0
    callgrind_k: int = 2_000
    backends: tuple[str, ...] = BACKENDS
    links: tuple[str, ...] = DEFAULT_LINKS
    seed: int = 0
    profile: str | None = None
    loop: bool = True
    c_step: bool = True
    """The C step's rows (the C harness, ctypes, and the host controller with the C core)."""
    realtime: bool = False
    check: bool = False
    """``--check``: a missed target makes the exit status 1."""
