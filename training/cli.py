"""``python -m training``: draw the Algorithm 2 dataset, train the perceptron, write the model and reports."""

from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import replace
from pathlib import Path

from controller.cli_args import (
    HelpFormatter,
    add_verbosity,
    bounded_int,
    finite_float,
    output_dir,
    output_file,
    setup_logging,
)
from controller.files import write_json_atomic, write_text_atomic
from controller.mlp import MODEL_FILENAME
from training.perceptron import EpochRecord, PerceptronConfig, confusion_matrix, train
from training.report import confusion_csv, dataset_csv, plot_accuracy, write_history

log = logging.getLogger("training")  # the package's logger: -q/-v set its level


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    defaults = PerceptronConfig()
    parser = argparse.ArgumentParser(
        prog="python -m training",
        description="Train the supervised perceptron (paper's Algorithm 2 dataset, Table 1 labels).",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--out", type=output_dir, required=True, help="folder for model.json, history.csv, plots")
    parser.add_argument("--json", type=output_file, help="also write the JSON summary here (always written to OUT)")
    parser.add_argument("--seed", type=bounded_int(0), default=0, help="seed for the dataset, split, init and batches")
    parser.add_argument("--hidden", type=bounded_int(1), default=defaults.hidden, help="hidden units")
    parser.add_argument("--epochs", type=bounded_int(1), default=defaults.max_epochs, help="maximum epochs")
    parser.add_argument(
        "--lr", type=finite_float(0.0, low_open=True), default=defaults.learning_rate, help="learning rate"
    )
    parser.add_argument("--batch", type=bounded_int(1), default=defaults.batch_size, help="minibatch size")
    parser.add_argument("--optimizer", choices=["adam", "sgd"], default=defaults.optimizer, help="optimizer")
    parser.add_argument(
        "--patience",
        type=bounded_int(0),
        default=defaults.patience,
        help="early-stopping patience in epochs on the validation loss (0: off)",
    )
    parser.add_argument(
        "--repair-rounds",
        type=int,
        default=defaults.repair.max_rounds,
        help="budget of counterexample-guided fine-tuning rounds over every clamped whole-cm input "
        "(0: only check and report the domain)",
    )
    parser.add_argument("--no-plot", action="store_true", help="skip the PNG plot")
    parser.add_argument(
        "--progress",
        choices=["auto", "on", "off"],
        default="auto",
        help="progress bar: auto shows it only on a terminal",
    )
    add_verbosity(parser)
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    setup_logging(args.verbosity)
    defaults = PerceptronConfig()
    config = replace(
        defaults,
        hidden=args.hidden,
        max_epochs=args.epochs,
        learning_rate=args.lr,
        batch_size=args.batch,
        optimizer=args.optimizer,
        patience=args.patience,
        repair=replace(defaults.repair, max_rounds=args.repair_rounds),
    )
    show = args.progress == "on" or (args.progress == "auto" and sys.stderr.isatty())
    bar = None
    if show:
        from tqdm import tqdm  # type: ignore[import-untyped]

        bar = tqdm(total=config.max_epochs, unit="epoch", desc="perceptron", file=sys.stderr)

    def on_epoch(record: EpochRecord) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix(train=f"{record.train_accuracy:.4f}", test=f"{record.test_accuracy:.4f}")

    result = train(config, args.seed, on_epoch)
    if bar is not None:
        bar.close()

    out: Path = args.out
    result.network.save(out / MODEL_FILENAME)
    write_text_atomic(out / "dataset.csv", dataset_csv(result.dataset))  # export calibrates and checks on it
    write_history(result.history, out / "history.csv")
    predicted = result.network.predict(result.dataset.x_test)
    write_text_atomic(out / "confusion.csv", confusion_csv(confusion_matrix(predicted, result.dataset.y_test)))
    if not args.no_plot:
        plot_accuracy(result.history, out / "accuracy.png")
    summary = result.summary(config, args.seed)
    summary["seconds_note"] = "wall time of training; not part of any artefact hash"
    write_json_atomic(out / "summary.json", summary)
    if args.json is not None:
        write_json_atomic(args.json, summary)
    print_summary(summary, out)
    return 0


def print_summary(summary: dict[str, object], out: Path) -> None:
    per_class = summary["per_class_accuracy"]
    assert isinstance(per_class, dict)
    classes = " ".join(f"{k}:{100 * v:.1f}" for k, v in per_class.items() if v is not None)
    print(
        f"perceptron: test accuracy {100 * float(summary['test_accuracy']):.2f} %  "  # type: ignore[arg-type]
        f"(train {100 * float(summary['train_accuracy']):.2f} %, "  # type: ignore[arg-type]
        f"{summary['epochs']} epochs, best {summary['best_epoch']}, "
        f"early stop: {'yes' if summary['stopped_early'] else 'no'}, {summary['seconds']} s)"
    )
    print(f"  per class (%): {classes}")
    domain = summary["domain"]
    assert isinstance(domain, dict)
    print(
        f"  agreement with the table on all {domain['n_points']:,} clamped whole-cm inputs: "
        f"{100 * domain['agreement']:.3f} % ({domain['disagreements']} wrong, {domain['below_margin']} within the "
        f"{domain['margin']} logit margin, smallest margin {domain['min_margin']:.3f}; "
        f"{domain['repair_rounds']} repair rounds, {domain['n_added']} points added)"
    )
    log.info("model and reports in %s/", out)
