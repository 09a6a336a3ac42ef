"""pqlf_step_serial ≡ the Python Controller over the binary serial link: identical bytes out."""

from __future__ import annotations

import random
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.codecs import serial_codec as codec
from controller.firmware import REJECT_REASONS
from controller.loop import ControllerConfig
from hil.firmware.oracle import random_config, run_oracle
from hil.firmware.serial_oracle import PythonSerialStep, compare_serial, serial_run, serial_traffic

SERIAL_REASONS = {"checksum", "unexpected_type", "range", "garbage", "truncated", "length", "unknown_type", "field"}


def test_seeded_faulty_serial_traffic_is_byte_identical(library: Path) -> None:
    result = run_oracle(20_000, seed=2, library=library, run=serial_run, name="serial")
    assert result.differing_bytes == 0, result.first_difference
    assert SERIAL_REASONS | {"seq_repeat", "seq_backwards"} <= set(result.rejected) <= set(REJECT_REASONS)


def test_every_mode_occurs_over_serial() -> None:
    rng = random.Random(3)
    modes: set[int] = set()
    for _ in range(12):  # seeded configurations until every mode has occurred
        config = random_config(rng)
        model = PythonSerialStep(config)
        for tick, data in enumerate(serial_traffic(rng, config, 1500)):
            modes.add(model.step(data, tick)[5])  # the COMMAND payload's mode byte
        if modes == {0, 1, 2, 3}:
            break
    assert modes == {0, 1, 2, 3}


def _frame() -> st.SearchStrategy[bytes]:
    sonar = st.builds(
        lambda r, seq: codec.build_frame(codec.FrameType.SONAR, seq, b"".join(v.to_bytes(2, "little") for v in r)),
        st.tuples(*[st.sampled_from((0, 19, 20, 21, 29, 30, 31, 300, 765, 766, 0xFFFF))] * 3),
        st.integers(0, 255),
    )
    pose = st.builds(
        lambda flags, north, east, heading, seq: codec.build_frame(
            codec.FrameType.POSE,
            seq,
            bytes([flags])
            + north.to_bytes(4, "little", signed=True)
            + east.to_bytes(4, "little", signed=True)
            + heading.to_bytes(2, "little", signed=True),
        ),
        st.sampled_from((1, 2, 3, 3, 0, 4)),
        st.integers(-(2**31), 2**31 - 1) | st.integers(-2000, 12000),
        st.integers(-2000, 12000),
        st.integers(-32768, 32767) | st.integers(-31416, 31416),
        st.integers(0, 255),
    )
    odd = st.builds(codec.build_frame, st.integers(0, 255), st.integers(0, 255), st.binary(max_size=16))
    return sonar | pose | odd


_CHUNK = _frame() | st.binary(max_size=30) | st.sampled_from((b"\xa5", b"\xa5\x5a", b"\x5a", b"\xa5\x5a\x40"))
_TICKS = st.lists(st.lists(_CHUNK, max_size=5).map(b"".join), min_size=1, max_size=40)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ticks=_TICKS, split=st.integers(0, 7), floor=st.sampled_from((0, 0, 20, 30)))
def test_any_byte_stream_is_byte_identical(library: Path, ticks: list[bytes], split: int, floor: int) -> None:
    """Any bytes, cut anywhere: frames split across ticks, merged, interleaved with garbage; with and without
    a sonar floor."""
    stream = b"".join(ticks)
    if split:  # re-cut the whole stream into pieces of `split` bytes, with silent ticks between
        ticks = [stream[i : i + split] for i in range(0, len(stream), split)] + [b""]
    config = ControllerConfig(goal_ne=(5.0, 5.0), workspace_ne_m=(-1.0, 11.0, -1.0, 11.0), arrival_radius_m=2.0,
                              sonar_floor_cm=floor)  # fmt: skip
    result = compare_serial(ticks, config, library)
    assert result.differing_bytes == 0, result.first_difference
