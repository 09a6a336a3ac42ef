"""Atomic file writes: a reader sees the old file or the new one, never half of one."""

from __future__ import annotations

import json
import os
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")
_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process's umask, read without changing it where Linux tells it (``/proc``), else set and restored."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    with _UMASK_LOCK:  # os.umask can only be read by setting it
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def file_mode() -> int:
    """The mode a new file gets from ``open()`` under the current umask (0o644 under umask 022)."""
    return 0o666 & ~current_umask()


def give_umask_mode(path: str | os.PathLike[str]) -> None:
    """Give a file made by :func:`tempfile.mkstemp` (always 0600) the mode a plain ``open()`` would have."""
    os.chmod(path, file_mode())


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    The file ends with the mode the umask gives a new file (not mkstemp's 0600).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        give_umask_mode(tmp_name)
        os.replace(tmp_name, target)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return target


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write UTF-8 ``text`` atomically (LF line endings as given)."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def canonical_json(value: Any) -> str:
    """JSON with sorted keys and a trailing newline: the same value always gives the same bytes."""
    return json.dumps(value, indent=2, sort_keys=True, allow_nan=False) + "\n"


def write_json_atomic(path: str | os.PathLike[str], value: Any) -> Path:
    """Write ``value`` as canonical JSON, atomically."""
    return write_text_atomic(path, canonical_json(value))


def load_model_json(
    path: str | os.PathLike[str], default_name: str, what: str, build: Callable[[dict[str, Any]], T]
) -> T:
    """``build`` applied to :func:`read_model_json`'s object; its :class:`ModelError` names the file too."""
    from controller.errors import ModelError

    data = read_model_json(path, default_name, what)
    try:
        return build(data)
    except ModelError as error:
        source = Path(path) / default_name if Path(path).is_dir() else Path(path)
        raise ModelError(f"{what} {source}: {error}") from error


def read_model_json(path: str | os.PathLike[str], default_name: str, what: str) -> dict[str, Any]:
    """The JSON object in ``path`` (or ``default_name`` inside that folder).

    Raises :class:`controller.errors.ModelError` naming the file when it is missing, unreadable,
    not UTF-8 JSON, or not an object.
    """
    from controller.errors import ModelError

    source = Path(path)
    if source.is_dir():
        source = source / default_name
    try:
        data = json.loads(source.read_text(encoding="utf-8"))
    except FileNotFoundError as error:
        raise ModelError(f"no {what} at {source}") from error
    except json.JSONDecodeError as error:
        raise ModelError(f"{what} {source} is not JSON: {error}") from error
    except UnicodeDecodeError as error:  # a binary file: name it, not the codec
        raise ModelError(f"{what} {source} is not UTF-8 text (byte {error.start}): not a JSON file") from error
    except OSError as error:
        raise ModelError(f"cannot read {what} {source}: {error.strerror or error}") from error
    if not isinstance(data, dict):
        raise ModelError(f"{what} {source} is not a JSON object")
    return data
