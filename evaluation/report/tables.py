"""The paper's tables from trial results: pure functions from results to numbers, Markdown and CSV.

Nothing here runs a trial or writes a file (``evaluation.trials`` does). Path metrics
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

from evaluation.report.published import TABLE6_SUCCESS_STATS, TABLE11_ABLATION, TABLE12_SENSITIVITY

CONFIGS: Final = tuple((m, n) for m in ("regular", "random", "free") for n in (50, 100, 150))
CONFIG_NAMES: Final = tuple(f"{m}{n}" for m, n in CONFIGS)
LEARNED: Final = ("mlp", "ql", "pqlf", "pqlf-paper")
"""The learned methods: each is also run ablated (``<name>-ablated``: no table fallback)."""
METHODS: Final = ("local", "global", "naive", "bug2", "table", "mlp", "ql", "pqlf", "pqlf-paper", "mlp-ablated",
                  "ql-ablated", "pqlf-ablated", "pqlf-paper-ablated")  # fmt: skip
BASELINES: Final = ("local", "global", "naive", "bug2", "table", "mlp", "ql", "mlp-ablated", "ql-ablated")
NOT_REPRODUCED: Final = {
    "g2rl": "G2RL: a trained DRL agent on its own grid world; its code and weights are not part of this project",
    "discrete_orca": "Discrete-ORCA: a multi-agent velocity-obstacle planner; not implemented here",
    "primal": "PRIMAL: a multi-agent RL planner trained on its own maps; not implemented here",
}
"""The paper's columns with no counterpart here, and why (Tables 2–5 mark them "not reproduced")."""
ABLATION_CONFIGS: Final = ("regular100", "random100", "free100")
"""The paper's Table 11 averages over these."""
PATH_METRICS: Final = ("moving_cost", "detour_pct", "moving_cost_grid", "detour_grid_pct")


class Result(Protocol):
    """What a table needs of one trial (``evaluation.trials.TrialResult``)."""

    method: str
    config: str
    seed: int
    variant: str
    success: bool
    collision_static: bool
    collision_dynamic: bool
    mean_decide_s: float

    @property
    def moving_cost(self) -> float: ...
    @property
    def detour_pct(self) -> float: ...
    @property
    def moving_cost_grid(self) -> float: ...
    @property
    def detour_grid_pct(self) -> float: ...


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
    return _mean(v for v in (getattr(r, metric) for r in rows) if not math.isnan(v))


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
    head = ["config", *methods, *(f"paper {p}" + (" (not reproduced)" if p in NOT_REPRODUCED else "")
                                  for p in paper_cols)]  # fmt: skip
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


def proportion(k: int, n: int) -> dict[str, Any]:
    """k of n with Wilson and Clopper–Pearson 95 % intervals (as rates in [0, 1])."""
    if n == 0:
        return {"k": 0, "n": 0, "rate": math.nan, "wilson": (math.nan, math.nan), "clopper_pearson": (math.nan,) * 2}
    test = stats.binomtest(k, n)
    wilson, exact = test.proportion_ci(method="wilson"), test.proportion_ci(method="exact")
    return {"k": k, "n": n, "rate": k / n, "wilson": (float(wilson.low), float(wilson.high)),
            "clopper_pearson": (float(exact.low), float(exact.high))}  # fmt: skip


def compare_proportions(ka: int, na: int, kb: int, nb: int) -> dict[str, float]:
    """Two-sided p of Fisher's exact test and of Barnard's exact test on the 2 × 2 table."""
    if na == 0 or nb == 0:
        return {"fisher_p": math.nan, "barnard_p": math.nan}
    table = np.array([[ka, na - ka], [kb, nb - kb]])
    fisher = float(stats.fisher_exact(table).pvalue)
    # Barnard's test is undefined (nan) for a table with an empty column: identical all-or-nothing outcomes
    barnard = 1.0 if ka + kb in (0, na + nb) else float(stats.barnard_exact(table).pvalue)
    return {"fisher_p": fisher, "barnard_p": barnard}


def success_stats(rows: Sequence[Result]) -> dict[str, float]:
    """n, mean %, SD % of the 0/1 success outcomes and the Wilson 95 % interval (%)."""
    x = 100.0 * np.array([r.success for r in rows], dtype=float)
    n = len(x)
    if n == 0:
        return {"n": 0, "mean": math.nan, "sd": math.nan, "ci_low": math.nan, "ci_high": math.nan}
    low, high = proportion(int(x.sum() // 100), n)["wilson"]
    return {"n": n, "mean": float(x.mean()), "sd": float(x.std(ddof=1)) if n > 1 else 0.0, "ci_low": 100 * low,
            "ci_high": 100 * high}  # fmt: skip


def fisher(a: Sequence[Result], b: Sequence[Result]) -> float:
    """Two-sided p of Fisher's exact test on the success counts of ``a`` and ``b``."""
    return compare_proportions(sum(r.success for r in a), len(a), sum(r.success for r in b), len(b))["fisher_p"]


def strongest_baseline(results: Sequence[Result]) -> str:
    """The baseline with the highest success over all main trials (first in table order on a tie)."""
    present = [m for m in BASELINES if select(results, m, CONFIG_NAMES)]
    return max(present, key=lambda m: (metric_value(select(results, m, CONFIG_NAMES), "success"), -present.index(m)))


def table6(results: Sequence[Result], method: str = "pqlf") -> tuple[str, list[dict[str, Any]]]:
    """Mean, SD, 95 % CI of success per configuration for ``method`` and the strongest baseline, with the t-test."""
    if not any(select(results, m, CONFIG_NAMES) for m in BASELINES):
        return "### Table 6 — not run: no baseline among the evaluated methods\n", []
    base = strongest_baseline(results)
    rows: list[dict[str, Any]] = []
    for cfg in (*CONFIG_NAMES, "all"):
        cfgs = CONFIG_NAMES if cfg == "all" else (cfg,)
        ours, theirs = select(results, method, cfgs), select(results, base, cfgs)
        rows.append({"config": cfg, method: success_stats(ours), base: success_stats(theirs),
                     "fisher_p": fisher(ours, theirs)})  # fmt: skip
    lines = [f"### Table 6 — success statistics: {method} vs the strongest baseline ({base})", "",
             "Per configuration: mean and SD of the 0/1 success outcome (%), Wilson 95 % interval, two-sided "
             f"Fisher exact test ({method} vs {base}). Paper (G2RL, not reproduced, vs PQLF) beside it where the "
             "paper gives the configuration.", "",
             f"| config | {method} mean ± SD [Wilson 95 % CI] | {base} mean ± SD [Wilson 95 % CI] | Fisher p | "
             "paper G2RL | paper PQLF |", "|---|---|---|---|---|---|"]  # fmt: skip
    for row in rows:
        paper = [TABLE6_SUCCESS_STATS.get((row["config"], k)) for k in ("g2rl", "pqlf")]
        cells = [
            row["config"],
            _stats_cell(row[method]),
            _stats_cell(row[base]),
            _fmt(row["fisher_p"], ".3g"),
            *("—" if v is None else f"{v[0]} ± {v[1]} [{v[2]}, {v[3]}]" for v in paper),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n", rows


def _stats_cell(s: Mapping[str, float]) -> str:
    if s["n"] == 0:
        return "—"
    return f"{s['mean']:.1f} ± {s['sd']:.1f} [{_fmt(s['ci_low'], '.1f')}, {_fmt(s['ci_high'], '.1f')}] (n {s['n']})"


# --- ablation and sensitivity (Tables 11, 12) ------------------------------------------------------


TABLE11_ROWS: Final = ("ql-ablated", "mlp-ablated", "pqlf", "pqlf-ablated", "pqlf-paper", "pqlf-paper-ablated", "ql",
                        "mlp", "table")  # fmt: skip
PAPER_ROW_OF: Final = {"ql-ablated": "ql", "mlp-ablated": "mlp", "pqlf": "pqlf", "pqlf-paper": "pqlf"}
"""Which of the paper's Table 11 rows stands beside ours."""
TABLE11_METRICS: Final = ("moving_cost_grid", "detour_grid_pct", "moving_cost", "detour_pct", "success",
                          "mean_decide_s")  # fmt: skip


def table11(results: Sequence[Result]) -> tuple[str, dict[str, dict[str, float]]]:
    """Ablated and as-deployed learned methods on Regular100, Random100, Free100, beside the paper's Table 11."""
    ours = {m: {k: metric_value(rows, k) for k in TABLE11_METRICS}
            for m in TABLE11_ROWS if (rows := select(results, m, ABLATION_CONFIGS))}  # fmt: skip
    lines = ["### Table 11 — ablation (Regular100, Random100, Free100)", "",
             "`-ablated`: the learned policy alone picks among the seven manoeuvres while a sonar is blocked (no "
             "table fallback); without suffix: as deployed (the controller's arbitration). Grid metrics as the "
             "paper's (4-connected steps), continuous ones beside them; path metrics over successful trials; time "
             "= mean decision time per step (s). The paper's row is beside the row of the same model (QL-only and "
             "MLP-only are the ablated ones).", "",
             "| model | moving cost (grid) | detour % (grid) | moving cost (m) | detour % (m) | success % | time s | "
             "paper moving cost | paper detour % | paper success % | paper time s |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for m, row in ours.items():
        paper = TABLE11_ABLATION.get(PAPER_ROW_OF.get(m, ""), ("—",) * 4)
        cells = [m, *(_fmt(row[k], f) for k, f in zip(TABLE11_METRICS, (".2f", ".1f", ".2f", ".1f", ".1f", ".2e"),
                                                      strict=True)), *(str(v) for v in paper)]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n", ours


def variant_name(param: str, value: float) -> str:
    return f"{param}={value:g}"


def table12(results: Sequence[Result], config: str, defaults: Mapping[str, float], method: str = "pqlf",
            prefix: str = "", default_variant: str = "") -> tuple[str, list[dict[str, Any]]]:  # fmt: skip
    """``method``'s success on ``config`` per α, γ, ε value, the others at ``defaults``.

    A value's trials carry variant ``prefix + variant_name(param, value)``; the default's row is
    ``prefix + default_variant`` ("" for the tuned PQLF: its main run).
    """
    rows: list[dict[str, Any]] = []
    for param, paper in TABLE12_SENSITIVITY.items():
        for value, paper_pct in paper.items():
            name = default_variant if math.isclose(value, defaults[param]) else variant_name(param, value)
            s = success_stats(select(results, method, [config], (prefix + name) if name else ""))
            rows.append({"param": param, "value": value, "success": s["mean"], "n": s["n"], "paper": paper_pct})
    what = {
        "pqlf": "the tuned PQLF's recipe",
        "pqlf-paper": "the paper's recipe",
    }
    lines = [f"### Table 12 — sensitivity of {method} ({config}, success %)", "",
             f"One hyperparameter varied at a time, the others at {method}'s defaults "
             f"({', '.join(f'{k} {v:g}' for k, v in defaults.items())}): {what.get(method, method)}, every row (the "
             "default's too) trained on Regular100 alone for fewer episodes than the evaluated model "
             "(`r100_episodes` in summary.json's budget). "
             "For the tuned PQLF ε is the exploration rate on clear ticks; on blocked ticks it explores at its own "
             "per-decision rate (`blocked_epsilon`).",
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


def rows_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """CSV of flat dict rows (the keys of the first as the header)."""
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=list(rows[0]) if rows else ["none"], lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return out.getvalue()
