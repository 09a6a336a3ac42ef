"""What every ``python -m`` entry point shares: bounded numbers, writable outputs, help texts, logging.

The argparse types here turn bad input into one ``error: argument --flag: …`` line and exit
status 2 (argparse's own path), so a CLI never starts work it cannot finish: a non-finite or
absurd number, or an output path that is a directory or sits in a folder we may not write,
is refused before the first tick, trial or epoch.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path


def finite_float(
    low: float | None = None, high: float | None = None, *, low_open: bool = False
) -> Callable[[str], float]:
    """An argparse type: a finite float in ``[low, high]`` (``(low, high]`` with ``low_open``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        _check_range(value, text, low, high, low_open)
        return value

    return parse


def bounded_int(low: int | None = None, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in ``[low, high]``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        _check_range(value, text, low, high, low_open=False)
        return value

    return parse


def _check_range(value: float, text: str, low: float | None, high: float | None, low_open: bool) -> None:
    too_low = low is not None and (value <= low if low_open else value < low)
    if too_low or (high is not None and value > high):
        lower = "-inf" if low is None else f"{low:g}"
        upper = "inf" if high is None else f"{high:g}"
        bracket = "(" if low_open or low is None else "["
        raise argparse.ArgumentTypeError(f"must be in {bracket}{lower}, {upper}], got {text!r}")


def check_writable_file(path: Path) -> Path:
    """Raise ``OSError`` (naming ``path``) unless a file could be written there now.

    No side effect: the file and missing parent folders are not created. A missing
    folder is fine if its nearest existing ancestor is a folder we may write.
    """
    if path.is_dir():
        raise IsADirectoryError(f"{path} is a directory")
    if path.exists():
        if not os.access(path, os.W_OK):
            raise PermissionError(f"{path} is not writable")
        return path
    _check_creatable_dir(path.parent, path)
    return path


def check_writable_dir(path: Path) -> Path:
    """Raise ``OSError`` (naming ``path``) unless files could be written into folder ``path``."""
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"{path} is not a directory")
    _check_creatable_dir(path, path)
    return path


def _check_creatable_dir(folder: Path, target: Path) -> None:
    ancestor = folder.absolute()
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise NotADirectoryError(f"cannot write {target}: {ancestor} is not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise PermissionError(f"cannot write {target}: {ancestor} is not writable")


def output_file(text: str) -> Path:
    """An argparse type: a path a file can be written to (checked now, see :func:`check_writable_file`)."""
    return _as_argument_type(check_writable_file, text)


def output_dir(text: str) -> Path:
    """An argparse type: a folder files can be written into (checked now, see :func:`check_writable_dir`)."""
    return _as_argument_type(check_writable_dir, text)


def _as_argument_type(check: Callable[[Path], Path], text: str) -> Path:
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    try:
        return check(Path(text))
    except OSError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


# --- help texts and diagnostics, the same for every entry point -----------------------------------

_RST_ROLE = re.compile(r":[a-z]+:`~?(?:[\w.]*\.)?([^`]+)`")
_RST_LITERAL = re.compile(r"``([^`]+)``")
PACKAGES = ("controller", "export", "hil", "pqlf", "sim_stub", "training")
"""The loggers :func:`setup_logging` configures (each module logs to ``logging.getLogger(__name__)``)."""


def plain(text: str) -> str:
    """``text`` without reST markup: ````x```` → x, ``:func:`~a.b``` → b (docstrings double as help texts)."""
    return _RST_LITERAL.sub(r"\1", _RST_ROLE.sub(r"\1", text))


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions kept as written, no reST markup, and every option's default shown unless its help names it."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        return super()._fill_text(plain(text), width, indent)

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = plain(action.help or "")
        shown = action.default not in (None, False, argparse.SUPPRESS) and "default" not in text
        return f"{text} (default: %(default)s)" if shown and action.option_strings else text


def add_verbosity(parser: argparse.ArgumentParser) -> None:
    """``-q`` (warnings and errors only) and ``-v`` (debug): diagnostics go to stderr through ``logging``."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("-q", "--quiet", action="store_const", const=-1, dest="verbosity", default=0,
                       help="only warnings and errors on stderr")  # fmt: skip
    group.add_argument("-v", "--verbose", action="store_const", const=1, dest="verbosity",
                       help="also debug messages on stderr")  # fmt: skip


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes to whatever ``sys.stderr`` is at the time (a test's capture, a redirected stream)."""

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stderr
        super().emit(record)


class _Formatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        return text if record.levelno < logging.WARNING else f"{record.levelname.lower()}: {text}"


def setup_logging(verbosity: int = 0) -> None:
    """Our packages' loggers to stderr: INFO and up (``verbosity`` 0), WARNING (-1) or DEBUG (1)."""
    level = {-1: logging.WARNING, 0: logging.INFO, 1: logging.DEBUG}[max(-1, min(1, verbosity))]
    handler = _StderrHandler()
    handler.setFormatter(_Formatter())
    for name in PACKAGES:
        logger = logging.getLogger(name)
        logger.handlers[:] = [handler]
        logger.setLevel(level)
        logger.propagate = False
