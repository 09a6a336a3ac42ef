"""Progress of a long run that is never silent: a tqdm bar on a terminal, else a line every ~30 s with an ETA."""

from __future__ import annotations

import sys
import threading
import time
from typing import Any, TextIO

LINE_EVERY_S = 30.0


class Progress:
    """Count ``total`` units of one phase; :meth:`update` after each, :meth:`close` at the end.

    Off a terminal a daemon thread prints the count, the elapsed time and the ETA every ``every_s``
    seconds, whether or not a unit finished (a long training job would otherwise leave minutes of silence).
    """

    def __init__(self, total: int, desc: str, stream: TextIO | None = None, every_s: float = LINE_EVERY_S) -> None:
        self.total, self.desc, self.done = total, desc, 0
        self.stream = stream or sys.stderr
        self.started = time.monotonic()
        self.bar: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if self.stream.isatty():
            from tqdm import tqdm  # type: ignore[import-untyped]

            self.bar = tqdm(total=total, desc=desc, file=self.stream)
        else:
            self.line()
            self._thread = threading.Thread(target=self._beat, args=(every_s,), daemon=True)
            self._thread.start()

    def update(self, n: int = 1) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.line()

    def _beat(self, every_s: float) -> None:
        while not self._stop.wait(every_s):
            self.line()

    def line(self) -> None:
        """One progress line: done/total, elapsed, ETA (from the mean time per finished unit)."""
        elapsed = time.monotonic() - self.started
        eta = f"{elapsed / self.done * (self.total - self.done):.0f} s" if self.done else "?"
        print(f"{self.desc}: {self.done}/{self.total} after {elapsed:.0f} s, ETA {eta}", file=self.stream, flush=True)
