"""Statistics that fit the data (docs/EVALUATION.md, "Statistics"), and the per-failure tables.

- A success rate is a proportion: Wilson and Clopper–Pearson 95 % intervals (``scipy.stats.binomtest``),
  two-sample comparison by Fisher's exact test and Barnard's exact test (two-sided).
- A continuous metric (grid moving cost, grid detour) over successful trials: Welch's t-test and a
  seeded percentile bootstrap 95 % interval of the difference of means.
- Each failed trial gets its cause (static collision, moving collision, timeout) and whether any method
  succeeded on the same scenario; per configuration, the share of scenarios some method solved is the
  upper bound on any method's success there.

Every p-value is printed with the name of its test. Pure functions: nothing here writes a file.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Final

import numpy as np
from scipy import stats  # type: ignore[import-untyped]

from evaluation.report.tables import CONFIG_NAMES, Result, compare_proportions, proportion, select

BOOTSTRAP_RESAMPLES: Final = 2000
CLAIM_METRICS: Final = ("moving_cost_grid", "detour_grid_pct")


def compare_means(a: Sequence[float], b: Sequence[float], seed: int = 0) -> dict[str, float]:
    """Mean difference a − b, Welch's t-test, and a seeded percentile bootstrap 95 % CI of the difference."""
    xa, xb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    out = {"mean_a": _mean(xa), "mean_b": _mean(xb), "diff": _mean(xa) - _mean(xb), "welch_t": math.nan,
           "welch_p": math.nan, "ci_low": math.nan, "ci_high": math.nan}  # fmt: skip
    if len(xa) < 2 or len(xb) < 2:
        return out
    t = stats.ttest_ind(xa, xb, equal_var=False)
    out["welch_t"], out["welch_p"] = float(t.statistic), float(t.pvalue)
    boot = stats.bootstrap((xa, xb), _diff_of_means, n_resamples=BOOTSTRAP_RESAMPLES, method="percentile",
                           vectorized=True, rng=np.random.default_rng(seed))  # fmt: skip
    out["ci_low"], out["ci_high"] = float(boot.confidence_interval.low), float(boot.confidence_interval.high)
    return out


def _diff_of_means(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    result: np.ndarray = np.mean(a, axis=axis) - np.mean(b, axis=axis)
    return result


def _mean(x: np.ndarray) -> float:
    return float(x.mean()) if len(x) else math.nan


def _values(rows: Sequence[Result], metric: str) -> list[float]:
    values = [getattr(r, metric) for r in rows if r.success]
    return [float(v) for v in values if v is not None and math.isfinite(v)]


def claim(results: Sequence[Result], a: str, b: str, configs: Sequence[str] = CONFIG_NAMES) -> dict[str, Any]:
    """Does ``a`` beat ``b``? Success (proportions, Fisher, Barnard) and the grid path metrics (Welch, bootstrap)."""
    ra, rb = select(results, a, configs), select(results, b, configs)
    pa = proportion(sum(r.success for r in ra), len(ra))
    pb = proportion(sum(r.success for r in rb), len(rb))
    row: dict[str, Any] = {"a": a, "b": b, "success_a": pa, "success_b": pb,
                           **compare_proportions(pa["k"], pa["n"], pb["k"], pb["n"])}  # fmt: skip
    for metric in CLAIM_METRICS:
        row[metric] = compare_means(_values(ra, metric), _values(rb, metric))
    return row


def _pct_ci(p: dict[str, Any], key: str) -> str:
    low, high = p[key]
    return f"[{100 * low:.1f}, {100 * high:.1f}]"


def claim_section(rows: Sequence[dict[str, Any]], title: str, scope: str) -> str:
    """Markdown of :func:`claim` rows."""
    lines = [f"### {title}", "", scope, "",
             "| a vs b | success a | success b | Fisher p | Barnard p | grid moving cost a − b [bootstrap 95 % "
             "CI], Welch p | grid detour % a − b [bootstrap 95 % CI], Welch p |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        sa, sb = r["success_a"], r["success_b"]
        cells = [f"{r['a']} vs {r['b']}"]
        for p in (sa, sb):
            cells.append(f"{p['k']}/{p['n']} = {100 * p['rate']:.1f} % (Wilson {_pct_ci(p, 'wilson')}, "
                         f"Clopper–Pearson {_pct_ci(p, 'clopper_pearson')})" if p["n"] else "—")  # fmt: skip
        cells += [f"{r['fisher_p']:.3g}", f"{r['barnard_p']:.3g}"]
        for metric, fmt in zip(CLAIM_METRICS, (".3f", ".1f"), strict=True):
            m = r[metric]
            cells.append(
                "—"
                if math.isnan(m["diff"])
                else f"{m['diff']:{fmt}} [{m['ci_low']:{fmt}}, {m['ci_high']:{fmt}}], p = {m['welch_p']:.3g}"
            )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# --- failures and the per-scenario upper bound -------------------------------------------------------


def cause(r: Result) -> str:
    """ "success", "static collision", "moving collision" or "timeout" (a static contact wins a tie)."""
    if r.success:
        return "success"
    if r.collision_static:
        return "static collision"
    return "moving collision" if r.collision_dynamic else "timeout"


def solvers(results: Sequence[Result], methods: Sequence[str]) -> dict[tuple[str, int], list[str]]:
    """(config, seed) → the methods (of ``methods``) that succeeded on that scenario."""
    out: dict[tuple[str, int], list[str]] = {}
    wanted = set(methods)
    for r in results:
        if r.variant == "" and r.method in wanted and r.config in CONFIG_NAMES:
            key = (r.config, r.seed)
            out.setdefault(key, [])
            if r.success:
                out[key].append(r.method)
    return out


def failures(results: Sequence[Result], methods: Sequence[str]) -> list[dict[str, Any]]:
    """Each failed main trial: method, scenario, cause, and which other methods succeeded on the scenario."""
    solved = solvers(results, methods)
    return [{"method": r.method, "config": r.config, "seed": r.seed, "cause": cause(r),
             "solved_by": " ".join(m for m in solved[(r.config, r.seed)] if m != r.method)}
            for r in results if r.variant == "" and r.method in methods and r.config in CONFIG_NAMES
            and not r.success]  # fmt: skip


def failure_section(rows: Sequence[dict[str, Any]], methods: Sequence[str]) -> str:
    """Per method: failures by cause, split into avoidable (another method solved the scenario) or not."""
    causes = ("static collision", "moving collision", "timeout")
    lines = ["### Failures by cause (avoidable: some other method succeeded on the same scenario)", "",
             "Every failed trial is listed in `failures.csv` with the methods that solved its scenario.", "",
             "| method | " + " | ".join(f"{c} (avoidable)" for c in causes) + " | failures | avoidable |",
             "|---|" + "---|" * (len(causes) + 2)]  # fmt: skip
    for m in methods:
        mine = [r for r in rows if r["method"] == m]
        cells = [f"{sum(r['cause'] == c for r in mine)} ({sum(r['cause'] == c and bool(r['solved_by']) for r in mine)})"
                 for c in causes]  # fmt: skip
        avoidable = sum(bool(r["solved_by"]) for r in mine)
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {len(mine)} | {avoidable} |")
    return "\n".join(lines) + "\n"


def upper_bound(results: Sequence[Result], methods: Sequence[str]) -> dict[str, float]:
    """Per configuration (and "all"): % of scenarios on which at least one of ``methods`` succeeded."""
    solved = solvers(results, methods)
    out = {}
    for cfg in (*CONFIG_NAMES, "all"):
        keys = [k for k in solved if (cfg == "all" and k[0] in CONFIG_NAMES) or k[0] == cfg]
        out[cfg] = 100.0 * sum(bool(solved[k]) for k in keys) / len(keys) if keys else math.nan
    return out


CLAIM_PAIRS: Final = (("pqlf", "ql-ablated"), ("pqlf", "mlp-ablated"), ("pqlf", "table"),
                      ("pqlf-ablated", "ql-ablated"), ("pqlf-ablated", "mlp-ablated"), ("pqlf-paper", "ql-ablated"),
                      ("pqlf-paper", "mlp-ablated"), ("pqlf-paper", "table"), ("pqlf-paper-ablated", "ql-ablated"),
                      ("pqlf-paper-ablated", "mlp-ablated"))  # fmt: skip
"""Table 11's claim: PQLF (as deployed and ablated) against Q-learning only and MLP only (ablated), and the table."""


def json_safe(value: Any) -> Any:
    """``value`` with every NaN float as ``None`` and tuples as lists (strict JSON has no NaN)."""
    if isinstance(value, float):
        return None if math.isnan(value) else value
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def done_when(results: Sequence[Result], pairs: Sequence[tuple[str, str]] = CLAIM_PAIRS) -> dict[str, Any]:
    """The claim's tests over all main trials, and Free static collisions ≤ 5 %."""
    names = {r.method for r in results if r.variant == ""}
    claims = [claim(results, a, b) for a, b in pairs if {a, b} <= names]
    free = {
        f"{m}@{cfg}": float(np.mean([r.collision_static for r in rows]))
        for m in sorted(names)
        for cfg in ("free50", "free100", "free150")
        if (rows := select(results, m, [cfg]))
    }
    return {
        "claims": claims,
        **_beats_ablations(claims, "pqlf", "pqlf"),
        **_beats_ablations(claims, "pqlf-paper", "pqlf_paper"),
        "free_static_collision_rate": free,
        "free_static_collisions_within_5pct": all(v <= 0.05 for v in free.values()),
        "free_static_collisions_over_5pct": sorted(k for k, v in free.items() if v > 0.05),
    }


def _beats_ablations(claims: Sequence[dict[str, Any]], method: str, key: str) -> dict[str, bool]:
    """Table 11's claim for one method (the shipped PQLF, or the paper's recipe): a higher success than each
    ablation, and significantly so (Fisher's exact p < 0.05); False when no ablation was run."""
    wins = [c for c in claims if c["a"] == method and c["b"].endswith("-ablated")]
    higher = bool(wins) and all(c["success_a"]["rate"] > c["success_b"]["rate"] for c in wins)
    return {
        f"{key}_beats_ablations": higher,
        f"{key}_beats_ablations_significantly": higher and all(c["fisher_p"] < 0.05 for c in wins),
    }


def upper_bound_section(bound: dict[str, float], same_observations: dict[str, float] | None = None) -> str:
    """Table 5's upper bound rows: no method can beat the share of scenarios some method solved; the second row
    counts only the methods that see what PQLF sees (the class methods: three sonars and the goal, no map)."""
    head = list(bound)
    lines = ["### Per-scenario upper bound (success %)", "",
             "Share of scenarios on which at least one method succeeded (the evaluation's best possible "
             "per-scenario combination); the second row counts only the class methods (table, MLP, Q-learning, "
             "PQLF: the same observations, no map), what a policy over PQLF's inputs is shown to reach.", "",
             "| | " + " | ".join(head) + " |", "|---|" + "---|" * len(head),
             "| upper bound, every method | " + " | ".join(f"{v:.1f}" for v in bound.values()) + " |"]  # fmt: skip
    if same_observations:
        lines.append("| upper bound, class methods | " + " | ".join(f"{same_observations[k]:.1f}" for k in head) + " |")
    return "\n".join(lines) + "\n"


def override_section(results: Sequence[Result], methods: Sequence[str]) -> str:
    """Per class method: ticks on which the controller's arbitration overrode the policy (none when ablated)."""
    lines = ["### Arbitration overrides (main trials)", "",
             "Ticks on which the controller replaced the policy's class (a \"clear\" answer while a sonar is "
             "blocked, or a manoeuvre while nothing is), out of the deciding ticks with a sonar blocked.", "",
             "| method | overridden ticks | blocked ticks | success |", "|---|---|---|---|"]  # fmt: skip
    for m in methods:
        rows = [r for r in select(results, m, CONFIG_NAMES) if getattr(r, "class_pairs", ())]
        if rows:
            overrides = sum(getattr(r, "overrides", 0) for r in rows)
            blocked = sum(getattr(r, "blocked_ticks", 0) for r in rows)
            lines.append(f"| {m} | {overrides} | {blocked} | {sum(r.success for r in rows)}/{len(rows)} |")
    return "\n".join(lines) + "\n"


def _yes(value: bool) -> str:
    return "yes" if value else "no"


def confirmation_section(results: Sequence[Result], methods: Sequence[str], ranges: dict[str, int],
                         trials: int) -> str:  # fmt: skip
    """Success on the evaluation seeds beside the untouched confirmation seeds, with Wilson intervals."""
    ev, conf = ranges["evaluation"], ranges["confirmation"]
    lines = ["### Confirmation run (seeds never used for a choice)", "",
             f"Scenario seeds: development {ranges['development']}+ (for tuning; never evaluated here), evaluation "
             f"{ev}–{ev + trials - 1}, confirmation {conf}–{conf + trials - 1}, per configuration. Fisher p "
             "compares the two samples; the intervals overlap or not; and the strict reading, whether the "
             "evaluation's rate lies in the confirmation's interval (an evaluation of n/n lies outside the "
             "interval of any confirmation short of n/n).", "",
             "| method | evaluation success [Wilson 95 % CI] | confirmation success [Wilson 95 % CI] | Fisher p | "
             "intervals overlap | evaluation's rate in the confirmation's interval |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for m in methods:
        a = [r for r in results if r.method == m and r.variant == "" and r.config in CONFIG_NAMES]
        b = [r for r in results if r.method == m and r.variant == "confirm"]
        if not a or not b:
            continue
        pa, pb = proportion(sum(r.success for r in a), len(a)), proportion(sum(r.success for r in b), len(b))
        p = compare_proportions(pa["k"], pa["n"], pb["k"], pb["n"])["fisher_p"]
        (a_low, a_high), (b_low, b_high) = pa["wilson"], pb["wilson"]
        overlap, inside = a_low <= b_high and b_low <= a_high, b_low <= pa["rate"] <= b_high
        lines.append(f"| {m} | {pa['k']}/{pa['n']} {_pct_ci(pa, 'wilson')} | {pb['k']}/{pb['n']} "
                     f"{_pct_ci(pb, 'wilson')} | {p:.3g} | {_yes(overlap)} | {_yes(inside)} |")  # fmt: skip
    return "\n".join(lines) + "\n"
