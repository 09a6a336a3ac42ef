"""PQLF's targets, each met or missed, by how much, and why (from the failure causes).

The targets (as deployed, over the main trials): success ≥ 99 % over all of them and ≥ 97 % in each
configuration; a higher success than table-only and each ablation (ablated Q-learning-only, ablated
MLP-only) with Fisher's exact p < 0.05; grid moving cost and grid detour no worse than table-only (the
bootstrap 95 % interval of PQLF − table reaches 0 or below). "By how much" is in trials: how many more
successes would meet the target. "Why" is the failures by cause, and for each failure whether a class
method (PQLF's own observations, no map) or any method solved that scenario: what no method solved is
beyond what the evaluation shows reachable.

``python -m evaluation.report.targets build/paper/trials.csv`` prints the section from an evaluation's
``trials.csv``, without running anything. Pure functions otherwise: nothing here writes a file.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from evaluation.report.stats import CLAIM_METRICS, cause, claim, solvers
from evaluation.report.tables import CONFIG_NAMES, Result, compare_proportions, proportion, select
from evaluation.trials import CLASS_METHODS, read_results_csv

CAUSES: Final = ("static collision", "moving collision", "timeout")


@dataclass(frozen=True)
class TargetSpec:
    """What the method must reach (the defaults are PQLF's)."""

    method: str = "pqlf"
    overall: float = 0.99
    """Least success rate over all main trials."""
    per_configuration: float = 0.97
    """Least success rate in each configuration."""
    rivals: tuple[str, ...] = ("table", "ql-ablated", "mlp-ablated")
    """Methods it must beat on success, each with Fisher's exact p < ``alpha``."""
    alpha: float = 0.05
    path_rival: str = "table"
    """The method it must be no worse than on the grid path metrics."""


def successes_needed(rate: float, n: int) -> int:
    """The fewest successes of ``n`` trials with a success rate ≥ ``rate``."""
    return min(n, math.ceil(rate * n - 1e-9))


def successes_to_beat(k_rival: int, n_rival: int, n: int, alpha: float) -> int | None:
    """The fewest successes of ``n`` with a higher rate than ``k_rival``/``n_rival`` and Fisher p < ``alpha``;
    None when even ``n`` of ``n`` is not enough."""
    for k in range(n + 1):
        if k * n_rival > k_rival * n and compare_proportions(k, n, k_rival, n_rival)["fisher_p"] < alpha:
            return k
    return None


def _success(rows: Sequence[Result], rate: float) -> dict[str, Any]:
    k, n = sum(r.success for r in rows), len(rows)
    needed = successes_needed(rate, n)
    return {**proportion(k, n), "target": rate, "needed": needed, "short": max(0, needed - k), "met": k >= needed}


def _failures(rows: Sequence[Result], by_class: dict[tuple[str, int], list[str]],
              by_any: dict[tuple[str, int], list[str]], method: str) -> dict[str, Any]:  # fmt: skip
    """The failed trials of ``rows`` by cause, and how many of them another method solved."""
    failed = [r for r in rows if not r.success]

    def others(solved: dict[tuple[str, int], list[str]], r: Result) -> bool:
        return any(m != method for m in solved.get((r.config, r.seed), []))

    return {
        "failures": len(failed),
        "by_cause": {c: sum(cause(r) == c for r in failed) for c in CAUSES},
        "solved_by_a_class_method": sum(others(by_class, r) for r in failed),
        "solved_by_another_method_only": sum(others(by_any, r) and not others(by_class, r) for r in failed),
        "solved_by_none": [f"{r.config} seed {r.seed}" for r in failed if not others(by_any, r)],
    }


def _reachable(keys: Sequence[tuple[str, int]], solved: dict[tuple[str, int], list[str]]) -> int:
    return sum(bool(solved.get(k)) for k in keys)


def assess(results: Sequence[Result], class_methods: Sequence[str], spec: TargetSpec = TargetSpec()) -> dict[str, Any]:
    """Every target of ``spec`` over the main trials: measured, met, short by (trials), and the failures behind it.

    ``class_methods`` are the methods that see what the method sees (their union bounds what a policy over the
    same observations is shown to reach). Raises ``ValueError`` when the method has no main trials.
    """
    mine = select(results, spec.method, CONFIG_NAMES)
    if not mine:
        raise ValueError(f"no main trials of {spec.method!r} to assess")
    names = {r.method for r in results if r.variant == ""}
    by_class = solvers(results, [m for m in class_methods if m in names])
    by_any = solvers(results, sorted(names))
    configs = []
    for cfg in CONFIG_NAMES:
        rows = [r for r in mine if r.config == cfg]
        if rows:
            keys = [(r.config, r.seed) for r in rows]
            configs.append({"config": cfg, **_success(rows, spec.per_configuration),
                            **_failures(rows, by_class, by_any, spec.method),
                            "reachable_by_class_methods": _reachable(keys, by_class),
                            "reachable_by_any_method": _reachable(keys, by_any)})  # fmt: skip
    keys = [(r.config, r.seed) for r in mine]
    overall = {**_success(mine, spec.overall), **_failures(mine, by_class, by_any, spec.method),
               "reachable_by_class_methods": _reachable(keys, by_class),
               "reachable_by_any_method": _reachable(keys, by_any)}  # fmt: skip
    rivals = []
    for rival in spec.rivals:
        theirs = select(results, rival, CONFIG_NAMES)
        if not theirs:
            continue
        c = claim(results, spec.method, rival)
        k, n = c["success_a"]["k"], c["success_a"]["n"]
        needed = successes_to_beat(c["success_b"]["k"], c["success_b"]["n"], n, spec.alpha)
        met = c["success_a"]["rate"] > c["success_b"]["rate"] and c["fisher_p"] < spec.alpha
        rivals.append({"rival": rival, "k": k, "n": n, "k_rival": c["success_b"]["k"], "n_rival": c["success_b"]["n"],
                       "fisher_p": c["fisher_p"], "needed": needed,
                       "short": None if needed is None else max(0, needed - k), "met": met})  # fmt: skip
    paths = {}
    if select(results, spec.path_rival, CONFIG_NAMES):
        c = claim(results, spec.method, spec.path_rival)
        for metric in CLAIM_METRICS:
            m = c[metric]
            paths[metric] = {**m, "met": not math.isnan(m["ci_low"]) and m["ci_low"] <= 0.0}
    return {"method": spec.method, "spec": {"overall": spec.overall, "per_configuration": spec.per_configuration,
            "alpha": spec.alpha, "path_rival": spec.path_rival}, "overall": overall, "configurations": configs,
            "rivals": rivals, "paths": paths,
            "all_met": overall["met"] and all(c["met"] for c in configs) and all(r["met"] for r in rivals)
            and all(p["met"] for p in paths.values())}  # fmt: skip


def _pct(p: dict[str, Any]) -> str:
    low, high = p["wilson"]
    return f"{p['k']}/{p['n']} = {100 * p['rate']:.1f} % [{100 * low:.1f}, {100 * high:.1f}]"


def _short(met: bool, short: int | None) -> str:
    if met:
        return "—"
    return "not reachable in these trials" if short is None else f"{short} trial{'s' * (short != 1)}"


def _causes(f: dict[str, Any]) -> str:
    return ", ".join(f"{v} {c}{'s' * (v != 1)}" for c, v in f["by_cause"].items() if v) or "none"


def why(a: dict[str, Any]) -> str:
    """The failures behind the success targets, in one paragraph."""
    o, method = a["overall"], a["method"]
    text = (f"{method}'s {o['failures']} failures: {_causes(o)}. The other class methods (the same observations, "
            f"no map) solved {o['solved_by_a_class_method']} of those scenarios, only a map-based or other method "
            f"{o['solved_by_another_method_only']}, and no method {len(o['solved_by_none'])}"
            + (f" ({', '.join(o['solved_by_none'])})" if o["solved_by_none"] else "") + ". "
            f"Solving every scenario some class method solved gives {o['reachable_by_class_methods']}/{o['n']}, "
            f"some method at all {o['reachable_by_any_method']}/{o['n']}, against the {o['needed']} the overall "
            "target needs.")  # fmt: skip
    out_of_reach = [c["config"] for c in a["configurations"] if c["reachable_by_any_method"] < c["needed"]]
    if out_of_reach:
        text += (f" In {', '.join(out_of_reach)} fewer scenarios were solved by any method than the per-configuration "
                 "target needs.")  # fmt: skip
    return text


def target_section(a: dict[str, Any]) -> str:
    """Markdown of :func:`assess`: the targets, then the per-configuration floor, then why."""
    o, spec, method = a["overall"], a["spec"], a["method"]
    lines = [f"### Targets for {method} as deployed: met, or short by how much", "",
             "Short by: how many more successes would meet the target. Success with its Wilson 95 % interval.", "",
             "| target | measured | met | short by |", "|---|---|---|---|",
             f"| success ≥ {100 * spec['overall']:g} % over all main trials | {_pct(o)} | "
             f"{'yes' if o['met'] else 'no'} | {_short(o['met'], o['short'])} |"]  # fmt: skip
    floor = [c for c in a["configurations"] if not c["met"]]
    lines.append(f"| success ≥ {100 * spec['per_configuration']:g} % in each configuration | "
                 f"{len(a['configurations']) - len(floor)} of {len(a['configurations'])} configurations | "
                 f"{'no' if floor else 'yes'} | {_short(not floor, sum(c['short'] for c in floor))} |")  # fmt: skip
    for r in a["rivals"]:
        lines.append(f"| success higher than {r['rival']}, Fisher's exact p < {spec['alpha']:g} | {r['k']} vs "
                     f"{r['k_rival']} of {r['n']}, p = {r['fisher_p']:.3g} | {'yes' if r['met'] else 'no'} | "
                     f"{_short(r['met'], r['short'])} |")  # fmt: skip
    for metric, p in a["paths"].items():
        lines.append(f"| {metric} no worse than {spec['path_rival']} (bootstrap 95 % CI of the difference reaches "
                     f"0 or below) | {p['diff']:.3f} [{p['ci_low']:.3f}, {p['ci_high']:.3f}] | "
                     f"{'yes' if p['met'] else 'no'} | — |")  # fmt: skip
    lines += ["", f"Per configuration (≥ {100 * spec['per_configuration']:g} % of n trials is the 'needed' column):",
              "",
              "| configuration | success [Wilson 95 %] | needed | short by | failures by cause | "
              "solved by a class method / by any method |", "|---|---|---|---|---|---|"]  # fmt: skip
    for c in a["configurations"]:
        lines.append(f"| {c['config']} | {_pct(c)} | {c['needed']} | {_short(c['met'], c['short'])} | {_causes(c)} | "
                     f"{c['reachable_by_class_methods']} / {c['reachable_by_any_method']} of {c['n']} |")  # fmt: skip
    return "\n".join(lines) + "\n\n" + why(a) + "\n"


def main(argv: list[str] | None = None) -> int:

    p = argparse.ArgumentParser(prog="python -m evaluation.report.targets", description=__doc__.splitlines()[0])
    p.add_argument("trials", type=Path, help="an evaluation's trials.csv (e.g. build/paper/trials.csv)")
    p.add_argument("--method", default="pqlf", help="the method to assess (default pqlf)")
    args = p.parse_args(argv)
    try:
        assessment = assess(read_results_csv(args.trials), CLASS_METHODS, TargetSpec(method=args.method))
    except (OSError, ValueError) as error:
        raise SystemExit(f"python -m evaluation.report.targets: {error}") from error
    print(target_section(assessment), end="")
    return 0 if assessment["all_met"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
