"""CAN codec: the DBC is the definition, cantools makes and reads the frames.

The DBC's value tables are checked against STEERING_TABLE and Mode; frames made by
cantools straight from the DBC decode; arbitrary (id, data) raise only FrameError;
any corrupted byte is rejected; the alive counter rejects repeats and counts jumps.
"""

from __future__ import annotations

from collections import Counter

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.codecs import can_codec
from controller.codecs.common import crc8_sae_j1850, group_readings
from controller.errors import FrameError
from controller.link import ControllerStatus, FaultFlag
from controller.messages import HeadingReading, Mode, PositionFix, Sonar, SonarReading, SteeringCommand
from controller.steering import STEERING_TABLE

BOUNDED = settings(max_examples=150, deadline=None)


def _fresh_db():
    return cantools.database.load_file(str(can_codec.DBC_PATH))


def _library_frame(name: str, signals: dict, alive: int) -> tuple[int, bytes]:
    """A frame made by cantools from the DBC, with the checksum computed as documented."""
    message = _fresh_db().get_message_by_name(name)
    data = bytearray(message.encode({**signals, "AliveCounter": alive, "Checksum": 0}))
    body = message.frame_id.to_bytes(2, "little") + bytes(data[:7])
    data[7] = crc8_sae_j1850(body)
    return message.frame_id, bytes(data)


# --- the DBC ----------------------------------------------------------------------------------


def test_case_value_table_is_the_steering_table():
    case = _fresh_db().get_message_by_name("STEERING_CMD").get_signal_by_name("ClassId")
    assert {int(k): str(v) for k, v in case.choices.items()} == {r.class_id: r.name for r in STEERING_TABLE}


def test_mode_value_tables_are_the_mode_enum():
    db = _fresh_db()
    for name in ("STEERING_CMD", "CONTROLLER_STATUS"):
        mode = db.get_message_by_name(name).get_signal_by_name("Mode")
        assert {int(k): str(v) for k, v in mode.choices.items()} == {int(m): m.name for m in Mode}


def test_every_frame_is_11_bit_with_alive_counter_and_checksum_plain_dlc_8_secured_fd_16():
    db = _fresh_db()
    plain = {*can_codec.SENSOR_FRAMES, *can_codec.CONTROLLER_FRAMES}
    assert {m.name for m in db.messages} == plain | {name + "_SEC" for name in plain}
    for message in db.messages:
        assert not message.is_extended_frame and message.frame_id <= 0x7FF
        secured = message.name.endswith("_SEC")
        assert (message.length, message.is_fd) == ((16, True) if secured else (8, False))
        names = {s.name: s for s in message.signals}
        assert names["AliveCounter"].start == 48 and names["AliveCounter"].length == 8
        assert names["Checksum"].start == 56 and names["Checksum"].length == 8
        if secured:
            twin = db.get_message_by_name(message.name.removesuffix("_SEC"))
            assert message.frame_id == twin.frame_id + 0x400
            assert (names["FreshnessHigh"].start, names["FreshnessHigh"].length) == (64, 24)
            assert (names["Mac"].start, names["Mac"].length) == (88, 40)
            assert {s.name: (s.start, s.length, s.scale) for s in twin.signals} == {
                n: (s.start, s.length, s.scale) for n, s in names.items() if n not in ("FreshnessHigh", "Mac")
            }


def test_steering_angles_of_the_table_fit_the_steering_signal():
    for row in STEERING_TABLE:
        command = SteeringCommand(0, Mode.AVOID, row.class_id, float(row.steering_deg or 0), 0.2)
        frame_id, data = can_codec.encode_command(command)
        assert can_codec.CanCommandDecoder().decode(frame_id, data) == command


# --- library-made frames ---------------------------------------------------------------------


def test_frames_made_by_cantools_decode():
    decoder = can_codec.CanSensorDecoder()
    sonar = decoder.decode(*_library_frame("SONAR_RANGES", {"Left": 12, "Front": 80, "Right": 0xFFFF}, 0))
    assert sonar == [
        SonarReading(Sonar.LEFT, 12),
        SonarReading(Sonar.FRONT, 80),
        SonarReading(Sonar.RIGHT, 0xFFFF),
    ]
    assert decoder.events["range_invalid"] == 1
    assert decoder.decode(*_library_frame("POSITION", {"North": 1.5, "East": -2.25}, 0)) == [PositionFix(1.5, -2.25)]
    assert decoder.decode(*_library_frame("HEADING", {"Heading": -1.0}, 0)) == [HeadingReading(-1.0)]


def test_our_command_frames_decode_with_cantools():
    frame_id, data = can_codec.encode_command(SteeringCommand(300, Mode.AVOID, 5, -45.0, 0.2))
    decoded = _fresh_db().decode_message(frame_id, data)
    assert decoded["Mode"] == "AVOID" and decoded["ClassId"] == "RIGHT"
    assert decoded["Steering"] == -45.0 and decoded["Speed"] == 0.2
    assert decoded["AliveCounter"] == 300 & 0xFF
    assert decoded["Checksum"] == crc8_sae_j1850(frame_id.to_bytes(2, "little") + data[:7])


# --- round trips and arbitrary input ---------------------------------------------------------

command_st = st.builds(
    SteeringCommand,
    st.integers(0, 255),
    st.sampled_from(list(Mode)),
    st.integers(0, 7),
    st.integers(-18000, 18000).map(lambda c: c / 100),
    st.integers(-32768, 32767).map(lambda mm: mm / 1000),
)


@BOUNDED
@given(command_st)
def test_command_round_trip(command):
    assert can_codec.CanCommandDecoder().decode(*can_codec.encode_command(command)) == command


@BOUNDED
@given(st.integers(0, 255), st.sampled_from(list(Mode)), st.integers(0, 0xFFFF), st.integers(0, 0xFFFF))
def test_status_round_trip(tick, mode, rejected, long_loops):
    status = ControllerStatus(tick, mode, FaultFlag.SONAR | FaultFlag.FRAME, rejected, long_loops)
    assert can_codec.CanCommandDecoder().decode(*can_codec.encode_status(status)) == status


@BOUNDED
@given(
    st.tuples(*(st.one_of(st.none(), st.integers(0, 0xFFFF)) for _ in range(3))),
    st.one_of(st.none(), st.tuples(st.integers(-8388608, 8388607), st.integers(-8388608, 8388607))),
    st.one_of(st.none(), st.integers(-31415, 31415)),
)
def test_sensor_round_trip(ranges, position_mm, heading_count):
    readings = [SonarReading(s, r) for s, r in zip(Sonar, ranges, strict=True) if r is not None]
    if position_mm is not None:
        readings.append(PositionFix(position_mm[0] / 1000, position_mm[1] / 1000))
    if heading_count is not None:
        readings.append(HeadingReading(heading_count / 10000))
    decoder = can_codec.CanSensorDecoder()
    out = [
        r
        for fid, data in can_codec.CanSensorEncoder().encode(group_readings(readings))
        for r in decoder.decode(fid, data)
    ]
    expected = group_readings(readings)
    if expected.has_ranges:
        assert out[:3] == [SonarReading(s, r) for s, r in zip(Sonar, expected.ranges_or_invalid(), strict=True)]
    assert [r for r in out if not isinstance(r, SonarReading)] == [
        r for r in readings if not isinstance(r, SonarReading)
    ]


@settings(max_examples=400, deadline=None)
@given(
    st.one_of(st.sampled_from([0x100, 0x110, 0x111, 0x200, 0x210]), st.integers(0, 0x1FFFFFFF)),
    st.binary(max_size=8),
    st.booleans(),
    st.booleans(),
)
def test_arbitrary_frames_raise_only_frame_error(arbitration_id, data, extended, remote):
    sensors, commands = can_codec.CanSensorDecoder(), can_codec.CanCommandDecoder()
    for decode in (sensors.decode, commands.decode):
        try:
            decode(arbitration_id, data, is_extended=extended, is_remote=remote)
        except FrameError:
            continue
        # accepted only as a DBC frame with its own checksum
        assert not (extended or remote) and len(data) == 8
        assert data[7] == crc8_sae_j1850(arbitration_id.to_bytes(2, "little") + data[:7])


@BOUNDED
@given(st.integers(0, 7), st.integers(1, 255), st.integers(0, 0xFFFF), st.integers(0, 0xFFFF))
def test_any_single_corrupted_byte_is_rejected(index, flip, left, front):
    frame_id, data = _library_frame("SONAR_RANGES", {"Left": left, "Front": front, "Right": 50}, 3)
    corrupted = bytearray(data)
    corrupted[index] ^= flip
    with pytest.raises(FrameError) as caught:
        can_codec.CanSensorDecoder().decode(frame_id, bytes(corrupted))
    assert caught.value.reason == "checksum"


def test_a_frame_under_another_id_fails_its_checksum():
    _, data = _library_frame("HEADING", {"Heading": 0.5}, 0)
    with pytest.raises(FrameError) as caught:
        can_codec.CanSensorDecoder().decode(can_codec.frame_id("POSITION"), data)
    assert caught.value.reason == "checksum"


@pytest.mark.parametrize(
    ("kwargs", "reason"),
    [
        ({"arbitration_id": 0x7FF}, "unknown_id"),
        ({"is_extended": True}, "unknown_id"),
        ({"is_remote": True}, "remote"),
        ({"is_error": True}, "error_frame"),
        ({"data": b"\x00" * 7}, "dlc"),
    ],
)
def test_rejection_reasons(kwargs, reason):
    frame_id, data = _library_frame("SONAR_RANGES", {"Left": 1, "Front": 2, "Right": 3}, 0)
    args = {"arbitration_id": frame_id, "data": data, **kwargs}
    arbitration_id, payload = args.pop("arbitration_id"), args.pop("data")
    with pytest.raises(FrameError) as caught:
        can_codec.CanSensorDecoder().decode(arbitration_id, payload, **args)
    assert caught.value.reason == reason


def test_wrong_direction_and_field_checks():
    with pytest.raises(FrameError) as caught:
        can_codec.CanSensorDecoder().decode(*can_codec.encode_command(SteeringCommand(0, Mode.GOAL, 0, 0.0, 0.2)))
    assert caught.value.reason == "unexpected_type"
    bad_case = _library_frame("STEERING_CMD", {"Mode": 1, "ClassId": 7, "Steering": 0, "Speed": 0}, 0)
    data = bytearray(bad_case[1])
    data[1] = 9  # ClassId outside the value table
    data[7] = crc8_sae_j1850(bad_case[0].to_bytes(2, "little") + bytes(data[:7]))
    with pytest.raises(FrameError) as caught:
        can_codec.CanCommandDecoder().decode(bad_case[0], bytes(data))
    assert caught.value.reason == "field"


def test_alive_counter_rejects_repeats_and_counts_jumps():
    events: Counter[str] = Counter()
    decoder = can_codec.CanSensorDecoder(events)
    signals = {"Left": 100, "Front": 100, "Right": 100}
    decoder.decode(*_library_frame("SONAR_RANGES", signals, 254))
    decoder.decode(*_library_frame("SONAR_RANGES", signals, 255))
    decoder.decode(*_library_frame("SONAR_RANGES", signals, 0))  # wraps: in order
    assert events["alive_jump"] == 0
    with pytest.raises(FrameError) as caught:
        decoder.decode(*_library_frame("SONAR_RANGES", signals, 0))
    assert caught.value.reason == "alive_repeat"
    decoder.decode(*_library_frame("SONAR_RANGES", signals, 5))
    assert events["alive_jump"] == 1
    decoder.decode(*_library_frame("POSITION", {"North": 0, "East": 0}, 5))  # counters are per id
    with pytest.raises(FrameError) as caught:
        decoder.decode(*_library_frame("SONAR_RANGES", signals, 3))  # reordered: behind the newest
    assert caught.value.reason == "alive_backwards"


def test_a_delayed_frame_is_late_when_the_receiver_knows_its_tick():
    ticks = [0]
    decoder = can_codec.CanSensorDecoder(clock=lambda: ticks[0])
    signals = {"Left": 100, "Front": 100, "Right": 100}
    decoder.decode(*_library_frame("SONAR_RANGES", signals, 99))
    ticks[0] = 6
    with pytest.raises(FrameError) as caught:
        decoder.decode(*_library_frame("SONAR_RANGES", signals, 100))  # sent on tick 1, five late
    assert caught.value.reason == "alive_late"


def test_the_sensor_encoder_counts_cycles_also_for_frames_not_sent():
    encoder = can_codec.CanSensorEncoder()
    full = group_readings([SonarReading(s, 50) for s in Sonar] + [PositionFix(0.0, 0.0)])
    alive = can_codec.frame("SONAR_RANGES").signals["AliveCounter"].start // 8
    first = encoder.encode(full)
    encoder.encode(group_readings([PositionFix(0.0, 0.0)]))  # the sonars are silent this cycle
    third = encoder.encode(full)
    assert [f[1][alive] for f in first] == [0, 0] and [f[1][alive] for f in third] == [2, 2]


def test_encoder_refuses_what_the_dbc_cannot_carry():
    with pytest.raises(ValueError):
        can_codec.encode_command(SteeringCommand(0, Mode.GOAL, 0, 181.0, 0.2))
    with pytest.raises(ValueError):
        can_codec.encode_command(SteeringCommand(0, Mode.GOAL, 0, float("nan"), 0.2))
    with pytest.raises(ValueError):
        can_codec.CanSensorEncoder().encode(group_readings([PositionFix(9000.0, 0.0)]))


# --- the compiled layouts agree with cantools on every frame of the DBC -----------------------


def _raw_values(message) -> st.SearchStrategy[dict[str, int]]:
    """Any raw value each signal's type can hold (not only those inside the DBC limits)."""
    fields = {}
    for signal in message.signals:
        lo, hi = (
            (-(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1)
            if signal.is_signed
            else (0, (1 << signal.length) - 1)
        )
        fields[signal.name] = st.integers(lo, hi)
    return st.fixed_dictionaries(fields)


@pytest.mark.parametrize("name", [*can_codec.SENSOR_FRAMES, *can_codec.CONTROLLER_FRAMES])
@BOUNDED
@given(data=st.data())
def test_layout_packs_and_unpacks_as_cantools(name, data):
    message = _fresh_db().get_message_by_name(name)
    raw = data.draw(_raw_values(message))
    layout = can_codec.frame(name)
    packed = bytes(layout.pack(raw))
    assert packed == message.encode(raw, scaling=False, strict=False)
    assert layout.unpack(packed) == message.decode(packed, scaling=False, decode_choices=False)
    payload = data.draw(st.binary(min_size=8, max_size=8))
    assert layout.unpack(payload) == message.decode(payload, scaling=False, decode_choices=False)


def test_layout_limits_and_value_tables_are_the_dbc_s():
    for message in _fresh_db().messages:
        layout = can_codec.frame(message.name)
        assert layout.frame_id == message.frame_id and layout.length == message.length
        for signal in message.signals:
            compiled = layout.signals[signal.name]
            if signal.minimum is not None:
                assert compiled.to_physical(compiled.raw_min) >= signal.minimum - 1e-9
                assert compiled.to_physical(compiled.raw_min - 1) < signal.minimum
            if signal.maximum is not None:
                assert compiled.to_physical(compiled.raw_max) <= signal.maximum + 1e-9
                assert compiled.to_physical(compiled.raw_max + 1) > signal.maximum
            assert compiled.choices == (frozenset(int(k) for k in signal.choices) if signal.choices else None)


@pytest.mark.parametrize(
    ("name", "signals", "signal", "count", "decoder"),
    [
        ("HEADING", {"Heading": 0}, "Heading", 31417, can_codec.CanSensorDecoder),
        ("HEADING", {"Heading": 0}, "Heading", -31417, can_codec.CanSensorDecoder),
        (
            "STEERING_CMD",
            {"Mode": 1, "ClassId": 1, "Steering": 0, "Speed": 0},
            "Steering",
            18001,
            can_codec.CanCommandDecoder,
        ),
    ],
)
def test_counts_beyond_the_dbc_limits_are_rejected_as_range(name, signals, signal, count, decoder):
    message = _fresh_db().get_message_by_name(name)
    raw = {**signals, signal: count, "AliveCounter": 0, "Checksum": 0}
    data = bytearray(message.encode(raw, scaling=False, strict=False))
    data[7] = can_codec.checksum(message.frame_id, data)
    with pytest.raises(FrameError) as caught:
        decoder().decode(message.frame_id, bytes(data))
    assert caught.value.reason == "range"
