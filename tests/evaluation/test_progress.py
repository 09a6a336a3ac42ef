"""A long phase is never silent off a terminal: a line every period, with the count and an ETA."""

from __future__ import annotations

import io
import time

from evaluation.progress import Progress


def test_lines_come_on_time_even_when_nothing_finishes():
    out = io.StringIO()
    progress = Progress(4, "training", stream=out, every_s=0.05)
    time.sleep(0.3)  # no unit finished yet: the heartbeat still speaks
    progress.update(2)
    progress.close()
    lines = out.getvalue().splitlines()
    assert len(lines) >= 4 and lines[1].startswith("training: 0/4 after") and lines[1].endswith("ETA ?")
    assert lines[-1].startswith("training: 2/4") and "ETA" in lines[-1] and "?" not in lines[-1]
