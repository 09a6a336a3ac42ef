"""``python -m evaluation.compare A/trials.csv B/trials.csv``: do two evaluations give the same trials?

Every trial of either file is matched by (method, configuration, seed, variant); a trial is the same when
every outcome field is: success, goal, collisions, ticks, distances, grid steps, the decision counts. The
decision *time* (``mean_decide_s``) is the machine's, not the trial's, and is left out. Exit status 0 when
the two runs are the same trial for trial, 1 otherwise (the first differences are printed), 2 on bad input.
A change that claims to change no behaviour (a restructuring, a faster simulator) is checked with it.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import astuple, fields, replace
from pathlib import Path

from controller.cli_args import HelpFormatter
from evaluation.trials import TrialResult, read_results_csv

Key = tuple[str, str, int, str]


def _key(result: TrialResult) -> Key:
    return result.method, result.config, result.seed, result.variant


def _outcome(result: TrialResult) -> TrialResult:
    return replace(result, mean_decide_s=0.0)


def differences(a: Sequence[TrialResult], b: Sequence[TrialResult]) -> list[str]:
    """One line per trial that is missing from one side or whose outcome differs, in a stable order."""
    left, right = {_key(r): _outcome(r) for r in a}, {_key(r): _outcome(r) for r in b}
    lines = [f"{key}: only in the first" for key in sorted(left.keys() - right.keys())]
    lines += [f"{key}: only in the second" for key in sorted(right.keys() - left.keys())]
    names = [f.name for f in fields(TrialResult)]
    for key in sorted(left.keys() & right.keys()):
        if left[key] != right[key]:
            changed = [f"{n} {x!r} -> {y!r}" for n, x, y in zip(names, astuple(left[key]), astuple(right[key]),
                                                                   strict=True) if x != y]  # fmt: skip
            lines.append(f"{key}: {', '.join(changed)}")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m evaluation.compare", description=(__doc__ or "").split("\n\n")[0],
                                     formatter_class=HelpFormatter)  # fmt: skip
    parser.add_argument("first", type=Path, help="trials.csv of one run (e.g. before a change)")
    parser.add_argument("second", type=Path, help="trials.csv of the other run")
    parser.add_argument("--show", type=int, default=20, help="differences to print (default 20)")
    args = parser.parse_args(argv)
    try:
        a, b = read_results_csv(args.first), read_results_csv(args.second)
    except (OSError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    found = differences(a, b)
    for line in found[: args.show]:
        print(line)
    verdict = "the same" if not found else f"{len(found)} trials differ"
    print(f"{len(a)} and {len(b)} trials: {verdict} (outcome, ticks, distance; decision time ignored)")
    return 1 if found else 0


if __name__ == "__main__":
    raise SystemExit(main())
