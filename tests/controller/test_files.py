"""Atomic writes end with the mode the umask gives a new file, as ``open()`` would, not mkstemp's 0600."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest

from controller.files import current_umask, write_bytes_atomic, write_json_atomic
from hil.recording import CanTap


@pytest.fixture(params=[0o022, 0o027, 0o002])
def umask(request: pytest.FixtureRequest) -> Iterator[int]:
    old = os.umask(request.param)
    try:
        yield int(request.param)
    finally:
        os.umask(old)


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_the_umask_is_read_without_changing_it(umask: int) -> None:
    assert current_umask() == umask
    assert current_umask() == umask


def test_atomic_writes_get_the_umask_mode(tmp_path: Path, umask: int) -> None:
    assert mode(write_bytes_atomic(tmp_path / "a.bin", b"x")) == 0o666 & ~umask
    assert mode(write_json_atomic(tmp_path / "sub" / "b.json", {"a": 1})) == 0o666 & ~umask
    plain = tmp_path / "plain"
    plain.write_bytes(b"")
    assert mode(tmp_path / "a.bin") == mode(plain)


def test_a_can_recording_gets_the_umask_mode(tmp_path: Path, umask: int) -> None:
    tap = CanTap("pqlf-files-test", tmp_path / "r.blf")
    path = tap.close()
    assert path is not None and mode(path) == 0o666 & ~umask
