"""The robot end of the wire: the plant's sensors go out as frames, the commands that come back drive it.

Per tick (:meth:`RobotSide.actuate` then :meth:`RobotSide.sense`):

1. the commands received since the last tick; the latest one drives the plant for one
   period. Steering and speed are taken at the actuator's resolution (0.01°, 1 mm/s),
   the same on every link. Without a command for ``watchdog_ticks`` ticks the motor
   watchdog stops the wheels (a robot does not drive on with a dead controller);
2. the sensors are sampled and sent: three sonars (a plant dropout is sent as the
   sensor's own "no measurement", 0xFFFF), the position fix (1 mm) and the heading
   (1e-4 rad) — quantised at the source to the coarsest wire, so every link carries
   the same numbers.

The controller is never called: it only ever sees the frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

from controller.messages import RANGE_MAX_CM as NO_MEASUREMENT_CM
from controller.messages import HeadingReading, PositionFix, Reading, Sonar, SonarReading, SteeringCommand
from hil.wire.ends import LinkPair
from hil.wire.faults import FaultyLink
from sim_stub.plant import TICK_S, Plant

DEFAULT_WATCHDOG_TICKS: Final = 3


def plant_readings(plant: Plant) -> list[Reading]:
    """One sample of every sensor of ``plant``, as boundary readings."""
    readings: list[Reading] = [
        SonarReading(sonar, NO_MEASUREMENT_CM if value is None else int(value))
        for sonar, value in zip(Sonar, plant.read_sonars(), strict=True)
    ]
    north, east = plant.read_position()
    readings.append(PositionFix(round(north, 3), round(east, 3)))
    readings.append(HeadingReading(round(plant.read_heading(), 4)))
    return readings


@dataclass
class RobotSide:
    """A plant and the robot end of a link (with its fault injector)."""

    plant: Plant
    link: FaultyLink
    pair: LinkPair | None = None
    """For the pty waits in lockstep; None in real time."""
    watchdog_ticks: int = DEFAULT_WATCHDOG_TICKS
    dt_s: float = TICK_S
    tick: int = 0
    commands_received: int = 0
    watchdog_stops: int = 0
    silent_ticks: int = 0
    last_command: SteeringCommand | None = None
    modes: list[int] = field(default_factory=list)
    """The mode of the command that drove each plant step (-1: none / watchdog)."""

    def __post_init__(self) -> None:
        if self.pair is not None:  # foreign faults talk from another node of the same wire
            self.link.set_foreign(self.pair.open_foreign)

    def sense(self) -> None:
        """Sample and send this tick's sensors (faults applied on the way)."""
        self.link.begin_tick(self.tick)
        self.link.send_readings(plant_readings(self.plant))
        if self.pair is not None and not self.link.injector.disconnected:
            self.pair.wait_sensors(self.link.tick_bytes, self.link.tick_frames)

    def actuate(self, expect_command: bool = True) -> None:
        """Take the commands that arrived and drive the plant one period; then the next tick begins."""
        if self.pair is not None and expect_command and not self.link.injector.disconnected:
            self.pair.wait_commands()
        commands = self.link.poll_commands()
        self.commands_received += len(commands)
        if commands:
            command = self.last_command = commands[-1]
            self.silent_ticks = 0
            self.modes.append(int(command.mode))
            steering, speed = round(command.steering_deg, 2), round(command.speed_mps, 3)
            self.plant.step(self.dt_s, steering, speed)
        else:
            self.silent_ticks += 1
            self.modes.append(-1)
            if self.silent_ticks == self.watchdog_ticks:
                self.watchdog_stops += 1
            if self.silent_ticks >= self.watchdog_ticks:
                self.plant.step(self.dt_s, 0.0, 0.0)
            else:
                self.plant.step(self.dt_s)
        self.tick += 1
