"""The evaluation's figures: Fig. 5 from the Regular100 training runs, Figs. 7–8 copied from training, 9–13
from the trials (plotting itself is :mod:`evaluation.report.plots`)."""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path

from evaluation.report import plots, tables
from evaluation.report.published import TABLE5_SUCCESS_PCT
from evaluation.report.tables import METHODS, metric_table
from evaluation.training_jobs import regular100_curves
from evaluation.trials import TrialResult


def fig5_curves(models: Path, path: Path, seeds: int = 100) -> None:
    """Fig. 5: reward per Regular100 training episode, mean ± SD over the training seeds that were trained."""
    labels = {"ql": "ql", "pqlf": "pqlf's TD learner (not shipped)", "pqlf-paper": "pqlf-paper"}
    curves = {labels[a]: c for a in labels if (c := regular100_curves(models, seeds, a)).size}
    if curves:
        plots.curves_mean_sd(curves, path, "Fig. 5 — training reward on Regular100 (mean ± SD over seeds)",
                               "episode reward")  # fmt: skip


def write_figures(results: Sequence[TrialResult], models: Path, out: Path, unseen_config: tuple[str, int]) -> list[str]:
    """Figs. 5, 7, 8 (copied from training) and 9–13 (from the trials; Fig. 12 on ``unseen_config``) into ``out``;
    returns the file names."""
    out.mkdir(parents=True, exist_ok=True)
    fig5_curves(models, out / "fig5_reward.png")
    for src, name in ((models / "perceptron" / "accuracy.png", "fig7_accuracy.png"),
                      (models / "pqlf" / "max_q.png", "fig8_max_q.png")):  # fmt: skip
        if src.is_file():
            shutil.copyfile(src, out / name)
    methods = [m for m in METHODS if tables.select(results, m)]
    plots.grouped_bars(metric_table(results, "moving_cost", methods=methods), methods, out / "fig9_moving_cost.png",
                         "Fig. 9 — moving cost (travelled / Manhattan)", "moving cost")  # fmt: skip
    plots.grouped_bars(metric_table(results, "detour_pct", methods=methods), methods, out / "fig10_detour.png",
                         "Fig. 10 — detour %", "detour %")  # fmt: skip
    plots.grouped_bars(metric_table(results, "mean_decide_s", methods=methods), methods, out / "fig11_time.png",
                         "Fig. 11 — computation time per step (s)", "seconds", log=True)  # fmt: skip
    unseen = f"{unseen_config[0]}{unseen_config[1]}"
    cost = {m: tables.metric_value(tables.select(results, m, [unseen]), "moving_cost") for m in methods}
    detour = {m: tables.metric_value(tables.select(results, m, [unseen]), "detour_pct") for m in methods}
    plots.unseen_bars(cost, detour, out / "fig12_unseen.png", f"Fig. 12 — unseen environment ({unseen})")
    by_map = {kind: {m: tables.metric_value(tables.select(results, m, [f"{kind}{n}" for n in (50, 100, 150)]),
                                            "success")
                     for m in methods} for kind in ("regular", "random", "free")}  # fmt: skip
    plots.success_by_map(by_map, TABLE5_SUCCESS_PCT, out / "fig13_success.png")
    return sorted(p.name for p in out.glob("*.png"))
