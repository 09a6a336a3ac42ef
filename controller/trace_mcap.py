"""The per-tick trace as MCAP (``--trace run.mcap``), for Foxglove and the ``mcap`` tools.

Channels (every message JSON, every schema a JSON Schema):

* ``/pqlf/tick`` (``pqlf.TraceTick``): one message per tick, byte for byte the JSONL trace's tick record
  (:func:`controller.trace.record_to_json`): the state, the decision, the command, the sensors and their ages.
* ``/pqlf/frames`` (``pqlf.RawFrame``): every raw unit the link received or sent on that tick.
* ``/pqlf/pose`` (``foxglove.PoseInFrame``): the robot's pose as the controller knows it, in frame ``world``
  (x east, y north, z up: the 3D panel's convention), on every tick with a position and a heading.
* ``/pqlf/path`` (``foxglove.SceneUpdate``): that pose's path so far as one line, every :data:`PATH_EVERY_TICKS`
  ticks and on the last one (the latest message holds the whole path, so the 3D panel shows it after a seek).

The header (schema, version, deterministic) is an MCAP metadata record named ``pqlf-trace``. Log and publish
times are the tick's ``t_ns`` (the injected clock), so a lockstep run gives byte-identical files.

Written safely in place: every :meth:`McapTraceWriter.flush` ends the chunk in progress and flushes the
stream, so a crash leaves the header and every chunk flushed so far (the JSONL trace's guarantee: every
record up to the last flush); :func:`read_mcap_trace` reads such a file without its summary, and
``mcap recover`` rewrites it indexed. :meth:`McapTraceWriter.finish` writes the summary (indexes, statistics).
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Iterable, Sequence
from typing import IO, Any, Final

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

TICK_TOPIC: Final = "/pqlf/tick"
FRAMES_TOPIC: Final = "/pqlf/frames"
POSE_TOPIC: Final = "/pqlf/pose"
PATH_TOPIC: Final = "/pqlf/path"
HEADER_NAME: Final = "pqlf-trace"
"""The metadata record that carries the trace header."""
WORLD_FRAME: Final = "world"
PATH_EVERY_TICKS: Final = 10
"""Ticks between two path messages (1 s at 100 ms)."""
PROFILE: Final = ""
"""No MCAP profile: the messages are plain JSON."""

# --- schemas --------------------------------------------------------------------------------------

_INT_OR_NULL: Final = {"type": ["integer", "null"]}
_FINITE_OR_WORD: Final = {"oneOf": [{"type": "number"}, {"type": "string", "enum": ["nan", "inf", "-inf"]}]}
"""A float as the trace writes it: a number, or "nan" / "inf" / "-inf" (the JSON stays strict)."""
_FLOAT_OR_NULL: Final = {"oneOf": [*_FINITE_OR_WORD["oneOf"], {"type": "null"}]}


def _object(properties: dict[str, Any], optional: Sequence[str] = ()) -> dict[str, Any]:
    required = [name for name in properties if name not in optional]
    return {"type": "object", "properties": properties, "required": required, "additionalProperties": False}


TICK_SCHEMA: Final = {
    "title": "pqlf.TraceTick",
    "description": "One controller tick: what it saw, decided and sent (the JSONL trace's record)",
    **_object(
        {
            "tick": {"type": "integer", "minimum": 0},
            "t_ns": {"type": "integer"},
            "inputs": _object(
                {
                    "ranges_cm": {"type": "array", "items": _INT_OR_NULL, "minItems": 3, "maxItems": 3},
                    "position_ne_m": {
                        "oneOf": [
                            {"type": "array", "items": _FLOAT_OR_NULL, "minItems": 2, "maxItems": 2},
                            {"type": "null"},
                        ]
                    },
                    "heading_rad": _FLOAT_OR_NULL,
                    "ages": _object({name: _INT_OR_NULL for name in ("left", "front", "right", "position", "heading")}),
                }
            ),
            "decision": _object(
                {
                    "policy_class": {"type": "integer"},
                    "class_id": {"type": "integer"},
                    "mode": {"type": ["string", "integer"]},
                    "reason": {"type": "string"},
                    "distance_m": _FINITE_OR_WORD,
                    "bearing_rad": _FINITE_OR_WORD,
                }
            ),
            "command": _object(
                {"steering_deg": _FINITE_OR_WORD, "speed_mps": _FINITE_OR_WORD, "sent": {"type": "boolean"}}
            ),
            "timing": _object({"compute_ns": _INT_OR_NULL}),
        },
        optional=("timing",),
    ),
}

FRAME_SCHEMA: Final = {
    "title": "pqlf.RawFrame",
    "description": "One raw unit the controller's link received (rx) or sent (tx) on a tick",
    **_object(
        {
            "tick": {"type": "integer", "minimum": 0},
            "direction": {"type": "string", "enum": ["rx", "tx"]},
            "kind": {"type": "string", "enum": ["can", "mavlink", "serial", "bytes", "object"]},
            "id": {"type": "integer", "description": "CAN arbitration id"},
            "extended": {"type": "boolean", "description": "CAN: 29-bit id"},
            "port": {"type": "string", "description": "serial: the port the unit came in on or went out of"},
            "type": {"type": "string", "description": "MAVLink message name, or the Python type of an object"},
            "data": {"type": "string", "description": "the unit's bytes as hex"},
            "text": {"type": "string", "description": "an object that is not bytes (a decoded reading, an error)"},
        },
        optional=("id", "extended", "port", "type", "data", "text"),
    ),
}

_TIME: Final = _object(
    {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}
)
_VECTOR3: Final = {"title": "foxglove.Vector3", **_object({axis: {"type": "number"} for axis in "xyz"})}
_QUATERNION: Final = {"title": "foxglove.Quaternion", **_object({axis: {"type": "number"} for axis in "xyzw"})}
_POSE: Final = {"title": "foxglove.Pose", **_object({"position": _VECTOR3, "orientation": _QUATERNION})}
_COLOR: Final = {
    "title": "foxglove.Color",
    **_object({c: {"type": "number", "minimum": 0, "maximum": 1} for c in "rgba"}),
}

POSE_SCHEMA: Final = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    **_object({"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}),
}

_CUBE: Final = {"title": "foxglove.CubePrimitive", **_object({"pose": _POSE, "size": _VECTOR3, "color": _COLOR})}
_CYLINDER: Final = {
    "title": "foxglove.CylinderPrimitive",
    **_object(
        {
            "pose": _POSE,
            "size": _VECTOR3,
            "bottom_scale": {"type": "number"},
            "top_scale": {"type": "number"},
            "color": _COLOR,
        }
    ),
}
_LINE: Final = {
    "title": "foxglove.LinePrimitive",
    **_object(
        {
            "type": {"type": "integer", "enum": [0, 1, 2], "description": "0 line strip, 1 loop, 2 list"},
            "pose": _POSE,
            "thickness": {"type": "number", "minimum": 0},
            "scale_invariant": {"type": "boolean"},
            "points": {"type": "array", "items": _VECTOR3},
            "color": _COLOR,
            "colors": {"type": "array", "items": _COLOR},
            "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}},
        }
    ),
}
_PRIMITIVES: Final = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
_ENTITY: Final = {
    "title": "foxglove.SceneEntity",
    **_object(
        {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "id": {"type": "string"},
            "lifetime": _TIME,
            "frame_locked": {"type": "boolean"},
            "metadata": {"type": "array", "items": _object({"key": {"type": "string"}, "value": {"type": "string"}})},
            **{
                name: {"type": "array", "items": {"cubes": _CUBE, "cylinders": _CYLINDER, "lines": _LINE}.get(name, {})}
                for name in _PRIMITIVES
            },
        }
    ),
}
SCENE_UPDATE_SCHEMA: Final = {
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities displayed in a 3D scene",
    **_object(
        {
            "deletions": {
                "type": "array",
                "items": _object({"timestamp": _TIME, "type": {"type": "integer"}, "id": {"type": "string"}}),
            },
            "entities": {"type": "array", "items": _ENTITY},
        }
    ),
}

# --- Foxglove messages ----------------------------------------------------------------------------


def stamp(t_ns: int) -> dict[str, int]:
    """A Foxglove time (sec, nsec) of ``t_ns`` nanoseconds (a clock before 0 counts from 0)."""
    sec, nsec = divmod(max(t_ns, 0), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def enu_pose(north_m: float, east_m: float, heading_rad: float, up_m: float = 0.0) -> dict[str, Any]:
    """A Foxglove pose from north/east and a heading clockwise from north: x east, y north, yaw counter-clockwise
    from x (yaw = π/2 − heading)."""
    half_yaw = (math.pi / 2 - heading_rad) / 2
    return {
        "position": {"x": east_m, "y": north_m, "z": up_m},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half_yaw), "w": math.cos(half_yaw)},
    }


def pose_in_frame(t_ns: int, north_m: float, east_m: float, heading_rad: float) -> dict[str, Any]:
    """A ``foxglove.PoseInFrame`` in :data:`WORLD_FRAME`."""
    return {"timestamp": stamp(t_ns), "frame_id": WORLD_FRAME, "pose": enu_pose(north_m, east_m, heading_rad)}


def color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def scene_entity(t_ns: int, entity_id: str, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.SceneEntity`` in :data:`WORLD_FRAME` that stays until replaced (lifetime 0)."""
    entity: dict[str, Any] = {
        "timestamp": stamp(t_ns),
        "frame_id": WORLD_FRAME,
        "id": entity_id,
        "lifetime": stamp(0),
        "frame_locked": False,
        "metadata": [],
    }
    entity.update({name: primitives.get(name, []) for name in _PRIMITIVES})
    return entity


def line_strip(points_ne: Iterable[tuple[float, float]], rgba: dict[str, float], up_m: float = 0.0) -> dict[str, Any]:
    """A ``foxglove.LinePrimitive`` strip through (north, east) points."""
    return {
        "type": 0,
        "pose": enu_pose(0.0, 0.0, math.pi / 2),
        "thickness": 0.04,
        "scale_invariant": False,
        "points": [{"x": east, "y": north, "z": up_m} for north, east in points_ne],
        "color": rgba,
        "colors": [],
        "indices": [],
    }


def scene_update(entities: list[dict[str, Any]]) -> dict[str, Any]:
    return {"deletions": [], "entities": entities}


# --- raw frames -----------------------------------------------------------------------------------


def describe_raw(tick: int, direction: str, raw: Any) -> dict[str, Any]:
    """A ``pqlf.RawFrame`` for one raw unit of any link: a python-can message, a pymavlink message, a serial
    chunk (port + bytes, or what its deframer made of them), bytes, or another object (a reading on an in-memory
    link)."""
    out: dict[str, Any] = {"tick": tick, "direction": direction}
    if hasattr(raw, "arbitration_id"):  # python-can
        out.update(
            kind="can", id=int(raw.arbitration_id), extended=bool(raw.is_extended_id), data=bytes(raw.data).hex()
        )
    elif hasattr(raw, "get_msgbuf"):  # pymavlink
        out.update(kind="mavlink", type=str(raw.get_type()), data=bytes(raw.get_msgbuf()).hex())
    elif hasattr(raw, "port") and hasattr(raw, "data"):  # the serial link's Chunk
        out.update(kind="serial", port=str(raw.port))
        data = raw.data
        out.update(data=data.hex()) if isinstance(data, bytes | bytearray) else out.update(text=_text(data))
    elif isinstance(raw, bytes | bytearray):
        out.update(kind="bytes", data=bytes(raw).hex())
    else:
        out.update(kind="object", type=type(raw).__name__, text=_text(raw))
    return out


def _text(value: object) -> str:
    return f"{type(value).__name__}: {value}" if isinstance(value, Exception) else repr(value)


# --- writing --------------------------------------------------------------------------------------


def _json_bytes(value: Any) -> bytes:
    return json.dumps(value, allow_nan=False, separators=(",", ":")).encode("utf-8")


class McapTraceWriter:
    """The MCAP side of :class:`controller.trace.Trace`: channels, header, messages, flush, summary.

    ``stream`` is a binary stream opened for writing (not closed here). Raises ``OSError`` when the
    header cannot be written.
    """

    def __init__(self, stream: IO[bytes], header: dict[str, Any]) -> None:
        self._stream = stream
        self._writer = Writer(stream, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=f"pqlf-trace/{header['version']} {LIBRARY_IDENTIFIER}")
        self._writer.add_metadata(HEADER_NAME, {key: json.dumps(value) for key, value in header.items()})
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self.add_channel(TICK_TOPIC, TICK_SCHEMA)
        self.add_channel(FRAMES_TOPIC, FRAME_SCHEMA)
        self.add_channel(POSE_TOPIC, POSE_SCHEMA)
        self.add_channel(PATH_TOPIC, SCENE_UPDATE_SCHEMA)
        self._path: list[tuple[float, float]] = []
        self._last_pose_ns: int | None = None
        self.flush()

    def add_channel(self, topic: str, schema: dict[str, Any]) -> None:
        """A JSON channel on ``topic`` whose schema is named by the schema's title (the bench adds its own)."""
        if topic in self._channels:
            raise ValueError(f"MCAP trace: channel {topic} exists")
        schema_id = self._writer.register_schema(schema["title"], "jsonschema", _json_bytes(schema))
        self._channels[topic] = channel = self._writer.register_channel(topic, "json", schema_id)
        self._sequence[channel] = 0

    def write(self, topic: str, t_ns: int, message: dict[str, Any] | bytes) -> None:
        """One message on ``topic`` logged and published at ``t_ns`` (bytes: JSON already encoded)."""
        channel = self._channels[topic]
        data = message if isinstance(message, bytes) else _json_bytes(message)
        sequence = self._sequence[channel] = self._sequence[channel] + 1
        log_time = max(t_ns, 0)
        self._writer.add_message(channel, log_time, data, log_time, sequence)

    def write_tick(
        self,
        tick_json: str,
        tick: int,
        t_ns: int,
        pose: tuple[float, float, float] | None,
        frames: Sequence[tuple[str, object]],
    ) -> None:
        """A tick: its raw frames, its record (``tick_json``: the JSONL line), and the controller's pose."""
        for direction, raw in frames:
            self.write(FRAMES_TOPIC, t_ns, describe_raw(tick, direction, raw))
        self.write(TICK_TOPIC, t_ns, tick_json.rstrip("\n").encode("utf-8"))
        if pose is None or not all(math.isfinite(v) for v in pose):
            return
        self.write(POSE_TOPIC, t_ns, pose_in_frame(t_ns, *pose))
        self._path.append((pose[0], pose[1]))
        self._last_pose_ns = t_ns
        if tick % PATH_EVERY_TICKS == 0:
            self._write_path(t_ns)

    def _write_path(self, t_ns: int) -> None:
        line = line_strip(self._path, color(0.1, 0.5, 1.0))
        self.write(PATH_TOPIC, t_ns, scene_update([scene_entity(t_ns, "controller-path", lines=[line])]))

    def flush(self) -> None:
        """End the chunk in progress and flush the stream: what was written survives a crash."""
        self._writer.flush()

    def finish(self) -> None:
        """The last path, then the summary and footer (the stream stays open)."""
        if self._last_pose_ns is not None:
            self._write_path(self._last_pose_ns)
        self._writer.finish()
        self._stream.flush()


# --- reading --------------------------------------------------------------------------------------


class McapTrace:
    """An MCAP trace read back: the header (from its metadata), the tick records as JSON, and whether the file
    was finished (False: cut short, e.g. by a crash; read up to its last complete chunk)."""

    def __init__(self, header: dict[str, Any] | None, ticks: list[dict[str, Any]], complete: bool) -> None:
        self.header, self.ticks, self.complete = header, ticks, complete


def read_mcap_trace(stream: IO[bytes]) -> McapTrace:
    """The header and tick records of an MCAP trace, in file order (the order they were written).

    Reads the file front to back (checking every chunk's CRC), so a file a crash cut short reads up to its
    last complete record (``complete`` False). Raises ``ValueError`` when it is not an MCAP file, or when it is
    cut short or damaged before any record.
    """
    metadata: list[Metadata] = []
    channels: dict[int, Channel] = {}
    ticks: list[dict[str, Any]] = []
    complete = False
    try:
        for record in StreamReader(stream, validate_crcs=True).records:
            if isinstance(record, Message) and channels[record.channel_id].topic == TICK_TOPIC:
                ticks.append(_tick(record))
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Metadata):
                metadata.append(record)
            elif isinstance(record, Footer):
                complete = True
    except (McapError, CRCValidationError, EOFError, struct.error, zstandard.ZstdError) as error:  # cut short, damaged
        if not metadata:
            raise ValueError(f"not an MCAP trace ({type(error).__name__}: {error})") from error
    return McapTrace(_header(metadata), ticks, complete)


def _header(metadata: Iterable[Metadata]) -> dict[str, Any] | None:
    for record in metadata:
        if record.name == HEADER_NAME:
            return {key: json.loads(value) for key, value in record.metadata.items()}
    return None


def _tick(message: Message) -> dict[str, Any]:
    value = json.loads(message.data)
    if not isinstance(value, dict):
        raise ValueError(f"a {TICK_TOPIC} message is not a JSON object")
    return value
