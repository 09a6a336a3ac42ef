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
        "mavlink:udpin:127.0.0.1:70000",
        "mavlink:udpout:127.0.0.1",
        "mavlink:tcp:localhost:-1",
        "mavlink:udpin:127.0.0.1:14551?sysid=300",
        "mavlink:udpin:127.0.0.1:14551?sysid=0",
        "mavlink:udpin:127.0.0.1:14551?peer=256",
        "mavlink:udpin:127.0.0.1:14551?compid=-1",
        "mavlink:udpin:127.0.0.1:14551?heartbeat_every=0",
        "mavlink:/dev/ttyACM0?baud=0",
        "serial:/dev/ttyUSB0?baud=-9600",
        "can:socketcan:can0?bitrate=0",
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


def test_keyword_options_are_range_checked_too():
    with pytest.raises(ValueError, match="sysid"):
        open_link("mavlink:udpin:127.0.0.1:0", sysid=300)


def test_a_bad_link_url_is_one_line_and_exit_2(tmp_path):
    import subprocess
    import sys

    for url in ("mavlink:udpin:127.0.0.1:70000", "mavlink:udpin:127.0.0.1:0?sysid=300"):
        done = subprocess.run(
            [sys.executable, "-m", "controller", "--link", url, "--goal", "1,1", "--policy", "table"],
            capture_output=True,
            text=True,
            timeout=20,
            cwd=tmp_path,
        )
        assert done.returncode == 2, done.stderr
        assert "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert ("70000" if "70000" in url else "sysid") in done.stderr
