"""The map's legend names every kind of thing drawn and sits below the map, so it never hides the start or goal."""

from __future__ import annotations

from sim_stub import Plant, PlantConfig, Scenario
from sim_stub.maps import MapType
from sim_stub.plot import scenario_figure


def legend_of(fig):
    fig.canvas.draw()
    (ax,) = fig.axes
    legend = ax.get_legend()
    return ax, legend, [t.get_text() for t in legend.get_texts()]


def test_legend_names_static_and_moving_obstacles_and_the_paths():
    plant = Plant(Scenario.generate(MapType.RANDOM, 100, 0), PlantConfig(log_movers=True))
    for _ in range(30):
        plant.step(0.1, 0.0, 0.2)
    fig = scenario_figure(plant.scenario, plant.trajectory, plant.mover_trajectory, plant.mover_trajectory[-1])
    _, _, names = legend_of(fig)
    for name in ("wall", "static obstacle", "moving obstacle (last position)", "moving obstacle path",
                 "robot path", "A* guidance", "start", "goal"):  # fmt: skip
        assert name in names, names


def test_legend_covers_no_corner_of_the_map():
    for seed in range(4):  # starts and goals in different corners
        ax, legend, names = legend_of(scenario_figure(Scenario.generate(MapType.FREE, 50, seed)))
        assert "moving obstacle" in names and "static obstacle" in names
        renderer = ax.figure.canvas.get_renderer()
        assert not legend.get_window_extent(renderer).overlaps(ax.get_window_extent(renderer))
