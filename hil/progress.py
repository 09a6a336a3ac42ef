"""Progress of a long run that is never silent: a tqdm bar on a terminal, else a line every ~30 s with an ETA."""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

LINE_EVERY_S = 30.0


class Progress:
    """Count ``total`` units of one phase; :meth:`update` after each, :meth:`close` at the end."""

    def __init__(self, total: int, desc: str, stream: TextIO | None = None, every_s: float = LINE_EVERY_S) -> None:
        self.total, self.desc, self.done = total, desc, 0
        self.stream = stream or sys.stderr
        self.every_s = every_s
        self.started = self.last_line = time.monotonic()
        self.bar: Any = None
        if self.stream.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, file=self.stream, unit="job" if total < 100 else "trial")
        else:
            self._line()

    def update(self, n: int = 1) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(n)
        elif time.monotonic() - self.last_line >= self.every_s:
            self._line()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        else:
            self._line()

    def _line(self) -> None:
        now = time.monotonic()
        self.last_line = now
        elapsed = now - self.started
        eta = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        eta_text = "?" if eta != eta else f"{eta:.0f} s"
        print(f"{self.desc}: {self.done}/{self.total} after {elapsed:.0f} s, ETA {eta_text}", file=self.stream,
              flush=True)  # fmt: skip
