"""The paper's tables from trial results: pure functions from results to numbers, Markdown and CSV.

Nothing here runs a trial or writes a file (``hil.evaluate`` does). Path metrics
(moving cost, detour) are means over successful trials; success statistics
treat each trial as a 0/1 outcome: mean and SD in %, a t-based 95 % CI clipped
to [0, 100], and Welch's two-sample t-test.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Final, Protocol

import numpy as np
from scipy import stats  # type: ignore[import-untyped]

from hil.paper_values import TABLE6_SUCCESS_STATS, TABLE11_ABLATION, TABLE12_SENSITIVITY

CONFIGS: Final = tuple((m, n) for m in ("regular", "random", "free") for n in (50, 100, 150))
CONFIG_NAMES: Final = tuple(f"{m}{n}" for m, n in CONFIGS)
METHODS: Final = ("local", "global", "naive", "bug2", "table", "mlp", "ql", "pqlf")
BASELINES: Final = ("local", "global", "naive", "bug2", "table", "mlp", "ql")
ABLATION_CONFIGS: Final = ("regular100", "random100", "free100")
"""The paper's Table 11 averages over these."""
PATH_METRICS: Final = ("moving_cost", "detour_pct")


class Result(Protocol):
    """What a table needs of one trial (``hil.evaluate.TrialResult``)."""

    method: str
    config: str
    variant: str
    success: bool
    collision_static: bool
    collision_dynamic: bool
    mean_decide_s: float

    @property
    def moving_cost(self) -> float: ...
    @property
    def detour_pct(self) -> float: ...


def _mean(values: Iterable[float]) -> float:
    v = list(values)
    return float(np.mean(v)) if v else math.nan


def select(results: Sequence[Result], method: str, configs: Iterable[str] | None = None,
           variant: str = "") -> list[Result]:  # fmt: skip
    wanted = None if configs is None else set(configs)
    return [
        r for r in results if r.method == method and r.variant == variant and (wanted is None or r.config in wanted)
    ]


def metric_value(rows: Sequence[Result], metric: str) -> float:
    """Mean of ``metric`` ("success" in %); path metrics over successful trials only."""
    if metric == "success":
        return _mean(100.0 * r.success for r in rows)
    if metric in PATH_METRICS:
        rows = [r for r in rows if r.success]
    return _mean(getattr(r, metric) for r in rows)


def metric_table(results: Sequence[Result], metric: str, configs: Sequence[str] = CONFIG_NAMES,
                 methods: Sequence[str] = METHODS) -> dict[str, dict[str, float]]:  # fmt: skip
    """config → method → mean of ``metric`` (main runs only)."""
    return {cfg: {m: metric_value(select(results, m, [cfg]), metric) for m in methods} for cfg in configs}


def markdown_table(title: str, ours: Mapping[str, Mapping[str, float]],
                   paper: Mapping[str, Mapping[str, float | None]] | None, fmt: str,
                   note: str = "") -> str:  # fmt: skip
    """Our values per configuration and method, the paper's beside them (``paper`` columns prefixed)."""
    methods = [m for m in METHODS if any(not math.isnan(row.get(m, math.nan)) for row in ours.values())]
    paper_cols = list(next(iter(paper.values())).keys()) if paper else []
    head = ["config", *methods, *(f"paper {p}" for p in paper_cols)]
    lines = [f"### {title}", "", note, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for cfg, row in ours.items():
        cells = [cfg, *(_fmt(row[m], fmt) for m in methods)]
        if paper:
            cells += ["—" if paper[cfg][p] is None else f"{paper[cfg][p]}" for p in paper_cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _fmt(value: float, fmt: str) -> str:
    return "—" if math.isnan(value) else format(value, fmt)


def table_csv(ours: Mapping[str, Mapping[str, float]]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    methods = list(next(iter(ours.values())).keys()) if ours else []
    w.writerow(["config", *methods])
    for cfg, row in ours.items():
        w.writerow([cfg, *(f"{row[m]:.6g}" for m in methods)])
    return out.getvalue()


# --- success statistics (Tables 5, 6) --------------------------------------------------------------


def success_stats(rows: Sequence[Result]) -> dict[str, float]:
    """n, mean %, SD %, and a t-based 95 % CI (clipped to [0, 100]) of the 0/1 success outcomes."""
    x = 100.0 * np.array([r.success for r in rows], dtype=float)
    n = len(x)
    if n == 0:
        return {"n": 0, "mean": math.nan, "sd": math.nan, "ci_low": math.nan, "ci_high": math.nan}
    sd = float(x.std(ddof=1)) if n > 1 else 0.0
    half = float(stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n) if n > 1 else math.nan
    mean = float(x.mean())
    return {"n": n, "mean": mean, "sd": sd, "ci_low": max(0.0, mean - half), "ci_high": min(100.0, mean + half)}


def welch(a: Sequence[Result], b: Sequence[Result]) -> tuple[float, float]:
    """Welch's t statistic and two-sided p-value of success(a) − success(b); (0, 1) when both are constant alike."""
    xa = np.array([r.success for r in a], dtype=float)
    xb = np.array([r.success for r in b], dtype=float)
    if len(xa) < 2 or len(xb) < 2:
        return math.nan, math.nan
    if xa.var() == 0 and xb.var() == 0:
        return (0.0, 1.0) if xa.mean() == xb.mean() else (math.copysign(math.inf, xa.mean() - xb.mean()), 0.0)
    t, p = stats.ttest_ind(xa, xb, equal_var=False)
    return float(t), float(p)


def success_test(results: Sequence[Result], a: str, b: str) -> dict[str, Any]:
    """Success of ``a`` and ``b`` over all main trials and Welch's t-test on the 0/1 outcomes."""
    ra, rb = select(results, a, CONFIG_NAMES), select(results, b, CONFIG_NAMES)
    t, p = welch(ra, rb)
    return {"a": a, "b": b, "rate_a": _mean(r.success for r in ra), "rate_b": _mean(r.success for r in rb),
            "n_a": len(ra), "n_b": len(rb), "t": t, "p": p}  # fmt: skip


def strongest_baseline(results: Sequence[Result]) -> str:
    """The baseline with the highest success over all main trials (first in table order on a tie)."""
    present = [m for m in BASELINES if select(results, m, CONFIG_NAMES)]
    return max(present, key=lambda m: (metric_value(select(results, m, CONFIG_NAMES), "success"), -present.index(m)))


def table6(results: Sequence[Result], method: str = "pqlf") -> tuple[str, list[dict[str, Any]]]:
    """Mean, SD, 95 % CI of success per configuration for ``method`` and the strongest baseline, with the t-test."""
    base = strongest_baseline(results)
    rows: list[dict[str, Any]] = []
    for cfg in (*CONFIG_NAMES, "all"):
        cfgs = CONFIG_NAMES if cfg == "all" else (cfg,)
        ours, theirs = select(results, method, cfgs), select(results, base, cfgs)
        t, p = welch(ours, theirs)
        rows.append({"config": cfg, method: success_stats(ours), base: success_stats(theirs), "t": t, "p": p})
    lines = [f"### Table 6 — success statistics: {method} vs the strongest baseline ({base})", "",
             "Per configuration: mean and SD of the 0/1 success outcome (%), t-based 95 % CI, Welch's t-test "
             f"({method} − {base}). Paper (G2RL vs PQLF) beside it where the paper gives the configuration.", "",
             f"| config | {method} mean ± SD [95 % CI] | {base} mean ± SD [95 % CI] | t | p | "
             "paper G2RL | paper PQLF |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for row in rows:
        paper = [TABLE6_SUCCESS_STATS.get((row["config"], k)) for k in ("g2rl", "pqlf")]
        cells = [
            row["config"],
            _stats_cell(row[method]),
            _stats_cell(row[base]),
            _fmt(row["t"], ".3f"),
            _fmt(row["p"], ".3g"),
            *("—" if v is None else f"{v[0]} ± {v[1]} [{v[2]}, {v[3]}]" for v in paper),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n", rows


def _stats_cell(s: Mapping[str, float]) -> str:
    if s["n"] == 0:
        return "—"
    return f"{s['mean']:.1f} ± {s['sd']:.1f} [{_fmt(s['ci_low'], '.1f')}, {_fmt(s['ci_high'], '.1f')}] (n {s['n']})"


# --- ablation and sensitivity (Tables 11, 12) ------------------------------------------------------


def table11(results: Sequence[Result]) -> tuple[str, dict[str, dict[str, float]]]:
    """QL / MLP / PQLF on Regular100, Random100, Free100: moving cost, detour, success, time per step."""
    ours = {}
    for m in ("ql", "mlp", "pqlf"):
        rows = select(results, m, ABLATION_CONFIGS)
        ours[m] = {k: metric_value(rows, k) for k in ("moving_cost", "detour_pct", "success", "mean_decide_s")}
    lines = ["### Table 11 — ablation (Regular100, Random100, Free100)", "",
             "Moving cost and detour over successful trials; time = mean decision time per step (s).", "",
             "| model | moving cost | detour % | success % | time s | paper moving cost | paper detour % | "
             "paper success % | paper time s |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for m, row in ours.items():
        paper = TABLE11_ABLATION[m]
        cells = [
            m,
            _fmt(row["moving_cost"], ".2f"),
            _fmt(row["detour_pct"], ".1f"),
            _fmt(row["success"], ".1f"),
            _fmt(row["mean_decide_s"], ".2e"),
            *(str(v) for v in paper),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n", ours


def variant_name(param: str, value: float) -> str:
    return f"{param}={value:g}"


def table12(results: Sequence[Result], config: str, defaults: Mapping[str, float]) -> tuple[str, list[dict[str, Any]]]:
    """PQLF success on ``config`` per α, γ, ε value (the others at ``defaults``; the default's row is the main run)."""
    rows: list[dict[str, Any]] = []
    for param, paper in TABLE12_SENSITIVITY.items():
        for value, paper_pct in paper.items():
            variant = "" if math.isclose(value, defaults[param]) else variant_name(param, value)
            s = success_stats(select(results, "pqlf", [config], variant))
            rows.append({"param": param, "value": value, "success": s["mean"], "n": s["n"], "paper": paper_pct})
    lines = [f"### Table 12 — sensitivity of PQLF ({config}, success %)", "",
             "One hyperparameter varied at a time, the others at our defaults "
             f"({', '.join(f'{k} {v:g}' for k, v in defaults.items())}); every variant trained from scratch. "
             "ε is the exploration rate on clear ticks (the paper's); on blocked ticks PQLF explores at its own "
             "per-decision rate (`blocked_epsilon`), so the ε rows say little about exploration where it matters.",
             "", "| parameter | value | success % | n | paper success % |", "|---|---|---|---|---|"]  # fmt: skip
    for row in rows:
        lines.append(f"| {row['param']} | {row['value']:g} | {_fmt(row['success'], '.1f')} | {row['n']} | "
                     f"{row['paper']} |")  # fmt: skip
    return "\n".join(lines) + "\n", rows


# --- failures, deviations, the done-when checks ---------------------------------------------------


def failure_table(results: Sequence[Result], methods: Sequence[str] = METHODS) -> str:
    """Per method over the main trials: successes, static and dynamic collisions, timeouts."""
    lines = ["### Outcomes over all main trials", "", "| method | n | success | static collision | "
             "dynamic collision | timeout |", "|---|---|---|---|---|---|"]  # fmt: skip
    for m in methods:
        rows = select(results, m, CONFIG_NAMES)
        if not rows:
            continue
        static = sum(r.collision_static for r in rows)
        dynamic = sum(r.collision_dynamic and not r.collision_static for r in rows)
        timeout = sum(not r.success and not r.collision_static and not r.collision_dynamic for r in rows)
        lines.append(f"| {m} | {len(rows)} | {sum(r.success for r in rows)} | {static} | {dynamic} | {timeout} |")
    return "\n".join(lines) + "\n"


def free_static_rates(results: Sequence[Result]) -> dict[str, float]:
    """Share of trials with a static collision, per method and Free configuration."""
    return {f"{m}@{cfg}": _mean(r.collision_static for r in select(results, m, [cfg]))
            for m in METHODS for cfg in ("free50", "free100", "free150") if select(results, m, [cfg])}  # fmt: skip


def done_when(results: Sequence[Result]) -> dict[str, Any]:
    """The issue's measurable checks: PQLF beats table and QL on success; Free static collisions ≤ 5 %."""
    names = {r.method for r in results}
    tests = [success_test(results, "pqlf", other) for other in ("table", "ql") if {"pqlf", other} <= names]
    free_static = free_static_rates(results)
    return {
        "pqlf_beats_table_and_ql": bool(tests) and all(t["rate_a"] > t["rate_b"] for t in tests),
        "success_tests": tests,
        "free_static_collision_rate": free_static,
        "free_static_collisions_within_5pct": all(v <= 0.05 for v in free_static.values() if not math.isnan(v)),
    }
