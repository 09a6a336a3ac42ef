"""MaxBotix families on the ASCII link: XL (cm), LV (inches), HRLV/HRXL (4 digits, mm), each with its
datasheet limits and no-target value, read from recorded-style byte streams (power-up banner,
readings split across reads) and converted to whole cm at the boundary."""

from __future__ import annotations

import pytest

from controller.codecs import serial_codec
from controller.errors import FrameError
from controller.links import open_link, parse_link_url, pty_pair
from controller.messages import RANGE_MAX_CM, Sonar, SonarReading
from tests.controller.test_links_serial import wait_readable

# what an HRLV-MaxSonar-EZ sends after power-up, before its first reading (datasheet, "power-up")
HRLV_BANNER = b"HRLV-MaxSonar-EZ1\rPN:MB1013\rCopyright 2011-2013\rMaxBotix Inc.\rRoHS 1.8b090 0713\rTempI\r"
STREAMS = {
    # model: (bytes as recorded, in the chunks a 9600-baud read returns them, ranges in cm)
    "xl": ([b"R04", b"5\rR765\rR1", b"20\r"], [45, 765, 120]),
    "lv": ([b"R006\rR0", b"12\rR255\rR100\r"], [15, 30, 648, 254]),
    "hrlv": ([HRLV_BANNER[:40], HRLV_BANNER[40:] + b"R03", b"00\rR1234\rR0305\rR5000\r"], [30, 123, 31, 500]),
}


def read_stream(chunks: list[bytes], model: str) -> tuple[list[int], list[str]]:
    deframer, ranges, errors = serial_codec.MaxbotixDeframer(), [], []
    for chunk in chunks:
        for item in deframer.feed(chunk):
            try:
                if isinstance(item, FrameError):
                    raise item
                ranges.append(serial_codec.parse_maxbotix(item, model))
            except FrameError as error:
                errors.append(error.reason)
    return ranges, errors


@pytest.mark.parametrize("model", STREAMS)
def test_each_model_stream_reads_in_cm(model: str) -> None:
    chunks, expected = STREAMS[model]
    ranges, errors = read_stream(chunks, model)
    assert ranges == expected
    assert set(errors) <= {"garbage"} and (model != "hrlv" or errors), "the banner is garbage, never a reading"


def test_lv_inches_are_not_read_as_cm_and_hrlv_four_digits_are_accepted() -> None:
    assert serial_codec.parse_maxbotix(b"R100\r", "lv") == 254  # 100 in, not 100 cm
    assert serial_codec.parse_maxbotix(b"R100\r") == 100  # the default is XL: cm
    assert serial_codec.parse_maxbotix(b"R1000\r", "hrlv") == 100
    with pytest.raises(FrameError) as caught:
        serial_codec.parse_maxbotix(b"R1000\r")  # four digits from an XL: too long
    assert caught.value.reason == "length"
    with pytest.raises(FrameError) as caught:
        serial_codec.parse_maxbotix(b"R100\r", "hrlv")
    assert caught.value.reason == "truncated"


@pytest.mark.parametrize(
    ("token", "model"), [(b"R256\r", "lv"), (b"R999\r", "lv"), (b"R5001\r", "hrlv"), (b"R9999\r", "hrlv")]
)
def test_a_reading_above_the_datasheet_maximum_is_no_measurement(token: bytes, model: str) -> None:
    assert serial_codec.parse_maxbotix(token, model) == RANGE_MAX_CM


@pytest.mark.parametrize(
    ("range_cm", "model", "token"),
    [(10, "lv", b"R006\r"), (100, "lv", b"R039\r"), (2000, "lv", b"R255\r"), (10, "hrlv", b"R0300\r"),
     (123, "hrlv", b"R1230\r"), (765, "hrlv", b"R5000\r"), (10, "xl", b"R020\r"), (5000, "xl", b"R765\r")],
)  # fmt: skip
def test_the_robot_side_says_what_that_sensor_would(range_cm: int, model: str, token: bytes) -> None:
    assert serial_codec.encode_maxbotix(range_cm, model=model) == token


@pytest.mark.parametrize(
    ("range_cm", "model", "token"),
    [(10, "xl", b"R010\r"), (0, "xl", b"R000\r"), (10, "lv", b"R004\r"), (10, "hrlv", b"R0100\r"),
     (5000, "xl", b"R765\r"), (2000, "lv", b"R255\r")],
)  # fmt: skip
def test_the_ideal_sensor_sends_near_ranges_as_they_are(range_cm: int, model: str, token: bytes) -> None:
    assert serial_codec.encode_maxbotix(range_cm, model=model, floor=False) == token


def test_the_model_is_a_url_option_and_an_unknown_one_is_refused() -> None:
    _, target, options = parse_link_url("serial:maxbotix?model=hrlv&left=a&front=b&right=c&cmd=d")
    assert target == "maxbotix" and options["model"] == "hrlv"
    with pytest.raises(ValueError, match="xl, lv, hrlv"):
        open_link("serial:maxbotix?model=ez&left=a&front=b&right=c&cmd=d")


def test_an_lv_link_reads_inches_as_cm_through_ptys() -> None:
    masters, paths = zip(*(pty_pair() for _ in range(4)), strict=True)
    left, front, right, _ = masters
    url = "serial:maxbotix?model=lv&left={}&front={}&right={}&cmd={}".format(*paths)
    with open_link(url) as controller:
        assert controller.model == "lv"
        left.write(b"R007\r")
        front.write(b"R255\r")
        right.write(b"R300\r")
        for name in ("left", "front", "right"):
            wait_readable(controller.ports[name], 5)
        readings = controller.poll()
        assert SonarReading(Sonar.LEFT, 18) in readings  # 7 in: blocked (< 20 cm), as the sensor means
        assert SonarReading(Sonar.FRONT, 648) in readings  # nothing seen
        assert SonarReading(Sonar.RIGHT, RANGE_MAX_CM) in readings
        assert controller.events["range_invalid"] == 1
    for master in masters:
        master.close()
