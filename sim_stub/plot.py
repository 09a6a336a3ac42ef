"""Draw a scenario, its guidance path and a run's trajectory to a PNG (matplotlib, Agg).

East is drawn to the right and north up, so the picture looks like a plan of
the room. No pyplot state is touched (a bare ``Figure`` with an Agg canvas),
so it is safe in worker processes and threads.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Rectangle

from sim_stub.geometry import FloatArray
from sim_stub.maps import Scenario

WALL_COLOUR = "0.25"
BOX_COLOUR = "tab:brown"
MOVER_COLOUR = "tab:orange"


def plot_scenario(
    scenario: Scenario,
    out_png: str | Path,
    *,
    trajectory: FloatArray | None = None,
    mover_trajectory: FloatArray | None = None,
    mover_positions: FloatArray | None = None,
    title: str | None = None,
    show_guidance: bool = True,
) -> Path:
    """Write the map (walls, boxes, movers), guidance path and trajectory to ``out_png``; returns its path.

    ``trajectory`` is :attr:`Plant.trajectory` (or any array whose columns 1, 2
    are north, east); ``mover_trajectory`` is :attr:`Plant.mover_trajectory`;
    ``mover_positions`` (k, 2) marks where the movers are (default: their starts).
    """
    fig = scenario_figure(scenario, trajectory, mover_trajectory, mover_positions, title, show_guidance)
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    return out


def scenario_figure(scenario: Scenario, trajectory: FloatArray | None = None,
                    mover_trajectory: FloatArray | None = None, mover_positions: FloatArray | None = None,
                    title: str | None = None, show_guidance: bool = True) -> Figure:  # fmt: skip
    """The figure :func:`plot_scenario` writes, with its legend below the map."""
    fig = Figure(figsize=(6.4, 6.4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    _draw_boxes(ax, scenario)
    _draw_movers(ax, scenario, mover_trajectory, mover_positions)
    if show_guidance:
        g = scenario.guidance_points()
        ax.plot(g[:, 1], g[:, 0], color="tab:green", lw=1.0, ls="--", label="A* guidance")
    if trajectory is not None and len(trajectory):
        ax.plot(trajectory[:, 2], trajectory[:, 1], color="tab:blue", lw=1.5, label="robot path")
    ax.plot(*scenario.start[::-1], "o", color="tab:blue", ms=8, label="start")
    ax.plot(*scenario.goal[::-1], "*", color="tab:red", ms=14, label="goal")
    t = scenario.config.wall_thickness_m
    ax.set_xlim(-t, scenario.room_m[1] + t)
    ax.set_ylim(-t, scenario.room_m[0] + t)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title or scenario.name)
    _legend(ax, scenario, mover_trajectory is not None and len(mover_trajectory) > 0)
    return fig


def _legend(ax: Axes, scenario: Scenario, mover_paths: bool) -> None:
    """Below the map, never over it (start and goal may be in any corner); names every kind of thing drawn."""
    handles, _ = ax.get_legend_handles_labels()
    handles += [Patch(color=WALL_COLOUR, label="wall"), Patch(color=BOX_COLOUR, label="static obstacle")]
    if len(scenario.mover_starts):
        label = "moving obstacle (last position)" if mover_paths else "moving obstacle"
        handles.append(Line2D([], [], ls="", marker="o", ms=8, color=MOVER_COLOUR, alpha=0.8, label=label))
    if mover_paths:
        handles.append(Line2D([], [], color=MOVER_COLOUR, lw=0.6, alpha=0.6, label="moving obstacle path"))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3, fontsize="small",
              frameon=False)  # fmt: skip


def _draw_boxes(ax: Axes, scenario: Scenario) -> None:
    for k, (lo, hi) in enumerate(zip(scenario.boxes.lo, scenario.boxes.hi, strict=True)):
        colour = WALL_COLOUR if k < scenario.n_walls else BOX_COLOUR
        patch = Rectangle((lo[1], lo[0]), hi[1] - lo[1], hi[0] - lo[0], color=colour)
        ax.add_patch(patch)


def _draw_movers(ax: Axes, scenario: Scenario, trajectory: FloatArray | None, positions: FloatArray | None) -> None:
    r = scenario.config.mover_radius_m
    if trajectory is not None and len(trajectory):
        for k in range(trajectory.shape[1]):
            ax.plot(trajectory[:, k, 1], trajectory[:, k, 0], color=MOVER_COLOUR, lw=0.6, alpha=0.6)
    where = scenario.mover_starts if positions is None else np.asarray(positions)
    for centre in where:
        ax.add_patch(Circle((centre[1], centre[0]), r, color=MOVER_COLOUR, alpha=0.8))
