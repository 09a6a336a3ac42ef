"""What a trial measured, the aggregates over trials, and the printed table.

Per trial (the paper's Section 4, our reading in docs/ARCHITECTURE.md):

* success: the goal reached without any collision within the step limit;
* collisions: every start of a contact, static and dynamic, counted by the plant;
* moving cost: travelled / Manhattan(start → goal) (the paper's) and travelled /
  straight line (continuous space: the first can fall below 1);
* detour %: (travelled − shortest) / shortest × 100, where shortest is the shortest
  collision-free path (A*, string-pulled) less the goal radius: a trial ends on entering
  the goal circle (aggregated over successful trials only: a failed trial's path is not
  a path to the goal); the moving costs use the paper's full start → goal distances,
  so a direct run shows slightly below 1 per straight line;
* steps: plant ticks;
* compute: the controller's own per-tick time (poll + decide + send), p50 / p99.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from typing import Any, Final

from controller.loop import Percentiles

TABLE_COLUMNS: Final = (
    ("trial", "{:<16}"),
    ("ok", "{:>3}"),
    ("coll", "{:>4}"),
    ("cost_mh", "{:>7}"),
    ("cost_sl", "{:>7}"),
    ("detour%", "{:>7}"),
    ("steps", "{:>5}"),
    ("p50_us", "{:>7}"),
    ("p99_us", "{:>7}"),
    ("stops", "{:>5}"),
)


def percentiles_us(samples: Sequence[int]) -> dict[str, float]:
    """Nearest-rank p50 / p99 / max of nanosecond samples, in µs."""
    p = Percentiles.of(list(samples))
    return {"p50": p.p50 / 1e3, "p99": p.p99 / 1e3, "max": p.max / 1e3}


def ratio(value: float, base: float) -> float | None:
    return value / base if base > 0 else None


def summary(values: Sequence[float]) -> dict[str, float | int | None]:
    """n, mean, SD, 95 % CI half-width (Student t) of ``values``."""
    n = len(values)
    if n == 0:
        return {"n": 0, "mean": None, "sd": None, "ci95": None}
    mean = statistics.fmean(values)
    if n == 1:
        return {"n": 1, "mean": mean, "sd": None, "ci95": None}
    sd = statistics.stdev(values)
    from scipy.stats import t  # type: ignore[import-untyped]  # heavy: only here

    return {"n": n, "mean": mean, "sd": sd, "ci95": float(t.ppf(0.975, n - 1)) * sd / math.sqrt(n)}


def aggregate(trials: Sequence[dict[str, Any]], compute_ns: Sequence[int]) -> dict[str, Any]:
    """Aggregates over ``trials`` (records of :func:`hil.lockstep.run_lockstep`) and all ticks' compute."""
    n = len(trials)
    ok = [t for t in trials if t["success"]]
    return {
        "trials": n,
        "successes": len(ok),
        "success_rate": len(ok) / n if n else None,
        "reached_goal": sum(1 for t in trials if t["reached_goal"]),
        "collisions": sum(t["collisions"]["total"] for t in trials),
        "collisions_static": sum(t["collisions"]["static"] for t in trials),
        "collisions_dynamic": sum(t["collisions"]["dynamic"] for t in trials),
        "trials_with_collision": sum(1 for t in trials if t["collisions"]["total"]),
        "moving_cost_manhattan": summary([t["moving_cost_manhattan"] for t in ok]),
        "moving_cost_straight": summary([t["moving_cost_straight"] for t in ok]),
        "detour_pct": summary([t["detour_pct"] for t in ok]),
        "steps": summary([t["steps"] for t in trials]),
        "compute_us": percentiles_us(compute_ns),
        "long_loops": sum(t["loop"]["long_loops"] for t in trials),
        "stop_ticks": sum(t["controller"]["decisions"].get("STOP", 0) for t in trials),
    }


def _fmt(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def table_row(trial: dict[str, Any]) -> list[str]:
    return [
        trial["scenario"],
        "yes" if trial["success"] else "no",
        str(trial["collisions"]["total"]),
        _fmt(trial["moving_cost_manhattan"]),
        _fmt(trial["moving_cost_straight"]),
        _fmt(trial["detour_pct"], 1),
        str(trial["steps"]),
        _fmt(trial["compute_us"]["p50"], 1),
        _fmt(trial["compute_us"]["p99"], 1),
        str(trial["controller"]["stop_events"]),
    ]


def format_table(trials: Sequence[dict[str, Any]], agg: dict[str, Any], title: str) -> str:
    """The human table: one line per trial, then the aggregates."""
    header = " ".join(fmt.format(name) for name, fmt in TABLE_COLUMNS)
    lines = [title, header, "-" * len(header)]
    for trial in trials:
        cells = table_row(trial)
        lines.append(" ".join(fmt.format(cell) for (_, fmt), cell in zip(TABLE_COLUMNS, cells, strict=True)))
    lines.append("-" * len(header))
    mc, sl, det = agg["moving_cost_manhattan"], agg["moving_cost_straight"], agg["detour_pct"]
    rate = agg["success_rate"]
    lines.append(
        f"success {agg['successes']}/{agg['trials']} ({_fmt(None if rate is None else 100 * rate, 0)} %), "
        f"collisions {agg['collisions']} (static {agg['collisions_static']}, "
        f"dynamic {agg['collisions_dynamic']}) in {agg['trials_with_collision']} trial(s)"
    )
    lines.append(
        f"moving cost (successful trials): {_fmt(mc['mean'])} per Manhattan, {_fmt(sl['mean'])} per straight line; "
        f"detour {_fmt(det['mean'], 1)} %; steps mean {_fmt(agg['steps']['mean'], 0)}"
    )
    cu = agg["compute_us"]
    lines.append(
        f"per-step compute: p50 {cu['p50']:.1f} µs, p99 {cu['p99']:.1f} µs, max {cu['max']:.1f} µs; "
        f"long loops {agg['long_loops']}"
    )
    return "\n".join(lines)
