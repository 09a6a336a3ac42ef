"""HIL bench fixtures: every test that opens buses, ports or sockets must close them.

``no_leaks`` (used by the bench's tests through ``pytestmark``) fails a test that leaves
a python-can ``virtual`` channel of the bench open or a file descriptor (pty, socket) behind.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import can.interfaces.virtual as virtual
import pytest

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _open_bench_channels() -> dict[str, int]:
    return {name: len(queues) for name, queues in virtual.channels.items() if str(name).startswith("pqlf-hil-")}


def _fds() -> set[str]:
    return set(os.listdir("/proc/self/fd"))


@pytest.fixture
def no_leaks() -> Iterator[None]:
    fds_before = _fds()
    yield
    assert _open_bench_channels() == {}, "a test left a virtual CAN bus of the bench open"
    leaked = _fds() - fds_before
    targets = sorted(os.readlink(f"/proc/self/fd/{fd}") for fd in leaked if os.path.exists(f"/proc/self/fd/{fd}"))
    assert not [t for t in targets if "pts" in t or "ptmx" in t or t.startswith("socket:")], targets
