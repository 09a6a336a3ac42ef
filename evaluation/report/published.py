"""The paper's published numbers (Sensors 2025, 25(20), 6384, Tables 2–6, 11, 12), as printed.

Rows are configurations ``"regular50"`` … ``"free150"``; columns the paper's
methods. ``None`` = the paper gives no value (Table 4 has no Naïve column).
"""

from __future__ import annotations

from typing import Final

CONFIGS: Final = tuple(f"{m}{n}" for m in ("regular", "random", "free") for n in (50, 100, 150))

_T2 = """1.58 1.31 1.38 1.18 1.11
1.57 1.23 1.42 1.12 1.07
1.50 1.19 1.36 1.09 1.01
1.35 1.28 1.36 1.21 1.16
1.43 1.26 1.34 1.15 1.15
1.37 1.17 1.40 1.11 1.05
1.27 1.24 1.31 1.14 1.06
1.31 1.21 1.34 1.11 1.08
1.27 1.14 1.32 1.07 1.07"""
_T3 = """36.7 23.7 31.5 15.2 20.7
36.3 18.7 39.5 10.7 16.7
33.3 16.0 35.0 8.2 15.755
25.1 21.1 30.1 16.7 20.3
30.0 20.5 32.3 13.0 13.5
27.0 14.5 39.4 9.1 15.5
21.2 19.4 28.9 12.3 19.2
23.6 17.3 33.6 9.1 15.4
21.2 12.3 31.5 6.5 11.7"""
_T4 = """0.004 0.003 0.011 0.002
0.005 0.004 0.012 0.003
0.007 0.004 0.015 0.003
0.005 0.004 0.013 0.002
0.006 0.006 0.015 0.007
0.10 0.006 0.018 0.005
0.008 0.007 0.018 0.005
0.15 0.011 0.022 0.01
0.17 0.013 0.028 0.013"""

PAPER_METHODS: Final = ("local", "global", "naive", "g2rl", "pqlf")


def _parse(text: str, columns: tuple[str, ...]) -> dict[str, dict[str, float | None]]:
    rows = [[float(v) for v in line.split()] for line in text.splitlines()]
    return {cfg: dict(zip(columns, row, strict=True)) for cfg, row in zip(CONFIGS, rows, strict=True)}


TABLE2_MOVING_COST: Final = _parse(_T2, PAPER_METHODS)
TABLE3_DETOUR_PCT: Final = _parse(_T3, PAPER_METHODS)
TABLE4_TIME_S: Final = {
    cfg: {"local": r["local"], "global": r["global"], "naive": None, "g2rl": r["g2rl"], "pqlf": r["pqlf"]}
    for cfg, r in _parse(_T4, ("local", "global", "g2rl", "pqlf")).items()
}
TABLE5_SUCCESS_PCT: Final = {  # per map type (the paper does not split by obstacle count)
    "regular": {"global": 95.7, "discrete_orca": 88.7, "primal": 92.3, "pqlf": 99.8},
    "random": {"global": 98.2, "discrete_orca": 55.0, "primal": 80.6, "pqlf": 99.5},
    "free": {"global": 98.8, "discrete_orca": 99.5, "primal": 75.7, "pqlf": 99.6},
}
TABLE6_SUCCESS_STATS: Final = {  # (mean %, SD, CI low, CI high)
    ("regular100", "g2rl"): (98.2, 1.8, 96.3, 99.5),
    ("regular100", "pqlf"): (99.8, 0.7, 99.1, 100.0),
    ("random150", "g2rl"): (90.9, 2.3, 88.4, 93.2),
    ("random150", "pqlf"): (99.5, 0.9, 98.7, 100.0),
    ("free150", "g2rl"): (93.5, 1.9, 91.6, 95.4),
    ("free150", "pqlf"): (99.6, 1.0, 98.8, 100.0),
}
TABLE11_ABLATION: Final = {  # moving cost, detour %, success %, time s (Regular/Random/Free 100)
    "ql": (1.32, 24.6, 91.2, 0.007),
    "mlp": (1.25, 21.7, 94.3, 0.006),
    "pqlf": (1.08, 15.5, 99.5, 0.003),
}
TABLE12_SENSITIVITY: Final = {  # success % on Regular100
    "alpha": {0.001: 96.7, 0.01: 99.5, 0.1: 98.2},
    "gamma": {0.7: 95.6, 0.9: 99.5, 0.99: 99.0},
    "epsilon": {0.1: 94.8, 0.01: 99.5, 0.001: 97.4},
}
