"""``python -m export``: a trained model folder → ONNX, fixed-point parameters, C header, kernel, manifest."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from controller.cli_args import HelpFormatter, add_verbosity, output_dir, setup_logging
from controller.errors import PqlfError
from export.domain_check import ALLOW_FLAG
from export.pipeline import ExportResult, export_model

log = logging.getLogger("export")  # the package's logger: -q/-v set its level


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m export",
        description="Export a trained dense ReLU model: ONNX, fixed-point parameters, C header and kernel,\n"
        "manifest.json with sha256 of every artefact, accuracies and Cortex-M sizes.",
        formatter_class=HelpFormatter,
    )
    add_verbosity(parser)
    parser.add_argument("--model", type=Path, required=True, help="model folder (with model.json) or the file")
    parser.add_argument(
        "--out", type=output_dir, required=True, help="artefact folder, e.g. build/artifacts (checked writable first)"
    )
    parser.add_argument(
        "--dataset",
        type=Path,
        help="labelled dataset.csv (split,inputs…,label): calibration on train, accuracy on test; "
        "default: dataset.csv beside model.json if present, else interval-bound calibration and no accuracy",
    )
    parser.add_argument(
        "--no-firmware",
        action="store_true",
        help="skip the Cortex-M size measurement (no cross toolchain needed)",
    )
    parser.add_argument(
        ALLOW_FLAG,
        action="store_true",
        help="ship a classifier of the ranges even if it disagrees with the table on some integer input "
        "of its clamp box (default: refuse; the check is recorded in manifest.json either way)",
    )
    return parser.parse_args(argv)


def print_summary(result: ExportResult, out: Path) -> None:
    manifest = result.manifest
    print(f"export: {' -> '.join(map(str, manifest['model']['layer_sizes']))} model into {out}/")
    for entry in manifest["artefacts"]:
        print(f"  {entry['path']:<28} {entry['bytes']:>8} B  {entry['sha256'][:12]}  {entry['role']}")
    acc = manifest["accuracy"]

    def pct(value: float | None) -> str:
        return "n/a" if value is None else f"{100 * value:.2f} %"

    print(
        f"  test accuracy: float {pct(acc['float_test_accuracy'])}, fixed {pct(acc['fixed_test_accuracy'])}; "
        f"float/fixed agreement {pct(acc['float_fixed_agreement'])} (n={acc['n_test']}); "
        f"ONNX max |diff| {acc['onnx_parity']['max_abs_diff']:.2e}"
    )
    sample = acc["uniform_sample"]
    print(
        f"  uniform sample (n={sample['n']}): float/fixed agreement {pct(sample['float_fixed_agreement'])}, "
        f"max |output diff| {sample['max_abs_output_diff']:.2e}; beyond twice that margin "
        f"{pct(sample['agreement_beyond_margin'])} (n={sample['n_beyond_margin']})"
    )
    domain = acc["domain"]
    if domain["applies"]:
        print(
            f"  table agreement on all {domain['n_points']:,} integer inputs of the clamp box: "
            + ", ".join(f"{name} {100 * domain[name]['agreement']:.3f} %" for name in ("float", "fixed", "onnx"))
        )
    if manifest["firmware"] is not None:
        for cpu, sizes in manifest["firmware"]["cortex"].items():
            print(f"  {cpu}: flash {sizes['flash_bytes']} B, RAM {sizes['ram_bytes']} B")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    setup_logging(args.verbosity)
    try:
        result = export_model(
            args.model,
            args.out,
            args.dataset,
            with_firmware=not args.no_firmware,
            allow_domain_disagreement=args.allow_domain_disagreement,
        )
    except PqlfError as error:
        log.error("%s", error)
        return 1
    except OSError as error:  # writing an artefact failed after the check (disk full, a folder removed)
        log.error("cannot write into %s: %s", args.out, error)
        return 1
    print_summary(result, args.out)
    return 0
