"""The one link URL scheme (``controller.links``): parsing, options, and what it refuses."""

from __future__ import annotations

import pytest

from controller.links import open_link, parse_link_url


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("serial:/dev/ttyUSB0", ("serial", "/dev/ttyUSB0", {})),
        ("serial:/dev/pts/5?baud=57600", ("serial", "/dev/pts/5", {"baud": 57600})),
        ("serial:loop://", ("serial", "loop://", {})),
        ("serial:loop://?logging=debug", ("serial", "loop://?logging=debug", {})),
        ("serial:socket://127.0.0.1:7000?baud=9600", ("serial", "socket://127.0.0.1:7000", {"baud": 9600})),
        (
            "serial:maxbotix?left=/dev/a&front=/dev/b&right=/dev/c&cmd=/dev/d&baud=9600",
            (
                "serial",
                "maxbotix",
                {"left": "/dev/a", "front": "/dev/b", "right": "/dev/c", "cmd": "/dev/d", "baud": 9600},
            ),
        ),
        ("can:virtual:bench", ("can", "virtual:bench", {})),
        ("can:socketcan:can0?bitrate=250000", ("can", "socketcan:can0", {"bitrate": 250000})),
        ("can:slcan:/dev/ttyACM0@115200", ("can", "slcan:/dev/ttyACM0@115200", {})),
        ("mavlink:udpin:127.0.0.1:14551", ("mavlink", "udpin:127.0.0.1:14551", {})),
        ("mavlink:udpin:127.0.0.1:14551?sysid=2&peer=1", ("mavlink", "udpin:127.0.0.1:14551", {"sysid": 2, "peer": 1})),
        ("mavlink:/dev/ttyACM0?baud=57600", ("mavlink", "/dev/ttyACM0", {"baud": 57600})),
    ],
)
def test_documented_urls_parse(url, expected):
    assert parse_link_url(url) == expected


@pytest.mark.parametrize(
    "url",
    [
        "",
        "usb:/dev/ttyUSB0",
        "serial:",
        "serial:/dev/ttyUSB0?fromat=binary",
        "serial:/dev/ttyUSB0?baud=fast",
        "can:virtual",
        "can:virtual:bench?bogus=1",
        "mavlink:udpin:127.0.0.1:14551?sysid=x",
    ],
)
def test_malformed_urls_are_value_errors(url):
    with pytest.raises(ValueError):
        parse_link_url(url)


def test_open_link_checks_what_the_parser_cannot():
    with pytest.raises(ValueError):
        open_link("serial:maxbotix?left=/dev/a")  # ports missing
    with pytest.raises(ValueError):
        open_link("serial:/dev/ttyUSB0?format=maxbotix")
    with pytest.raises(ValueError):
        open_link("can:virtual:x", role="plant")


def test_keyword_options_override_the_url():
    with open_link("can:virtual:url-override?bitrate=125000", bitrate=250000) as link:
        assert link.role == "controller"
    with open_link("serial:loop://", "robot") as link:
        assert link.role == "robot"
