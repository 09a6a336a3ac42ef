"""Fig. 12 is never empty axes: every method is named, one without a successful trial reads "n/a", and a panel
where no method succeeded says so; the bar figures label both axes."""

from __future__ import annotations

import math

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from evaluation.report import plots as figures


def panel(values):
    fig = Figure()
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    figures.unseen_panel(ax, values, "detour (%)")
    return ax, [t.get_text() for t in ax.texts]


def test_a_panel_without_any_successful_trial_says_so():
    ax, texts = panel({"local": math.nan, "table": math.nan, "pqlf": math.nan})
    assert [t.get_text() for t in ax.get_xticklabels()] == ["local", "table", "pqlf"]
    assert texts.count("n/a") == 3 and any("no method reached the goal" in t for t in texts)
    assert ax.get_xlabel() == "method" and ax.get_ylabel() == "detour (%)"
    assert ax.get_legend() is not None


def test_a_panel_with_some_values_marks_only_the_missing_ones():
    ax, texts = panel({"local": 4.0, "table": math.nan, "pqlf": 2.0})
    assert texts == ["n/a"] and len(ax.patches) == 2
    assert [t.get_text() for t in ax.get_xticklabels()] == ["local", "table", "pqlf"]
