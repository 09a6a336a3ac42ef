"""The link backends and the one URL scheme that opens them: :func:`open_link`.

Each ``--link`` URL names a backend (``serial:``, ``serial:maxbotix``, ``can:``, ``mavlink:``) and its options;
:data:`LINK_URLS_HELP` lists them (``python -m controller --help`` prints it) and docs/LINKS.md describes the wire
formats behind them. ``role="robot"`` opens the other end of the same wire (the bench and the tests use it).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Final
from urllib.parse import parse_qsl

from controller.codecs.mavlink_codec import GeoOrigin
from controller.codecs.serial_codec import DEFAULT_MAXBOTIX_MODEL, MAXBOTIX_MAX_CM, maxbotix_model
from controller.freshness import Freshness
from controller.keys import load_key
from controller.link import ROLES, Link, Role
from controller.links.can_link import CanLink
from controller.links.mavlink_link import MavlinkLink
from controller.links.serial_link import SONAR_PORTS, SerialFormat, SerialLink, pty_pair
from controller.security import Key

LINK_URLS_HELP: Final = """\
Link URLs (``--link``)::

    | URL                                                      | link                                                |
    |----------------------------------------------------------|-----------------------------------------------------|
    | serial:<port-or-url>[?baud=115200]                       | one serial port, binary frames both ways (CRC-16);  |
    |                                                          | anything pyserial opens: /dev/ttyUSB0, a pty path,  |
    |                                                          | loop://, socket://host:port                         |
    | serial:maxbotix?left=<port>&front=<port>&right=<port>    | MaxBotix ASCII, one port per sonar (9600 baud),     |
    |   &cmd=<port>[&model=xl][&floor=CM][&baud=9600]          | and a command port: binary pose in, command out;    |
    |   [&cmd_baud=115200]                                     | default xl (cm); lv (inches); hrlv (4 digits, mm);  |
    |                                                          | floor: the model's (xl 20, lv 15, hrlv 30 cm)       |
    | can:<interface>:<channel>[?bitrate=500000]               | python-can can.Bus(interface, channel, bitrate);    |
    |                                                          | frames of controller/pqlf.dbc (virtual by default)  |
    | mavlink:<pymavlink-url>[?sysid=1&compid=191&peer=1       | pymavlink mavlink_connection(url), MAVLink 2;       |
    |   &baud=115200&position={local,global}&origin=LAT,LON]   | accepts only system id <peer>                       |

Examples::

    serial:/dev/ttyUSB0
    serial:/dev/pts/5?baud=57600
    serial:maxbotix?left=/dev/ttyUSB0&front=/dev/ttyUSB1&right=/dev/ttyUSB2&cmd=/dev/ttyUSB3
    serial:maxbotix?model=lv&left=/dev/ttyUSB0&front=/dev/ttyUSB1&right=/dev/ttyUSB2&cmd=/dev/ttyUSB3
    can:virtual:bench
    can:socketcan:can0?bitrate=250000
    mavlink:udpin:127.0.0.1:14551
    mavlink:udpout:127.0.0.1:14551                 (role="robot": the other end of the one above)
    mavlink:/dev/ttyACM0?baud=57600&position=global&origin=47.397742,8.545594

Options after the last ``?`` are pqlf's; a pyserial URL with a query of its own keeps
it when none of its keys is one of ours (``serial:loop://?logging=debug``). Keyword
arguments of :func:`open_link` override the URL's options. ``role="robot"`` opens the
other end of the same wire: it sends sensor frames and receives commands (the HIL
bench and the tests use it). MAVLink ids: the controller defaults to system 1,
component 191 (onboard computer), the robot to system 1, component 1; each end accepts
messages from system ``peer`` (default 1) only and counts the rest as
``"foreign_sysid"``. ``position=global`` takes GLOBAL_POSITION_INT about ``origin``
(default: the first fix) instead of LOCAL_POSITION_NED; ``heartbeat_every=10`` sets the
HEARTBEAT rate in outputs (10 = 1 Hz at 100 ms).

MaxBotix sonars report anything nearer than their floor as the floor (XL 20 cm, LV 6 in =
15 cm, HRLV 300 mm = 30 cm), so a reading at or below the floor means "this near or nearer"
and the controller takes it as 0 cm: blocked. ``floor=CM`` overrides the model's (``floor=0``:
an ideal sensor); the controller's ``--sonar-floor-cm`` overrides both.

MAVLink over UDP talks to one address (:mod:`controller.links.udp_peer`): ``udpout`` to its
destination; ``udpin`` to the first address a message from system ``peer`` came from, until
that address has been silent for 30 polls (3 s). Datagrams from any other address are
dropped unparsed and counted as the event ``"foreign_address"``; nothing is sent to them.

Ranges (``ValueError`` outside them): ``sysid``, ``compid``, ``peer`` 1..255; ``baud``,
``cmd_baud``, ``bitrate`` positive; ``heartbeat_every`` ≥ 1; ``floor`` 0..764; a UDP/TCP port 0..65535.
"""
"""The URL scheme, its options and their ranges, as ``--help`` prints them."""

__all__ = ["CanLink", "MavlinkLink", "SerialLink", "open_link", "parse_link_url", "pty_pair"]

SCHEMES: Final = ("serial", "can", "mavlink")
_SECURITY_KEYS: Final = frozenset({"key", "fv"})
"""Every scheme's: ``key=FILE`` secures the link, ``fv=FILE|memory`` keeps its freshness values."""
_SERIAL_KEYS: Final = frozenset({"format", "baud", "cmd_baud", *_SECURITY_KEYS})
_MAXBOTIX_KEYS: Final = frozenset(
    {"baud", "cmd_baud", *SONAR_PORTS, "cmd", "model", "floor", "unauthenticated_sonars", *_SECURITY_KEYS}
)
_CAN_KEYS: Final = frozenset({"bitrate", *_SECURITY_KEYS})
_MAVLINK_KEYS: Final = frozenset(
    {"sysid", "compid", "peer", "baud", "position", "origin", "heartbeat_every", *_SECURITY_KEYS}
)
FV_MEMORY: Final = "memory"
_INT_KEYS: Final = frozenset({"baud", "cmd_baud", "bitrate", "sysid", "compid", "peer", "heartbeat_every", "floor"})
_INT_RANGES: Final = {
    "baud": (1, 100_000_000),
    "cmd_baud": (1, 100_000_000),
    "bitrate": (1, 10_000_000),
    "sysid": (1, 255),
    "compid": (1, 255),
    "peer": (1, 255),
    "heartbeat_every": (1, 1_000_000),
    "floor": (0, MAXBOTIX_MAX_CM - 1),
}
"""Inclusive ranges of the integer options (MAVLink ids are one byte, 0 meaning "all" is not an id)."""
_MAVLINK_NET: Final = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")
"""pymavlink URL prefixes followed by HOST:PORT."""


def _split_query(rest: str, known: frozenset[str], keep_foreign: bool) -> tuple[str, dict[str, str]]:
    """``rest`` without its pqlf query, and the query; raises ``ValueError`` for unknown keys."""
    head, sep, query = rest.rpartition("?")
    if not sep:
        return rest, {}
    pairs = parse_qsl(query, keep_blank_values=True)
    keys = {key for key, _ in pairs}
    if keep_foreign and keys and not keys & known:
        return rest, {}
    unknown = keys - known
    if unknown or (query and not pairs):
        raise ValueError(f"unknown option(s) {sorted(unknown) or [query]} in link URL; known: {sorted(known)}")
    return head, dict(pairs)


def _typed(options: Mapping[str, Any]) -> dict[str, Any]:
    """Integer options as ints; raises ``ValueError`` for one that is not."""
    typed: dict[str, Any] = {}
    for key, value in options.items():
        if key in _INT_KEYS and isinstance(value, str):
            try:
                typed[key] = int(value, 0)
            except ValueError:
                raise ValueError(f"option {key}={value!r} must be an integer") from None
        else:
            typed[key] = value
    return typed


def _check_ranges(options: Mapping[str, Any]) -> None:
    """Raise ``ValueError`` for an integer option outside its range (see :data:`_INT_RANGES`)."""
    for key, (low, high) in _INT_RANGES.items():
        value = options.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high):
            raise ValueError(f"option {key}={value!r} must be an integer in {low}..{high}")


def _check_mavlink_target(target: str) -> None:
    """Raise ``ValueError`` when a network pymavlink URL has no HOST:PORT with a port in 0..65535."""
    prefix = next((p for p in _MAVLINK_NET if target.startswith(p)), None)
    if prefix is None:
        return
    host, sep, port = target[len(prefix) :].rpartition(":")
    if not (sep and host and port.isdigit() and int(port) <= 65535):
        raise ValueError(f"MAVLink URL {target!r} needs {prefix}HOST:PORT with a port in 0..65535")


def parse_link_url(url: str) -> tuple[str, str, dict[str, Any]]:
    """``(scheme, target, options)`` of a link URL; raises ``ValueError`` when it is malformed.

    ``target`` is the serial port or pyserial URL (``"maxbotix"`` for the MaxBotix
    wiring), ``"<interface>:<channel>"`` for CAN, the pymavlink URL for MAVLink.
    """
    scheme, sep, rest = url.partition(":")
    if not sep or scheme not in SCHEMES or not rest:
        raise ValueError(f"link URL must start with one of {', '.join(s + ':' for s in SCHEMES)}; got {url!r}")
    if scheme == "serial":
        maxbotix = rest == "maxbotix" or rest.startswith("maxbotix?")
        known = _MAXBOTIX_KEYS if maxbotix else _SERIAL_KEYS
        target, options = _split_query(rest, known, keep_foreign="://" in rest and not maxbotix)
    elif scheme == "can":
        target, options = _split_query(rest, _CAN_KEYS, keep_foreign=False)
        interface, sep, channel = target.partition(":")
        if not (sep and interface and channel):
            raise ValueError(f"CAN URL must be can:<interface>:<channel>, got {url!r}")
    else:
        target, options = _split_query(rest, _MAVLINK_KEYS, keep_foreign=False)
        _check_mavlink_target(target)
    if not target:
        raise ValueError(f"link URL {url!r} names no port")
    typed = _typed(options)
    _check_ranges(typed)
    return scheme, target, typed


def _origin(value: Any) -> GeoOrigin | None:
    if value is None or isinstance(value, GeoOrigin):
        return value
    lat, _, lon = str(value).partition(",")
    try:
        return GeoOrigin(float(lat), float(lon))
    except ValueError:
        raise ValueError(f"origin must be LAT,LON in degrees, got {value!r}") from None


def _open_serial(target: str, role: Role, options: dict[str, Any]) -> SerialLink:
    baud, cmd_baud = options.pop("baud", None), options.pop("cmd_baud", 115200)
    security, allowed = _security(options, role), _allowed_sonars(options)
    if target == "maxbotix":
        ports = {name: options.pop(name, None) for name in (*SONAR_PORTS, "cmd")}
        missing = [name for name, port in ports.items() if not port]
        if missing:
            raise ValueError(f"serial:maxbotix needs ports {missing}")
        fmt: SerialFormat = "maxbotix"
        urls = {name: str(port) for name, port in ports.items()}
        model = str(options.pop("model", DEFAULT_MAXBOTIX_MODEL))
        maxbotix_model(model)  # an unknown model: ValueError naming the choices
        floor = options.pop("floor", None)
    else:
        if options.pop("format", "binary") != "binary":
            raise ValueError("format=maxbotix needs serial:maxbotix?left=..&front=..&right=..&cmd=..")
        fmt, model, floor = "binary", DEFAULT_MAXBOTIX_MODEL, None
        urls = {"main": target}
    if options:
        raise ValueError(f"unknown serial option(s) {sorted(options)}")
    return SerialLink.open(
        urls, fmt, role, baud=baud, cmd_baud=cmd_baud, model=model, floor_cm=floor, **security, **allowed
    )


def _allowed_sonars(options: dict[str, Any]) -> dict[str, Any]:
    value = options.pop("unauthenticated_sonars", None)
    if value is None:
        return {}
    if value is True or value == "allow":
        return {"unauthenticated_sonars": True}
    raise ValueError(f"unauthenticated_sonars takes the one value 'allow', got {value!r}")


def _key_and_fv(options: dict[str, Any], role: Role) -> tuple[Key | None, str | None]:
    """The link key and the freshness file (None: in memory) from the ``key`` and ``fv`` options.

    ``key`` is a key file (read by :func:`~controller.keys.load_key`) or a :class:`Key`; ``fv`` a file, or
    ``memory`` (the default for a key not read from a file); a key file's default is ``KEYFILE.fv-ROLE``.
    Raises ``ValueError`` for ``fv`` without a key, :class:`~controller.errors.KeyFileError` or
    ``OSError`` for a key file that cannot be used.
    """
    key, fv = options.pop("key", None), options.pop("fv", None)
    if key is None:
        if fv is not None:
            raise ValueError("fv= keeps a secured link's freshness values: it needs key=FILE")
        return None, None
    if not isinstance(key, Key):
        key = load_key(str(key))
    if fv is None:  # beside the key file; a key made in memory (whatever its name) keeps them in memory
        fv = f"{key.source}.fv-{role}" if Path(key.source).is_file() else FV_MEMORY
    return key, None if fv == FV_MEMORY else str(fv)


def _security(options: dict[str, Any], role: Role) -> dict[str, Any]:
    """The ``key`` and ``freshness`` keywords of a CAN or serial link (see :func:`_key_and_fv`)."""
    key, fv = _key_and_fv(options, role)
    return {} if key is None else {"key": key, "freshness": Freshness(fv)}


def _open_can(target: str, role: Role, options: dict[str, Any]) -> CanLink:
    interface, _, channel = target.partition(":")
    bitrate = options.pop("bitrate", 500_000)
    security = _security(options, role)
    return CanLink.open(interface, channel, bitrate, role, **security, **options)


def _open_mavlink(target: str, role: Role, options: dict[str, Any]) -> MavlinkLink:
    key, fv = _key_and_fv(options, role)
    if key is not None:
        options["key"] = key
        options.setdefault("freshness", None if fv is None else Path(fv))  # a keyword given wins over fv=
    if "origin" in options:
        options["origin"] = _origin(options["origin"])
    return MavlinkLink.open(target, role, **options)


def open_link(url: str, role: Role = "controller", **options: Any) -> Link[Any]:
    """Open the link ``url`` names (see the module docstring) as ``role``.

    ``options`` override the URL's query (same names; values already typed, e.g.
    ``sysid=2``, ``bitrate=250000``; for CAN, any further ``can.Bus`` keyword).
    Raises ``ValueError`` for a malformed URL or option and
    :class:`~controller.errors.LinkError` when the port, bus or connection cannot be opened.
    """
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    scheme, target, parsed = parse_link_url(url)
    merged = {**parsed, **options}
    _check_ranges(merged)
    if scheme == "serial":
        return _open_serial(target, role, merged)
    if scheme == "can":
        return _open_can(target, role, merged)
    return _open_mavlink(target, role, merged)
