"""``pqlf COMMAND [options]``: each command is one of the ``python -m`` entry points, or a short pipeline.

The subcommand's own ``--help`` explains its flags (``pqlf hil --help``). ``-q``/``-v`` before the
command are handed to it where it has them (results go to stdout, diagnostics through ``logging``).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from typing import NamedTuple

from controller.cli_args import HelpFormatter, add_verbosity
from pqlf import __version__


class Command(NamedTuple):
    module: str
    """Module whose ``main(argv) -> int`` runs the command."""
    summary: str
    verbosity: bool = False
    """Whether the command takes ``-q``/``-v`` itself."""


COMMANDS: dict[str, Command] = {
    "train": Command("training.cli", "train the perceptron (python -m training)", True),
    "export": Command("export.cli", "model -> ONNX, fixed-point C, manifest (python -m export)", True),
    "firmware": Command("export.build", "host runner, Cortex-M builds, QEMU check (python -m export.build)"),
    "run": Command("pqlf.pipelines", "the main job: train (if needed), export, a 3-trial HIL demo (make run)", True),
    "hil": Command("hil.cli", "the HIL bench: controller and simulated robot over a link (python -m hil)", True),
    "robot": Command(
        "hil.robot", "the simulated robot alone on a pty or UDP, for a controller (python -m hil.robot)", True
    ),
    "bench": Command("hil.latency.cli", "the latency benchmark (python -m hil.latency)", True),
    "paper": Command("pqlf.pipelines", "the paper's evaluation and the PQLF export (make paper)", True),
    "controller": Command("controller.cli", "the 100 ms controller on a real link (python -m controller)", True),
    "keygen": Command("controller.keys", "a new link key in a mode-0600 file (python -m controller.keys)"),
}
_ENTRY = {"run": "run_main", "paper": "paper_main"}


def build_parser() -> argparse.ArgumentParser:
    commands = "\n".join(f"  {name:<11} {command.summary}" for name, command in COMMANDS.items())
    parser = argparse.ArgumentParser(
        prog="pqlf",
        description=(__doc__ or "").split("\n\n")[0],
        epilog=f"commands:\n{commands}\n\n'pqlf COMMAND --help' explains a command's options.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"pqlf {__version__}")
    add_verbosity(parser)
    parser.add_argument("command", choices=COMMANDS, metavar="COMMAND", help="what to run (listed below)")
    parser.add_argument("args", nargs=argparse.REMAINDER, help="the command's own options")
    return parser


def entry(name: str) -> Callable[[list[str]], int]:
    """The ``main`` of command ``name`` (imported only when it runs: each pulls in its own libraries)."""
    module = importlib.import_module(COMMANDS[name].module)
    function: Callable[[list[str]], int] = getattr(module, _ENTRY.get(name, "main"))
    return function


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    forwarded = list(args.args)
    if args.verbosity and COMMANDS[args.command].verbosity:
        forwarded.insert(0, "-v" if args.verbosity > 0 else "-q")
    return entry(args.command)(forwarded)


if __name__ == "__main__":
    sys.exit(main())
