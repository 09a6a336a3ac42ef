"""Serial codecs: the binary frame, its stream deframer, and MaxBotix ASCII.

Properties: arbitrary bytes raise nothing but FrameError, every frame that comes out
of the deframer is one that went in (nothing made up from failed checks), round trips
are exact, and a frame split or merged any way gives the same frames.
"""

from __future__ import annotations

import contextlib
import math
import struct

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from controller.codecs import serial_codec
from controller.codecs.common import crc8_sae_j1850, crc16_ccitt_false
from controller.errors import FrameError
from controller.link import ControllerStatus, FaultFlag
from controller.links.serial_link import SerialLink
from controller.messages import HeadingReading, Mode, PositionFix, Reading, Sonar, SonarReading, SteeringCommand


def decode_sensor_bytes(data: bytes) -> list[Reading]:
    return serial_codec.decode_sensor_frame(serial_codec.parse_frame(data))


def decode_controller_bytes(data: bytes) -> SteeringCommand | ControllerStatus:
    return serial_codec.decode_controller_frame(serial_codec.parse_frame(data))


BOUNDED = settings(max_examples=150, deadline=None)

ranges_st = st.tuples(*(st.integers(0, 0xFFFF) for _ in range(3)))
seq_st = st.integers(0, 255)
position_st = st.builds(
    PositionFix,
    st.integers(-(2**31), 2**31 - 1).map(lambda mm: mm / 1000),
    st.integers(-(2**31), 2**31 - 1).map(lambda mm: mm / 1000),
)
heading_st = st.builds(HeadingReading, st.integers(-31415, 31415).map(lambda c: c / 10000))
command_st = st.builds(
    SteeringCommand,
    st.integers(0, 2**32 - 1),
    st.sampled_from(list(Mode)),
    st.integers(0, 7),
    st.integers(-18000, 18000).map(lambda c: c / 100),
    st.integers(-(2**15), 2**15 - 1).map(lambda mm: mm / 1000),
)


def test_crc_catalogue_check_values():
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    assert crc8_sae_j1850(b"123456789") == 0x4B


def test_sonar_frame_layout_is_the_documented_one():
    frame = serial_codec.encode_sonar_frame((10, 20, 0xFFFF), seq=3)
    assert frame[:2] == b"\xa5\x5a"
    assert frame[2:5] == bytes((6, 0x01, 3))
    assert struct.unpack("<HHH", frame[5:11]) == (10, 20, 0xFFFF)
    assert int.from_bytes(frame[11:13], "little") == crc16_ccitt_false(frame[2:11])
    assert len(frame) == 13


def test_command_frame_layout_is_the_documented_one():
    frame = serial_codec.encode_command_frame(SteeringCommand(258, Mode.AVOID, 6, -90.0, 0.2))
    assert frame[2:5] == bytes((10, 0x81, 258 & 0xFF))
    assert struct.unpack("<BBhhI", frame[5:15]) == (1, 6, -9000, 200, 258)


# --- round trips -------------------------------------------------------------------------


@BOUNDED
@given(ranges_st, seq_st)
def test_sonar_round_trip(ranges, seq):
    readings = decode_sensor_bytes(serial_codec.encode_sonar_frame(ranges, seq))
    assert readings == [SonarReading(s, ranges[int(s)]) for s in Sonar]


@BOUNDED
@given(st.one_of(st.none(), position_st), st.one_of(st.none(), heading_st), seq_st)
def test_pose_round_trip(position, heading, seq):
    if position is None and heading is None:
        with pytest.raises(ValueError):
            serial_codec.encode_pose_frame(position, heading, seq)
        return
    readings = decode_sensor_bytes(serial_codec.encode_pose_frame(position, heading, seq))
    assert readings == [r for r in (position, heading) if r is not None]


@BOUNDED
@given(command_st)
def test_command_round_trip(command):
    assert decode_controller_bytes(serial_codec.encode_command_frame(command)) == command


@BOUNDED
@given(
    st.builds(
        ControllerStatus,
        st.integers(0, 2**32 - 1),
        st.sampled_from(list(Mode)),
        st.sampled_from([FaultFlag.NONE, FaultFlag.SONAR | FaultFlag.FRAME, FaultFlag.INTERNAL]),
        st.integers(0, 0xFFFF),
        st.integers(0, 0xFFFF),
    )
)
def test_status_round_trip(status):
    assert decode_controller_bytes(serial_codec.encode_status_frame(status)) == status


def test_heading_is_wrapped_before_encoding():
    (reading,) = decode_sensor_bytes(serial_codec.encode_pose_frame(None, HeadingReading(3 * math.pi / 2), 0))
    assert reading == HeadingReading(round(-math.pi / 2, 4))


@pytest.mark.parametrize(
    "command",
    [
        SteeringCommand(0, Mode.GOAL, 0, math.nan, 0.2),
        SteeringCommand(0, Mode.GOAL, 0, 180.01, 0.2),
        SteeringCommand(0, Mode.GOAL, 8, 0.0, 0.2),
        SteeringCommand(-1, Mode.GOAL, 0, 0.0, 0.2),
        SteeringCommand(0, Mode.GOAL, 0, 0.0, 40.0),
    ],
)
def test_commands_the_frame_cannot_carry_raise_value_error(command):
    with pytest.raises(ValueError):
        serial_codec.encode_command_frame(command)


# --- every decoder on arbitrary bytes ---------------------------------------------------------


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=40))
def test_arbitrary_bytes_raise_only_frame_error(data):
    for decode in (decode_sensor_bytes, decode_controller_bytes, serial_codec.parse_maxbotix):
        with contextlib.suppress(FrameError):
            decode(data)
    try:
        frame = serial_codec.parse_frame(data)
    except FrameError:
        return
    assert serial_codec.build_frame(frame.type, frame.seq, frame.payload) == data  # accepted only with its own CRC


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=30), max_size=8))
def test_deframer_on_arbitrary_chunks_never_raises_and_emits_only_good_frames(chunks):
    deframer = serial_codec.BinaryDeframer()
    stream = b"".join(chunks)
    for chunk in [*chunks, b""]:
        for item in deframer.feed(chunk):
            if isinstance(item, serial_codec.BinaryFrame):
                rebuilt = serial_codec.build_frame(item.type, item.seq, item.payload)
                assert rebuilt in stream  # a frame comes out only when its exact bytes went in
            else:
                assert isinstance(item, FrameError)
    assert deframer.pending == 0


def _frames(draw_ranges, seqs):
    return [serial_codec.encode_sonar_frame(r, s) for r, s in zip(draw_ranges, seqs, strict=True)]


@BOUNDED
@given(st.lists(ranges_st, min_size=1, max_size=6), st.data())
def test_frames_split_or_merged_any_way_come_out_the_same(ranges, data):
    frames = _frames(ranges, range(len(ranges)))
    stream = b"".join(frames)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=10)))
    pieces = [stream[a:b] for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True)]
    deframer = serial_codec.BinaryDeframer()
    out = [item for piece in pieces if piece for item in deframer.feed(piece)]
    assert out == [serial_codec.parse_frame(f) for f in frames]


@BOUNDED
@given(ranges_st, st.integers(0, 12), st.integers(1, 255))
def test_any_single_corrupted_byte_is_rejected(ranges, index, flip):
    frame = bytearray(serial_codec.encode_sonar_frame(ranges, 0))
    frame[index] ^= flip
    with pytest.raises(FrameError):
        decode_sensor_bytes(bytes(frame))


@BOUNDED
@given(ranges_st, ranges_st, st.integers(1, 12), st.binary(max_size=12))
def test_after_a_truncated_frame_or_garbage_the_next_frame_is_found(first, second, cut, garbage):
    good = serial_codec.encode_sonar_frame(second, 1)
    stream = serial_codec.encode_sonar_frame(first, 0)[:cut] + garbage.replace(b"\xa5", b"") + good
    assume(not stream.startswith(serial_codec.encode_sonar_frame(first, 0)))  # garbage that completes the cut frame
    deframer = serial_codec.BinaryDeframer()
    out = deframer.feed(stream)
    assert out[-1] == serial_codec.parse_frame(good)
    assert all(isinstance(item, FrameError) for item in out[:-1])
    # a cut frame followed by garbage cannot be told from a corrupted one: any reason but no frame
    assert {item.reason for item in out[:-1]} <= {"truncated", "garbage", "checksum", "length"}
    if not garbage and cut >= 2:  # (a lone 0xA5 is half a sync: garbage)
        assert [item.reason for item in out[:-1]] == ["truncated"]


def test_rejection_reasons_are_distinct():
    good = serial_codec.encode_sonar_frame((1, 2, 3), 0)
    bad_crc = good[:-1] + bytes([good[-1] ^ 1])
    cases = {
        "garbage": b"hello",
        "truncated": good[:7],
        "checksum": bad_crc,
        "length": b"\xa5\x5a\x40" + bytes(70),
    }
    for reason, data in cases.items():
        with pytest.raises(FrameError) as caught:
            serial_codec.parse_frame(data)
        assert caught.value.reason == reason
    deframer = serial_codec.BinaryDeframer()
    reasons = [i.reason for i in deframer.feed(b"xx" + bad_crc + good[:5]) if isinstance(i, FrameError)]
    reasons += [i.reason for i in deframer.feed(b"") if isinstance(i, FrameError)]
    assert reasons == ["garbage", "checksum", "truncated"]


def test_payload_checks():
    unknown = serial_codec.build_frame(0x33, 0, b"")
    short_sonar = serial_codec.build_frame(serial_codec.FrameType.SONAR, 0, b"\x00\x01")
    command = serial_codec.encode_command_frame(SteeringCommand(1, Mode.GOAL, 0, 0.0, 0.2))
    bad_flags = serial_codec.build_frame(serial_codec.FrameType.POSE, 0, bytes([0x80]) + bytes(10))
    far_heading = serial_codec.build_frame(serial_codec.FrameType.POSE, 0, struct.pack("<Biih", 2, 0, 0, 32000))
    for data, reason in [
        (unknown, "unknown_type"),
        (short_sonar, "length"),
        (command, "unexpected_type"),
        (bad_flags, "field"),
        (far_heading, "range"),
    ]:
        with pytest.raises(FrameError) as caught:
            decode_sensor_bytes(data)
        assert caught.value.reason == reason
    with pytest.raises(FrameError) as caught:
        decode_controller_bytes(serial_codec.encode_sonar_frame((1, 2, 3), 0))
    assert caught.value.reason == "unexpected_type"


# --- MaxBotix ASCII ----------------------------------------------------------------------------


@BOUNDED
@given(st.integers(0, 999))
def test_maxbotix_round_trip(value):
    token = serial_codec.encode_maxbotix(value, max_cm=999, floor=False)
    assert token == b"R%03d\r" % value
    assert serial_codec.parse_maxbotix(token) == value


@BOUNDED
@given(st.integers(0, 765))
def test_maxbotix_encoder_reads_anything_nearer_than_the_floor_as_the_floor(value):
    """An XL-MaxSonar never sends less than 20 cm; the ideal sensor (floor=False) sends what it measured."""
    assert serial_codec.encode_maxbotix(value) == b"R%03d\r" % max(value, 20)
    assert serial_codec.parse_maxbotix(serial_codec.encode_maxbotix(value)) == max(value, 20)


def test_maxbotix_encoder_saturates_like_the_sensor_and_refuses_invalid():
    assert serial_codec.encode_maxbotix(5000) == b"R765\r"
    assert serial_codec.encode_maxbotix(5000, floor=False) == b"R765\r"
    with pytest.raises(ValueError):
        serial_codec.encode_maxbotix(0xFFFF)


@pytest.mark.parametrize(
    ("token", "reason"),
    [
        (b"R12\r", "truncated"),
        (b"R1234\r", "length"),
        (b"R1x3\r", "garbage"),
        (b"X123\r", "garbage"),
        (b"R123", "truncated"),
    ],
)
def test_maxbotix_parse_reasons(token, reason):
    with pytest.raises(FrameError) as caught:
        serial_codec.parse_maxbotix(token)
    assert caught.value.reason == reason


def test_maxbotix_deframer_resynchronises_and_counts():
    deframer = serial_codec.MaxbotixDeframer()
    out = deframer.feed(b"junkR123\rR12R045\r\x00R7")
    assert out[1] == b"R123\r" and out[3] == b"R045\r"
    assert [o.reason for o in out if isinstance(o, FrameError)] == ["garbage", "truncated", "garbage"]
    assert deframer.feed(b"65\r") == [b"R765\r"]
    deframer.feed(b"R0")
    assert [o.reason for o in deframer.feed(b"")] == ["truncated"]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=16), max_size=8))
def test_maxbotix_stream_on_arbitrary_bytes(chunks):
    deframer = serial_codec.MaxbotixDeframer()
    for chunk in [*chunks, b""]:
        for item in deframer.feed(chunk):
            if isinstance(item, bytes):
                try:
                    value = serial_codec.parse_maxbotix(item)
                except FrameError:
                    continue
                assert item == b"R%03d\r" % value  # a reading only from a well-formed token
            else:
                assert isinstance(item, FrameError)


@BOUNDED
@given(st.lists(st.integers(0, 765), min_size=1, max_size=10), st.data())
def test_maxbotix_readings_split_any_way(values, data):
    stream = b"".join(serial_codec.encode_maxbotix(v, floor=False) for v in values)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    deframer = serial_codec.MaxbotixDeframer()
    out = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        if a != b:
            out += deframer.feed(stream[a:b])
    assert [serial_codec.parse_maxbotix(t) for t in out if isinstance(t, bytes)] == values


def test_the_sequence_number_rejects_a_reordered_or_delayed_frame_over_loop():
    """The binary frame's SEQ goes through the shared counter rule (loop:// echoes what is written)."""
    with SerialLink.open({"main": "loop://"}) as link:
        port = link.ports["main"]
        port.write(serial_codec.encode_sonar_frame((50, 50, 50), 7) + serial_codec.encode_sonar_frame((60, 60, 60), 5))
        assert [r.range_cm for r in link.poll()] == [50, 50, 50]
        assert link.rejected["seq_backwards"] == 1
        for _ in range(5):  # five silent ticks, then the frame sent right after the last one
            assert link.poll() == []
        port.write(serial_codec.encode_sonar_frame((70, 70, 70), 8))
        assert link.poll() == [] and link.rejected["seq_late"] == 1
        port.write(serial_codec.encode_sonar_frame((80, 80, 80), 14))  # the frame of this very tick
        assert [r.range_cm for r in link.poll()] == [80, 80, 80]
