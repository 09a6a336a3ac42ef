"""``pqlf run`` and ``pqlf paper``: the Makefile's two pipelines, for a user without make.

``run``: train the perceptron unless ``build/artifacts/perceptron`` already holds a model made with
this seed and the default config, export it (the Cortex-M sizes only with ``arm-none-eabi-gcc``),
then three Free-50 HIL trials over virtual CAN with the shipped ``fixed`` policy. The last line
names the firmware checks it did not run and the command that enables them.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
from pathlib import Path
from typing import Any

from controller.cli_args import HelpFormatter, add_verbosity, bounded_int, setup_logging

log = logging.getLogger(__name__)
DEBS = "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm valgrind"


def _parser(prog: str, description: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=description, formatter_class=HelpFormatter)
    add_verbosity(parser)
    return parser


def made_with(model_dir: Path, seed: int) -> bool:
    """Whether ``model_dir/model.json`` was trained with ``seed`` and the default perceptron config."""
    from training.perceptron import PerceptronConfig, config_dict

    try:
        metadata: Any = json.loads((model_dir / "model.json").read_text(encoding="utf-8")).get("metadata", {})
    except (OSError, ValueError, AttributeError):
        return False
    wanted = json.loads(json.dumps(config_dict(PerceptronConfig())))  # as JSON stores it (tuples → lists)
    return isinstance(metadata, dict) and metadata.get("seed") == seed and metadata.get("config") == wanted


def skipped_checks(have_arm: bool) -> str:
    """The line ``run`` ends with: which firmware checks did not run, and how to run them."""
    skipped = ["host C, sanitisers and QEMU Cortex-M4 against the Python reference (pqlf firmware)"]
    if not have_arm:
        skipped.append("Cortex-M4/M0 flash/RAM sizes (no arm-none-eabi-gcc)")
    enable = ("" if have_arm else f"sudo apt-get install -y {DEBS} && ") + "make firmware"
    return f"firmware checks not run: {'; '.join(skipped)}. Enable: {enable}"


def run_main(argv: list[str] | None = None) -> int:
    parser = _parser("pqlf run", (__doc__ or "").split("\n\n")[1].replace("\n", " "))
    parser.add_argument("--seed", type=bounded_int(0), default=0, help="training seed of the perceptron")
    parser.add_argument("--build", type=Path, default=Path("build"), help="folder for everything generated")
    parser.add_argument("--trials", type=bounded_int(1), default=3, help="HIL demo trials")
    args = parser.parse_args(argv)
    setup_logging(args.verbosity)
    from export.cli import main as export_main
    from hil.cli import main as hil_main
    from training.cli import main as training_main

    artifacts = args.build / "artifacts"
    model_dir = artifacts / "perceptron"
    if made_with(model_dir, args.seed):
        log.info("reusing %s (seed %d, default config)", model_dir, args.seed)
    elif status := training_main(["--out", str(model_dir), "--seed", str(args.seed)]):
        return status
    have_arm = shutil.which("arm-none-eabi-gcc") is not None
    if status := export_main(
        ["--model", str(model_dir), "--out", str(artifacts), *([] if have_arm else ["--no-firmware"])]
    ):
        return status
    report = args.build / "run" / "hil-demo.json"
    demo = ["--world", "free", "--obstacles", "50", "--trials", str(args.trials), "--link", "can",
            "--policy", "fixed", "--model", str(artifacts), "--json", str(report), "--no-progress"]  # fmt: skip
    status = hil_main(demo)
    log.info("%s", skipped_checks(have_arm))
    return status


def paper_main(argv: list[str] | None = None) -> int:
    parser = _parser("pqlf paper", "The paper's evaluation (python -m evaluation), then the trained PQLF network "
                     "through the export path and its firmware checks, as `make paper`.")  # fmt: skip
    parser.add_argument("--out", type=Path, default=Path("build/paper"), help="report folder")
    parser.add_argument("--no-export", action="store_true", help="only the evaluation")
    args, evaluate_args = parser.parse_known_args(argv)
    setup_logging(args.verbosity)
    from evaluation.cli import main as evaluate_main
    from export.build import main as build_main
    from export.cli import main as export_main

    if status := evaluate_main(["--out", str(args.out), *evaluate_args]):
        return status
    model = args.out / "models" / "pqlf"
    if args.no_export or not model.is_dir():
        return 0
    artefacts, firmware = args.out / "pqlf_artefacts", args.out / "pqlf_firmware"
    return export_main(["--model", str(model), "--out", str(artefacts)]) or build_main(
        ["--artifacts", str(artefacts), "--out", str(firmware)]
    )
