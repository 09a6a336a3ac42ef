"""Argument checks shared by every ``python -m`` entry point: bounded numbers and writable outputs.

The argparse types here turn bad input into one ``error: argument --flag: …`` line and exit
status 2 (argparse's own path), so a CLI never starts work it cannot finish: a non-finite or
absurd number, or an output path that is a directory or sits in a folder we may not write,
is refused before the first tick, trial or epoch.
"""

from __future__ import annotations

import argparse
import math
import os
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
