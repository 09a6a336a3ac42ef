"""Where the evaluation's trials run: ``--executor process`` (the default pool) or ``dask:ADDRESS``.

``dask:local`` starts a ``distributed.LocalCluster`` bound to 127.0.0.1 (one single-threaded worker process per
``--workers``, no dashboard); ``dask:tcp://HOST:PORT`` (or ``dask:HOST:PORT``) joins a running scheduler, whose
workers must import this checkout at the same commit and read the models folder at the same path.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from concurrent.futures import Executor
from contextlib import contextmanager
from typing import Final

PROCESS: Final = "process"
DASK_PREFIX: Final = "dask:"
LOCAL: Final = "local"


def check_spec(spec: str) -> str:
    """``spec`` if it names an executor, else an error saying which forms there are (an argparse ``type``)."""
    address = spec.removeprefix(DASK_PREFIX)
    if spec == PROCESS or (spec.startswith(DASK_PREFIX) and address):
        return spec
    raise argparse.ArgumentTypeError(f"executor {spec!r}: use 'process', 'dask:local' or 'dask:tcp://HOST:PORT'")


def _scheduler_address(address: str) -> str:
    return address if "://" in address else f"tcp://{address}"


@contextmanager
def open_executor(spec: str, workers: int) -> Iterator[Executor | None]:
    """The executor ``spec`` names, closed on exit; ``None`` for ``process`` (``run_trials`` makes its own pool)."""
    if check_spec(spec) == PROCESS:
        yield None
        return
    from distributed import Client, LocalCluster  # imported here: a process-pool run does not pay for dask

    address = spec.removeprefix(DASK_PREFIX)
    if address == LOCAL:
        cluster = LocalCluster(n_workers=max(workers, 1), threads_per_worker=1, host="127.0.0.1",
                               dashboard_address=None, processes=True)  # fmt: skip
        with cluster, Client(cluster) as client:
            yield client.get_executor()
        return
    with Client(_scheduler_address(address)) as client:
        yield client.get_executor()
