"""The paper's figures as PNGs (matplotlib, Agg, no pyplot state): Figs. 5, 7, 8 from training, 9–13 from trials.

- Fig. 5 / Fig. 8: PQLF's reward and mean max-Q per training episode (``training.rl_common.plot_curve``);
- Fig. 7: the perceptron's accuracy per epoch (``training.report.plot_accuracy``);
- Figs. 9, 10, 11: moving cost, detour %, time per step — grouped bars per configuration and method;
- Fig. 12: moving cost and detour % on the unseen configuration;
- Fig. 13: success rate per map type, ours beside the paper's Table 5.

PNG metadata carries no software version or date, so equal inputs give equal files.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from controller.files import write_bytes_atomic


def _new(width: float = 9.0, height: float = 4.2, cols: int = 1) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(1, cols, k + 1) for k in range(cols)]


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata={"Software": None})
    write_bytes_atomic(path, buffer.getvalue())
    return path


def _bars(ax: Axes, table: Mapping[str, Mapping[str, float]], methods: Sequence[str], ylabel: str,
          log: bool = False) -> None:  # fmt: skip
    groups = list(table)
    width = 0.8 / max(len(methods), 1)
    x = np.arange(len(groups))
    for k, m in enumerate(methods):
        values = [table[g].get(m, np.nan) for g in groups]
        ax.bar(x + (k - (len(methods) - 1) / 2) * width, values, width, label=m)
    ax.set_xticks(x, groups, rotation=30, ha="right")
    ax.set_ylabel(ylabel)
    if log:
        ax.set_yscale("log")
    ax.grid(True, axis="y", alpha=0.3)


NO_BAR_NOTE = "no bar: no trial to average there (path metrics average the successful trials only)"


def grouped_bars(table: Mapping[str, Mapping[str, float]], methods: Sequence[str], path: Path, title: str,
                 ylabel: str, log: bool = False) -> Path:  # fmt: skip
    """One group of bars per configuration (Figs. 9–11)."""
    fig, (ax,) = _new()
    _bars(ax, table, methods, ylabel, log)
    missing = any(not np.isfinite(row.get(m, np.nan)) for row in table.values() for m in methods)
    ax.set_xlabel("configuration (map type, obstacle elements)" + (f"\n{NO_BAR_NOTE}" if missing else ""))
    ax.set_title(title)
    ax.legend(loc="best", fontsize="small", ncol=4, title="method", title_fontsize="small")
    return _save(fig, path)


def unseen_bars(moving_cost: Mapping[str, float], detour: Mapping[str, float], path: Path, title: str) -> Path:
    """Fig. 12: moving cost and detour per method on the unseen configuration, side by side.

    A method without a successful trial there has no path metric: it gets an "n/a" in place of its bar, and a
    panel where no method succeeded says so instead of showing empty axes."""
    fig, (left, right) = _new(cols=2)
    for ax, values, label in (
        (left, moving_cost, "moving cost (travelled / Manhattan)"),
        (right, detour, "detour (%)"),
    ):
        unseen_panel(ax, values, label)
    fig.suptitle(title)
    return _save(fig, path)


def unseen_panel(ax: Axes, values: Mapping[str, float], ylabel: str) -> None:
    """One of Fig. 12's panels: a bar per method, "n/a" where a method has no value, a note when none has."""
    names = list(values)
    heights = np.array([values[n] for n in names], dtype=float)
    finite = np.isfinite(heights)
    x = np.arange(len(names))
    ax.bar(x[finite], heights[finite], color="tab:blue")
    for k in np.flatnonzero(~finite):
        ax.text(x[k], 0, "n/a", ha="center", va="bottom", fontsize="small", color="0.35")
    if not finite.any():
        ax.set_ylim(0, 1)
        ax.text(0.5, 0.5, "no method reached the goal here:\nno path to measure", transform=ax.transAxes,
                ha="center", va="center", color="0.35")  # fmt: skip
    ax.set_xticks(x, names, rotation=30, ha="right")
    ax.set_xlabel("method")
    ax.set_ylabel(ylabel)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(handles=[Patch(color="tab:blue", label="mean over successful trials"),
                       Patch(color="white", label="n/a: no successful trial")], loc="upper left",
              fontsize="small")  # fmt: skip


def success_by_map(ours: Mapping[str, Mapping[str, float]], paper: Mapping[str, Mapping[str, float]],
                   path: Path) -> Path:  # fmt: skip
    """Fig. 13: success % per map type, our methods and the paper's (Table 5) side by side."""
    fig, (left, right) = _new(width=11.0, cols=2)
    _bars(left, ours, list(next(iter(ours.values()))), "success %")
    left.set_title("this evaluation")
    left.legend(loc="lower left", fontsize="small", ncol=2)
    _bars(right, paper, list(next(iter(paper.values()))), "success %")
    right.set_title("paper, Table 5")
    right.legend(loc="lower left", fontsize="small")
    left.set_xlabel("map type (50, 100 and 150 obstacle elements pooled)")
    right.set_xlabel("map type")
    for ax in (left, right):
        ax.set_ylim(0, 105)
    return _save(fig, path)


def curves_mean_sd(curves: Mapping[str, np.ndarray], path: Path, title: str, ylabel: str) -> Path:
    """Fig. 5: per label, the mean curve over training seeds (rows) with a ± SD band."""
    fig, (ax,) = _new()
    for label, values in curves.items():
        x = np.arange(1, values.shape[1] + 1)
        mean, sd = values.mean(axis=0), values.std(axis=0, ddof=1) if len(values) > 1 else np.zeros(values.shape[1])
        ax.plot(x, mean, label=f"{label} (n = {len(values)} seeds)")
        ax.fill_between(x, mean - sd, mean + sd, alpha=0.25)
    ax.set_xlabel("Regular100 training episode")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # episodes are whole: no 0.5 ticks on a short run
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return _save(fig, path)
