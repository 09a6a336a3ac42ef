"""MAVLink codec: messages made by pymavlink, packed and parsed as on the wire.

Orientations per the MAVLink spec, UINT16_MAX and the min/max limits, NaN and
infinity rejected, foreign system ids ignored and counted, the command's frame, type
mask, yaw and vx, and arbitrary bytes through pymavlink's parser into our decoders.
"""

from __future__ import annotations

import contextlib
import itertools
import math
from collections import Counter

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from controller.codecs import mavlink_codec
from controller.codecs.common import CONFIRM_FRAMES, group_readings
from controller.errors import FrameError
from controller.messages import HeadingReading, Mode, PositionFix, Sonar, SonarReading, SteeringCommand

BOUNDED = settings(max_examples=150, deadline=None)


def _wire(msg, sysid=1, compid=1):
    """``msg`` packed by pymavlink as (sysid, compid) and parsed back, as a link receives it."""
    (parsed,) = mavlink_codec.parse(mavlink_codec.pack([msg], sysid, compid))
    return parsed


_BOOT_MS = itertools.count(100, 100)
"""A sensor's clock: every message a new time_boot_ms, as a live sensor sends them."""


def _distance(orientation, current, low=2, high=700, ms=None):
    ms = next(_BOOT_MS) if ms is None else ms
    return mavlink2.MAVLink_distance_sensor_message(ms, low, high, current, 1, 0, orientation, 255)


@pytest.mark.parametrize(
    ("orientation", "sonar"),
    [
        (mavlink2.MAV_SENSOR_ROTATION_NONE, Sonar.FRONT),
        (mavlink2.MAV_SENSOR_ROTATION_YAW_90, Sonar.RIGHT),
        (mavlink2.MAV_SENSOR_ROTATION_YAW_270, Sonar.LEFT),
    ],
)
def test_distance_sensor_orientations_follow_the_spec(orientation, sonar):
    assert mavlink_codec.MavlinkSensorDecoder().decode(_wire(_distance(orientation, 42))) == [SonarReading(sonar, 42)]


def test_distance_sensor_limits():
    decoder = mavlink_codec.MavlinkSensorDecoder()
    front = mavlink2.MAV_SENSOR_ROTATION_NONE
    assert decoder.decode(_wire(_distance(front, 0xFFFF))) == [SonarReading(Sonar.FRONT, 0xFFFF)]
    assert decoder.decode(_wire(_distance(front, 900))) == [SonarReading(Sonar.FRONT, 700)]
    assert decoder.decode(_wire(_distance(front, 1))) == [SonarReading(Sonar.FRONT, 1)]
    assert decoder.decode(_wire(_distance(mavlink2.MAV_SENSOR_ROTATION_PITCH_270, 5))) == []
    assert decoder.events == Counter(range_invalid=1, range_clamped=1, ignored_orientation=1)
    with pytest.raises(FrameError) as caught:
        decoder.decode(_wire(_distance(front, 10, low=50, high=20)))
    assert caught.value.reason == "field"


def test_local_position_and_attitude():
    decoder = mavlink_codec.MavlinkSensorDecoder()
    position = mavlink2.MAVLink_local_position_ned_message(0, 1.5, -2.0, 0, 0, 0, 0)
    attitude = mavlink2.MAVLink_attitude_message(0, 0, 0, -1.25, 0, 0, 0)
    assert decoder.decode(_wire(position)) == [PositionFix(1.5, -2.0)]
    assert decoder.decode(_wire(attitude)) == [HeadingReading(-1.25)]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_fields_are_rejected(bad):
    decoder = mavlink_codec.MavlinkSensorDecoder()
    for msg in (
        mavlink2.MAVLink_attitude_message(0, 0, 0, bad, 0, 0, 0),
        mavlink2.MAVLink_attitude_message(0, bad, 0, 0, 0, 0, 0),
        mavlink2.MAVLink_local_position_ned_message(0, bad, 0, 0, 0, 0, 0),
        mavlink2.MAVLink_local_position_ned_message(0, 0, 0, 0, 0, 0, bad),
    ):
        with pytest.raises(FrameError) as caught:
            decoder.decode(_wire(msg))
        assert caught.value.reason == "non_finite"


def test_foreign_system_ids_are_rejected_and_heartbeats_counted():
    decoder = mavlink_codec.MavlinkSensorDecoder(peer_sysid=1)
    with pytest.raises(FrameError) as caught:
        decoder.decode(_wire(_distance(0, 50), sysid=7))
    assert caught.value.reason == "foreign_sysid"
    assert decoder.decode(_wire(mavlink_codec.heartbeat("robot"))) == []
    assert decoder.events["heartbeat"] == 1
    assert decoder.decode(_wire(mavlink2.MAVLink_system_time_message(0, 0))) == []
    assert decoder.events["ignored_message"] == 1


def test_global_position_about_the_first_fix_and_a_configured_origin():
    decoder = mavlink_codec.MavlinkSensorDecoder(position="global")
    lat, lon = 473_977_420, 85_455_940  # 47.397742 N, 8.545594 E
    first = mavlink2.MAVLink_global_position_int_message(0, lat, lon, 0, 0, 0, 0, 0, 0)
    assert decoder.decode(_wire(first)) == [PositionFix(0.0, 0.0)]
    north = mavlink2.MAVLink_global_position_int_message(100, lat + 1000, lon, 0, 0, 0, 0, 0, 0)
    (fix,) = decoder.decode(_wire(north))
    assert fix.north_m == pytest.approx(11.131884502145034) and fix.east_m == 0.0
    origin = mavlink_codec.GeoOrigin(47.397742, 8.545594)
    configured = mavlink_codec.MavlinkSensorDecoder(position="global", origin=origin)
    lat2, lon2 = origin.to_global(PositionFix(3.0, -4.0))
    (fix,) = configured.decode(_wire(mavlink2.MAVLink_global_position_int_message(0, lat2, lon2, 0, 0, 0, 0, 0, 0)))
    assert fix.north_m == pytest.approx(3.0, abs=0.02) and fix.east_m == pytest.approx(-4.0, abs=0.02)
    # the other position message is not this decoder's source
    assert configured.decode(_wire(mavlink2.MAVLink_local_position_ned_message(0, 9, 9, 0, 0, 0, 0))) == []


def test_command_message_fields():
    msg = _wire(mavlink_codec.encode_command(SteeringCommand(12, Mode.AVOID, 4, 45.0, 0.2), 1, 1), sysid=1, compid=191)
    assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert msg.coordinate_frame == mavlink2.MAV_FRAME_BODY_OFFSET_NED
    assert msg.type_mask == 0x9C7
    assert msg.yaw == pytest.approx(math.radians(45.0))
    assert msg.vx == pytest.approx(0.2) and msg.vy == 0 and msg.vz == 0
    assert msg.time_boot_ms == 1200
    stop = _wire(mavlink_codec.encode_command(SteeringCommand(13, Mode.STOP, 0, 0.0, 0.0)))
    assert stop.vx == 0.0


@BOUNDED
@given(
    st.integers(0, 10_000_000),
    st.integers(-18000, 18000).map(lambda c: c / 100),
    st.integers(0, 3000).map(lambda mm: mm / 1000),
)
def test_command_round_trip_keeps_steering_and_speed(tick, steering, speed):
    command = SteeringCommand(tick, Mode.GOAL if speed else Mode.STOP, 0, steering, speed)
    (decoded,) = mavlink_codec.MavlinkCommandDecoder(peer_sysid=1).decode(_wire(mavlink_codec.encode_command(command)))
    expected_steering = -180.0 if steering == 180.0 else steering  # wrapped to (-180, 180]
    assert decoded.tick == tick
    assert decoded.steering_deg == pytest.approx(expected_steering, abs=0.011) or abs(decoded.steering_deg) == 180
    assert decoded.speed_mps == pytest.approx(speed, abs=1e-3)
    assert decoded.mode == command.mode


@BOUNDED
@given(
    st.tuples(*(st.one_of(st.none(), st.integers(0, 0xFFFF)) for _ in range(3))),
    st.floats(-1000, 1000),
    st.floats(-3.14, 3.14),
)
def test_sensor_round_trip(ranges, north, heading):
    readings = [SonarReading(s, r) for s, r in zip(Sonar, ranges, strict=True) if r is not None]
    readings += [PositionFix(north, -north), HeadingReading(heading)]
    decoder = mavlink_codec.MavlinkSensorDecoder()
    wire = mavlink_codec.parse(mavlink_codec.pack(mavlink_codec.encode_sensor_messages(group_readings(readings), 0)))
    out = [r for msg in wire for r in decoder.decode(msg)]
    sonars = [r for r in out if isinstance(r, SonarReading)]
    assert sonars == [
        SonarReading(s, min(r, 765) if r != 0xFFFF else r) for s, r in zip(Sonar, ranges, strict=True) if r is not None
    ]
    (fix,) = [r for r in out if isinstance(r, PositionFix)]
    assert fix.north_m == pytest.approx(north, rel=1e-6, abs=1e-4)
    (yaw,) = [r for r in out if isinstance(r, HeadingReading)]
    assert yaw.heading_rad == pytest.approx(heading, abs=1e-6)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=120))
def test_arbitrary_bytes_through_pymavlink_raise_only_frame_error(data):
    sensors, commands = mavlink_codec.MavlinkSensorDecoder(), mavlink_codec.MavlinkCommandDecoder()
    for msg in mavlink_codec.parse(data):
        for decode in (sensors.decode, commands.decode):
            with contextlib.suppress(FrameError):
                decode(msg)


@BOUNDED
@given(st.integers(0, 40), st.integers(1, 255))
def test_a_corrupted_byte_never_gives_a_reading(index, flip):
    data = bytearray(mavlink_codec.pack([_distance(mavlink2.MAV_SENSOR_ROTATION_NONE, 10)]))
    index %= len(data)
    data[index] ^= flip
    decoder = mavlink_codec.MavlinkSensorDecoder()
    readings = []
    for msg in mavlink_codec.parse(bytes(data)):
        try:
            readings += decoder.decode(msg)
        except FrameError:
            continue
    assert readings == []  # the CRC covers every byte after the magic; the magic is the framing


def test_bad_data_reasons():
    good = mavlink_codec.pack([_distance(0, 10)])
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    reasons = []
    for msg in mavlink_codec.parse(b"\x00\x01garbage" + bad_crc):
        try:
            mavlink_codec.MavlinkSensorDecoder().decode(msg)
        except FrameError as error:
            reasons.append(error.reason)
    assert reasons == ["garbage", "checksum"]


def test_a_repeated_timestamp_is_a_frozen_node_and_is_rejected():
    events = Counter()
    decoder = mavlink_codec.MavlinkSensorDecoder(events=events)
    front, left = mavlink2.MAV_SENSOR_ROTATION_NONE, mavlink2.MAV_SENSOR_ROTATION_YAW_270
    assert decoder.decode(_wire(_distance(front, 40, ms=1000)))
    assert decoder.decode(_wire(_distance(left, 40, ms=1000)))  # each sensor has its own clock
    with pytest.raises(FrameError) as caught:
        decoder.decode(_wire(_distance(front, 41, ms=1000)))
    assert caught.value.reason == "time_repeat"
    assert decoder.decode(_wire(_distance(front, 42, ms=1100))) == [SonarReading(Sonar.FRONT, 42)]
    attitude = mavlink2.MAVLink_attitude_message(500, 0, 0, 0.5, 0, 0, 0)
    assert decoder.decode(_wire(attitude))
    with pytest.raises(FrameError):
        decoder.decode(_wire(attitude))
    with pytest.raises(FrameError) as caught:
        decoder.decode(_wire(_distance(front, 43, ms=1050)))  # reordered: behind the newest accepted
    assert caught.value.reason == "time_backwards"
    assert decoder.decode(_wire(_distance(front, 44, ms=1200))) == [SonarReading(Sonar.FRONT, 44)]


def test_a_reboot_is_accepted_after_ten_messages_on_schedule_and_counted():
    events: Counter[str] = Counter()
    ticks = [0]
    decoder = mavlink_codec.MavlinkSensorDecoder(events=events, clock=lambda: ticks[0])
    front = mavlink2.MAV_SENSOR_ROTATION_NONE
    assert decoder.decode(_wire(_distance(front, 40, ms=90_000)))
    for k in range(1, CONFIRM_FRAMES + 1):  # the robot restarts its clock at 0
        ticks[0] = k
        msg = _wire(_distance(front, 40 + k, ms=100 * k))
        if k < CONFIRM_FRAMES:
            with pytest.raises(FrameError) as caught:
                decoder.decode(msg)
            assert caught.value.reason == "time_backwards"
        else:
            assert decoder.decode(msg) == [SonarReading(Sonar.FRONT, 40 + k)]
    assert events["reboot"] == 1


def test_a_delayed_message_is_late_against_its_timestamp_schedule():
    ticks = [0]
    decoder = mavlink_codec.MavlinkSensorDecoder(clock=lambda: ticks[0])
    front = mavlink2.MAV_SENSOR_ROTATION_NONE
    assert decoder.decode(_wire(_distance(front, 40, ms=1000)))
    ticks[0] = 6  # silent for five ticks, then the message of tick 1 arrives
    with pytest.raises(FrameError) as caught:
        decoder.decode(_wire(_distance(front, 41, ms=1100)))
    assert caught.value.reason == "time_late"
    assert decoder.decode(_wire(_distance(front, 46, ms=1600))) == [SonarReading(Sonar.FRONT, 46)]
    ticks[0] = 8  # one tick behind schedule is jitter, not age
    assert decoder.decode(_wire(_distance(front, 47, ms=1700))) == [SonarReading(Sonar.FRONT, 47)]


def test_a_rejected_message_does_not_move_the_time_reference():
    decoder = mavlink_codec.MavlinkSensorDecoder()
    front = mavlink2.MAV_SENSOR_ROTATION_NONE
    with pytest.raises(FrameError):
        decoder.decode(_wire(_distance(front, 10, low=50, high=20, ms=700)))
    assert decoder.decode(_wire(_distance(front, 10, ms=700))) == [SonarReading(Sonar.FRONT, 10)]
