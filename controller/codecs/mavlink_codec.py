"""MAVLink messages (pymavlink, MAVLink 2, ``common`` dialect) to and from the boundary types.

Pure code: decoders take pymavlink message objects (from a connection or from
``MAVLink.parse_buffer``), encoders return message objects; a connection packs them.

In (robot → controller), from the configured peer system id only: ``DISTANCE_SENSOR`` per sonar
(by ``orientation``), ``LOCAL_POSITION_NED`` or ``GLOBAL_POSITION_INT`` about an origin,
``ATTITUDE`` (the heading) and ``HEARTBEAT``; :class:`MavlinkSensorDecoder` says how each is read.
Out (controller → robot): ``SET_POSITION_TARGET_LOCAL_NED`` carrying the steering angle as ``yaw``
and the speed as ``vx``, and ``HEARTBEAT`` both ways (set out under "encoding" below). The rejection
reasons of both directions are listed at :class:`_PeerFilter`.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any, Final, Literal

from pymavlink.dialects.v20 import common as mavlink2

from controller.codecs.common import CounterCheck, SensorBatch, check_range_cm, wrap_pi
from controller.errors import FrameError
from controller.messages import (
    RANGE_MAX_CM,
    SONAR_MAX_CM,
    HeadingReading,
    Mode,
    PositionFix,
    Reading,
    Sonar,
    SonarReading,
    SteeringCommand,
)

Message = Any
"""A pymavlink message object (``MAVLink_message`` of the v2 ``common`` dialect)."""
PositionSource = Literal["local", "global"]

ORIENTATION_OF: Final = {
    Sonar.FRONT: mavlink2.MAV_SENSOR_ROTATION_NONE,
    Sonar.RIGHT: mavlink2.MAV_SENSOR_ROTATION_YAW_90,
    Sonar.LEFT: mavlink2.MAV_SENSOR_ROTATION_YAW_270,
}
SONAR_OF: Final = {orientation: sonar for sonar, orientation in ORIENTATION_OF.items()}

TYPE_MASK_VELOCITY_YAW: Final = (
    mavlink2.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
"""0x9C7: velocity and yaw are set; position, acceleration and yaw rate are ignored."""
_NEEDED_FIELDS: Final = mavlink2.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE

LATLON_TO_M: Final = 0.011131884502145034
"""Metres per 1e-7 degree of latitude (ArduPilot's LOCATION_SCALING_FACTOR)."""
DEFAULT_PERIOD_MS: Final = 100
DISTANCE_MIN_CM: Final = 0
DISTANCE_MAX_CM: Final = SONAR_MAX_CM
"""``min_distance`` / ``max_distance`` the robot side declares (an XL-MaxSonar's span)."""

CONTROLLER_HEARTBEAT_TYPE: Final = mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
ROBOT_HEARTBEAT_TYPE: Final = mavlink2.MAV_TYPE_GROUND_ROVER


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """The local frame's origin for ``GLOBAL_POSITION_INT``, in degrees."""

    lat_deg: float
    lon_deg: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and abs(self.lat_deg) < 90):
            raise ValueError(f"origin latitude must be within ±90°, got {self.lat_deg}")
        if not (math.isfinite(self.lon_deg) and abs(self.lon_deg) <= 180):
            raise ValueError(f"origin longitude must be within ±180°, got {self.lon_deg}")

    def to_local(self, lat_e7: int, lon_e7: int) -> PositionFix:
        """North-East metres of a ``GLOBAL_POSITION_INT`` position."""
        d_lon = (lon_e7 - round(self.lon_deg * 1e7) + 1_800_000_000) % 3_600_000_000 - 1_800_000_000
        north = (lat_e7 - round(self.lat_deg * 1e7)) * LATLON_TO_M
        east = d_lon * LATLON_TO_M * math.cos(math.radians(self.lat_deg))
        return PositionFix(north, east)

    def to_global(self, fix: PositionFix) -> tuple[int, int]:
        """(lat, lon) in 1e-7° of a local fix; raises ``ValueError`` when not finite or off the globe."""
        if not (math.isfinite(fix.north_m) and math.isfinite(fix.east_m)):
            raise ValueError(f"position must be finite, got {fix!r}")
        lat = round(self.lat_deg * 1e7 + fix.north_m / LATLON_TO_M)
        lon = round(self.lon_deg * 1e7 + fix.east_m / (LATLON_TO_M * math.cos(math.radians(self.lat_deg))))
        lon = (lon + 1_800_000_000) % 3_600_000_000 - 1_800_000_000
        if abs(lat) > 900_000_000:
            raise ValueError(f"{fix!r} is off the globe from {self!r}")
        return lat, lon


def _finite(msg: Message, *fields: str) -> None:
    for name in fields:
        value = getattr(msg, name)
        if not math.isfinite(value):
            raise FrameError("non_finite", f"{msg.get_type()}.{name} = {value!r}")


def check_bad_data(msg: Message) -> None:
    """Raise the :class:`FrameError` of a pymavlink ``BAD_DATA`` message (nothing otherwise)."""
    if msg.get_type() != "BAD_DATA":
        return
    reason = str(getattr(msg, "reason", ""))
    lowered = reason.lower()
    for needle, key in (
        ("truncat", "truncated"),
        ("crc", "checksum"),
        ("prefix", "garbage"),
        ("length", "length"),
        ("unsigned", "unsigned"),
        ("reflected", "reflected"),
        ("replayed", "replay"),
        ("old timestamp", "old_timestamp"),
        ("signature", "signature"),
    ):
        if needle in lowered:
            raise FrameError(key, reason)
    raise FrameError("bad_data", reason)


class _PeerFilter:
    """What both decoders do first: BAD_DATA and foreign system ids are rejected.

    Rejection reasons (:class:`FrameError` ``reason``) of both decoders: ``"foreign_sysid"`` (from a
    system other than the peer: ignored and counted), ``"bad_msgid"`` (a message id the ``common``
    dialect does not have: a corrupted id, whose checksum cannot be checked without the id's CRC
    extra), ``"non_finite"`` (a NaN or infinite float field), ``"checksum"``, ``"garbage"``,
    ``"length"``, ``"truncated"`` (a frame cut off by the end of its datagram), ``"signature"``, and on a
    signed link ``"unsigned"``, ``"reflected"``, ``"replay"``, ``"old_timestamp"``
    (:mod:`controller.links.mavlink_signing`),
    ``"bad_data"`` (pymavlink's BAD_DATA, by its reason: :func:`check_bad_data`), ``"time_repeat"``,
    ``"time_backwards"``, ``"time_late"`` (a sensor message whose ``time_boot_ms`` equals the newest
    accepted one of its sensor and sender: a frozen node or a duplicate; is behind it: reordered or
    delayed; or, given the receiver's tick, is behind the schedule it implies: delayed;
    :class:`~controller.codecs.common.CounterCheck` with the period in ms per tick; a reboot, a
    backwards step then ten messages on schedule, is accepted and counted as the event ``"reboot"``),
    ``"range"`` (latitude or longitude out of range), ``"field"`` (inconsistent limits, the wrong
    frame or type mask in a command), ``"unexpected_type"``.
    """

    def __init__(self, peer_sysid: int | None, events: Counter[str] | None) -> None:
        self.peer_sysid = peer_sysid
        self.events: Counter[str] = events if events is not None else Counter()

    def _admit(self, msg: Message) -> str:
        """The message type of an admissible message; raises :class:`FrameError` otherwise."""
        check_bad_data(msg)
        if isinstance(msg, mavlink2.MAVLink_unknown):  # a corrupted id, or a dialect we do not speak
            raise FrameError("bad_msgid", f"{msg.get_type()}: not a message of the common dialect")
        if self.peer_sysid is not None and msg.get_srcSystem() != self.peer_sysid:
            raise FrameError("foreign_sysid", f"system {msg.get_srcSystem()}, peer is {self.peer_sysid}")
        kind = str(msg.get_type())
        if kind == "HEARTBEAT":
            self.events["heartbeat"] += 1
        return kind


class MavlinkSensorDecoder(_PeerFilter):
    """Controller side: sensor messages from the peer to readings.

    * ``DISTANCE_SENSOR``, one per sonar, by ``orientation`` (MAVLink spec):
      ``MAV_SENSOR_ROTATION_NONE`` = front, ``YAW_90`` = right, ``YAW_270`` = left; other
      orientations are someone else's rangefinder and are ignored (event
      ``"ignored_orientation"``). ``current_distance`` in cm; ``UINT16_MAX`` ("unknown") is
      passed on as the boundary's 0xFFFF "no measurement" (event ``"range_invalid"``); a
      reading above ``max_distance`` reads as ``max_distance`` (nothing seen within range;
      event ``"range_clamped"``); one below ``min_distance`` is passed on unchanged (closer
      than the sensor resolves is still close). ``min_distance > max_distance`` is rejected
      (``"field"``).
    * ``LOCAL_POSITION_NED``: ``x`` = north, ``y`` = east (m). Or, with
      ``position="global"``, ``GLOBAL_POSITION_INT`` converted to local North-East metres
      about a configured origin or, without one, the first fix (ArduPilot's flat-earth
      scaling: 0.011131884502145034 m per 1e-7°, east scaled by cos(origin latitude)).
      The other position message is ignored.
    * ``ATTITUDE``: ``yaw`` (NED: clockwise from north) is the heading, wrapped to (-π, π].
    * ``HEARTBEAT``: counted (event ``"heartbeat"``), carries no reading.
    """

    def __init__(
        self,
        peer_sysid: int | None = 1,
        position: PositionSource = "local",
        origin: GeoOrigin | None = None,
        events: Counter[str] | None = None,
        *,
        period_ms: int = DEFAULT_PERIOD_MS,
        clock: Callable[[], int] | None = None,
    ) -> None:
        """``clock`` gives the receiver's tick (the link's poll count), ``period_ms`` its length:
        with both, ``time_boot_ms`` dates a message, not only orders it."""
        super().__init__(peer_sysid, events)
        if position not in ("local", "global"):
            raise ValueError(f"position must be 'local' or 'global', got {position!r}")
        self.position: PositionSource = position
        self.origin = origin
        self._handlers: dict[str, Callable[[Message], list[Reading]]] = {
            "DISTANCE_SENSOR": self._distance,
            "ATTITUDE": self._attitude,
        }
        if position == "local":
            self._handlers["LOCAL_POSITION_NED"] = self._local
        else:
            self._handlers["GLOBAL_POSITION_INT"] = self._global
        if period_ms <= 0:
            raise ValueError(f"period_ms must be positive, got {period_ms}")
        self._time: CounterCheck[Hashable] = CounterCheck(
            1 << 32, "time", self.events, clock=clock, units_per_tick=period_ms, count_jumps=False
        )

    def decode(self, msg: Message) -> list[Reading]:
        """The readings of one message (often none); raises :class:`FrameError`."""
        kind = self._admit(msg)
        handler = self._handlers.get(kind)
        if handler is None:
            if kind == "SET_POSITION_TARGET_LOCAL_NED":
                raise FrameError("unexpected_type", "a command sent to the controller")
            if kind != "HEARTBEAT":
                self.events["ignored_message"] += 1
            return []
        readings = handler(msg)
        if readings:  # only a message that passed every check moves the reference
            self._check_fresh(kind if kind != "DISTANCE_SENSOR" else int(msg.orientation), msg)
        return readings

    def _check_fresh(self, source: Hashable, msg: Message) -> None:
        """Reject a sensor message that is not newer than the last accepted one of its sensor and sender.

        A frozen node (or a duplicate) repeats its last message verbatim, timestamp included; a
        reordered or delayed one is behind; a sensor that measured again has a new timestamp.
        """
        self._time.check((msg.get_srcSystem(), msg.get_srcComponent(), source), int(msg.time_boot_ms))

    def _distance(self, msg: Message) -> list[Reading]:
        sonar = SONAR_OF.get(msg.orientation)
        if sonar is None:
            self.events["ignored_orientation"] += 1
            return []
        low, high, value = int(msg.min_distance), int(msg.max_distance), int(msg.current_distance)
        if high and low > high:
            raise FrameError("field", f"min_distance {low} > max_distance {high}")
        if value == RANGE_MAX_CM:
            self.events["range_invalid"] += 1
        elif high and value > high:
            self.events["range_clamped"] += 1
            value = high
        return [SonarReading(sonar, value)]

    def _attitude(self, msg: Message) -> list[Reading]:
        _finite(msg, "roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed")
        return [HeadingReading(wrap_pi(float(msg.yaw)))]

    def _local(self, msg: Message) -> list[Reading]:
        _finite(msg, "x", "y", "z", "vx", "vy", "vz")
        return [PositionFix(float(msg.x), float(msg.y))]

    def _global(self, msg: Message) -> list[Reading]:
        lat, lon = int(msg.lat), int(msg.lon)
        if abs(lat) >= 900_000_000 or abs(lon) > 1_800_000_000:
            raise FrameError("range", f"lat {lat}, lon {lon} (1e-7°)")
        if self.origin is None:
            self.origin = GeoOrigin(lat / 1e7, lon / 1e7)
            self.events["origin_set"] += 1
        return [self.origin.to_local(lat, lon)]


class MavlinkCommandDecoder(_PeerFilter):
    """Robot side: ``SET_POSITION_TARGET_LOCAL_NED`` from the peer to :class:`SteeringCommand`."""

    def __init__(
        self,
        peer_sysid: int | None = 1,
        own_sysid: int | None = None,
        period_ms: int = DEFAULT_PERIOD_MS,
        events: Counter[str] | None = None,
    ) -> None:
        super().__init__(peer_sysid, events)
        if period_ms <= 0:
            raise ValueError(f"period_ms must be positive, got {period_ms}")
        self.own_sysid = own_sysid
        self.period_ms = period_ms
        self.controller_mode: int | None = None
        """``custom_mode`` of the controller's latest HEARTBEAT."""

    def decode(self, msg: Message) -> list[SteeringCommand]:
        """The command in one message (often none); raises :class:`FrameError`."""
        kind = self._admit(msg)
        if kind == "HEARTBEAT":
            self.controller_mode = int(msg.custom_mode)
            return []
        if kind != "SET_POSITION_TARGET_LOCAL_NED":
            self.events["ignored_message"] += 1
            return []
        if self.own_sysid is not None and msg.target_system not in (0, self.own_sysid):
            self.events["not_for_us"] += 1
            return []
        if msg.coordinate_frame != mavlink2.MAV_FRAME_BODY_OFFSET_NED or msg.type_mask & _NEEDED_FIELDS:
            raise FrameError("field", f"frame {msg.coordinate_frame}, type_mask 0x{msg.type_mask:x}")
        _finite(msg, "vx", "yaw")
        speed = round(float(msg.vx), 3)
        steering = round(math.degrees(wrap_pi(float(msg.yaw))), 2)
        mode = Mode.STOP if speed == 0 else Mode.GOAL
        return [SteeringCommand(int(msg.time_boot_ms) // self.period_ms, mode, 0, steering, speed)]


# --- encoding -----------------------------------------------------------------------------------
#
# Out (controller → robot): SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_BODY_OFFSET_NED with ``yaw`` =
# steering angle (rad, clockwise-positive), ``vx`` = forward speed (m/s; 0 on STOP), ``type_mask`` =
# 0x9C7 (use vx, vy, vz and yaw; ignore position, acceleration and yaw rate), ``time_boot_ms`` = tick ×
# period. The message has no room for the mode and class: the robot side decodes them as STOP/0 when
# ``vx`` is 0 and GOAL/0 otherwise. HEARTBEAT both ways (the controller's carries ``custom_mode`` =
# mode | class << 8).


def encode_command(
    command: SteeringCommand,
    target_system: int = 1,
    target_component: int = 1,
    period_ms: int = DEFAULT_PERIOD_MS,
) -> Message:
    """``SET_POSITION_TARGET_LOCAL_NED`` for ``command``; raises ``ValueError`` for non-finite values."""
    if not (math.isfinite(command.steering_deg) and math.isfinite(command.speed_mps)):
        raise ValueError(f"steering and speed must be finite: {command!r}")
    if abs(command.steering_deg) > 180 or command.tick < 0:
        raise ValueError(f"steering beyond ±180° or negative tick: {command!r}")
    return mavlink2.MAVLink_set_position_target_local_ned_message(
        (command.tick * period_ms) & 0xFFFFFFFF,
        target_system,
        target_component,
        mavlink2.MAV_FRAME_BODY_OFFSET_NED,
        TYPE_MASK_VELOCITY_YAW,
        0.0,
        0.0,
        0.0,
        float(command.speed_mps),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        math.radians(command.steering_deg),
        0.0,
    )


def heartbeat(role: Literal["controller", "robot"], custom_mode: int = 0, critical: bool = False) -> Message:
    """A HEARTBEAT of the controller (onboard controller) or the robot (ground rover)."""
    kind = CONTROLLER_HEARTBEAT_TYPE if role == "controller" else ROBOT_HEARTBEAT_TYPE
    autopilot = mavlink2.MAV_AUTOPILOT_INVALID if role == "controller" else mavlink2.MAV_AUTOPILOT_GENERIC
    state = mavlink2.MAV_STATE_CRITICAL if critical else mavlink2.MAV_STATE_ACTIVE
    return mavlink2.MAVLink_heartbeat_message(kind, autopilot, 0, custom_mode & 0xFFFFFFFF, state, 3)


def encode_distance(
    sonar: Sonar,
    range_cm: int,
    time_boot_ms: int,
    min_cm: int = DISTANCE_MIN_CM,
    max_cm: int = DISTANCE_MAX_CM,
) -> Message:
    """``DISTANCE_SENSOR`` of one sonar (0xFFFF goes as UINT16_MAX); raises ``ValueError`` outside uint16."""
    return mavlink2.MAVLink_distance_sensor_message(
        time_boot_ms & 0xFFFFFFFF,
        min_cm,
        max_cm,
        check_range_cm(range_cm),
        mavlink2.MAV_DISTANCE_SENSOR_ULTRASOUND,
        int(sonar),
        ORIENTATION_OF[sonar],
        255,
    )


def encode_sensor_messages(
    batch: SensorBatch,
    time_boot_ms: int,
    position: PositionSource = "local",
    origin: GeoOrigin | None = None,
) -> list[Message]:
    """Robot side: DISTANCE_SENSOR per sonar, a position message and ATTITUDE for what ``batch`` has.

    Floats go as they are (NaN included: fault injection); raises ``ValueError`` for a range
    outside uint16 or, for ``position="global"``, without an origin.
    """
    messages = [
        encode_distance(sonar, value, time_boot_ms)
        for sonar, value in zip(Sonar, batch.ranges_cm, strict=True)
        if value is not None
    ]
    ms = time_boot_ms & 0xFFFFFFFF
    if batch.position is not None:
        fix = batch.position
        if position == "local":
            messages.append(mavlink2.MAVLink_local_position_ned_message(ms, fix.north_m, fix.east_m, 0, 0, 0, 0))
        else:
            if origin is None:
                raise ValueError("a GLOBAL_POSITION_INT needs an origin")
            lat, lon = origin.to_global(fix)
            messages.append(mavlink2.MAVLink_global_position_int_message(ms, lat, lon, 0, 0, 0, 0, 0, 65535))
    if batch.heading is not None:
        messages.append(mavlink2.MAVLink_attitude_message(ms, 0, 0, batch.heading.heading_rad, 0, 0, 0))
    return messages


def pack(messages: list[Message], sysid: int = 1, compid: int = 1) -> bytes:
    """The wire bytes of ``messages`` as sent by (sysid, compid), sequence numbers from 0 (tests, replay)."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return b"".join(bytes(msg.pack(mav)) for msg in messages)


def parse(data: bytes) -> list[Message]:
    """Every message pymavlink finds in ``data`` (BAD_DATA included); raises nothing on bad bytes."""
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    return list(mav.parse_buffer(data) or [])
