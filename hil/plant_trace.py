"""The plant's side of an MCAP trace: what the world really did, beside what the controller saw.

A lockstep trial whose trace is MCAP (``--trace-format mcap``) adds to the controller's channels
(``controller.trace_mcap``):

* ``/plant/obstacles`` (``foxglove.SceneUpdate``): the walls and static boxes as cubes (entity ``map``, once at
  t = 0), the goal circle, and the moving obstacles as cylinders (entity ``movers``, every tick);
* ``/plant/pose`` (``foxglove.PoseInFrame``): the robot's true pose, every tick;
* ``/plant/path`` (``foxglove.SceneUpdate``): its true path so far, as the controller's path is written.

Log times are the simulated clock's, so the file stays byte-identical run to run.
"""

from __future__ import annotations

from typing import Any, Final

from controller.trace_mcap import (
    PATH_EVERY_TICKS,
    POSE_SCHEMA,
    SCENE_UPDATE_SCHEMA,
    McapTraceWriter,
    color,
    enu_pose,
    line_strip,
    pose_in_frame,
    scene_entity,
    scene_update,
)
from sim_stub.plant import DEFAULT_GOAL_RADIUS_M, Plant

OBSTACLES_TOPIC: Final = "/plant/obstacles"
POSE_TOPIC: Final = "/plant/pose"
PATH_TOPIC: Final = "/plant/path"
BOX_HEIGHT_M: Final = 0.3
MOVER_HEIGHT_M: Final = 0.4
_WALL, _BOX, _MOVER, _GOAL, _PATH = (
    color(0.45, 0.45, 0.45),
    color(0.85, 0.45, 0.1),
    color(0.85, 0.1, 0.1, 0.8),
    color(0.1, 0.8, 0.2, 0.4),
    color(0.2, 0.8, 0.2),
)


def _cube(lo: Any, hi: Any, rgba: dict[str, float]) -> dict[str, Any]:
    (n0, e0), (n1, e1) = lo, hi
    pose = enu_pose((n0 + n1) / 2, (e0 + e1) / 2, 0.0, BOX_HEIGHT_M / 2)
    return {"pose": pose, "size": {"x": e1 - e0, "y": n1 - n0, "z": BOX_HEIGHT_M}, "color": rgba}


def _cylinder(north: float, east: float, radius: float, height: float, rgba: dict[str, float]) -> dict[str, Any]:
    return {
        "pose": enu_pose(north, east, 0.0, height / 2),
        "size": {"x": 2 * radius, "y": 2 * radius, "z": height},
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": rgba,
    }


class PlantTrace:
    """Writes the plant's channels into the MCAP trace of ``plant``'s trial (call :meth:`record` after each
    sample of the sensors, with the simulated clock's time)."""

    def __init__(self, writer: McapTraceWriter, plant: Plant) -> None:
        self._writer, self._plant = writer, plant
        writer.add_channel(OBSTACLES_TOPIC, SCENE_UPDATE_SCHEMA)
        writer.add_channel(POSE_TOPIC, POSE_SCHEMA)
        writer.add_channel(PATH_TOPIC, SCENE_UPDATE_SCHEMA)
        self._samples = 0
        writer.write(OBSTACLES_TOPIC, 0, scene_update([self._map(0)]))

    def _map(self, t_ns: int) -> dict[str, Any]:
        scenario = self._plant.scenario
        boxes = scenario.boxes
        cubes = [
            _cube(lo, hi, _WALL if i < scenario.n_walls else _BOX)
            for i, (lo, hi) in enumerate(zip(boxes.lo.tolist(), boxes.hi.tolist(), strict=True))
        ]
        goal_n, goal_e = (float(v) for v in scenario.goal)
        goal = _cylinder(goal_n, goal_e, DEFAULT_GOAL_RADIUS_M, 0.02, _GOAL)
        return scene_entity(t_ns, "map", cubes=cubes, cylinders=[goal])

    def record(self, t_ns: int) -> None:
        """The plant as it is now: its pose, its moving obstacles, and every :data:`PATH_EVERY_TICKS` samples its
        path."""
        plant, writer = self._plant, self._writer
        state = plant.state
        writer.write(POSE_TOPIC, t_ns, pose_in_frame(t_ns, state.north, state.east, state.heading))
        movers = plant.movers
        cylinders = [
            _cylinder(n, e, r, MOVER_HEIGHT_M, _MOVER)
            for (n, e), r in zip(movers.positions.tolist(), movers.radii.tolist(), strict=True)
        ]
        writer.write(OBSTACLES_TOPIC, t_ns, scene_update([scene_entity(t_ns, "movers", cylinders=cylinders)]))
        if self._samples % PATH_EVERY_TICKS == 0:
            self.write_path(t_ns)
        self._samples += 1

    def write_path(self, t_ns: int) -> None:
        """The plant's path up to now (the trial's end writes the last one)."""
        path = [(float(n), float(e)) for n, e in self._plant.trajectory[:, 1:3].tolist()]
        line = line_strip(path, _PATH, up_m=0.01)
        self._writer.write(PATH_TOPIC, t_ns, scene_update([scene_entity(t_ns, "plant-path", lines=[line])]))
