"""The equivalence oracle: the C controller step against the Python Controller, frame for frame.

Both get the same CAN frames each tick; their output frames (STEERING_CMD, CONTROLLER_STATUS) must
be byte-identical and their rejection counts equal. Inputs are seeded traffic of a simulated robot
(:func:`traffic`) with every kind of bad input mixed in — garbage bytes, truncated and overlong
frames, repeats, silence, counter jumps, reordering, delayed and replayed frames, position jumps,
out-of-range values with a valid CRC, foreign ids and flags — under varied configurations
(:func:`random_config`); the tests add hypothesis-made sequences and recorded bench traffic.

``python -m hil.firmware.oracle --ticks 1000000`` (``make sil-equivalence``) prints the ticks run
and the differing bytes, and exits 1 on any difference.
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Final

import can

from controller.codecs import can_codec
from controller.codecs.common import SensorBatch
from controller.files import write_json_atomic
from controller.firmware import FLAG_ERROR, FLAG_EXTENDED, FLAG_REMOTE, FirmwareStep, Frame, frame_of
from controller.link import ControllerStatus, Link
from controller.loop import Controller, ControllerConfig
from controller.messages import Reading, SteeringCommand
from controller.policies import Policy, TablePolicy
from export.controller_sil import build_library
from hil.firmware.compare import Comparison, Robot, RunFn, frames_difference, random_config
from hil.firmware.serial_oracle import serial_run
from hil.lockstep import run_lockstep
from hil.recording import read_log, sensor_frames_by_tick
from hil.trial import TrialSpec

SENSOR_NAMES: Final = can_codec.SENSOR_FRAMES
_IDS: Final = tuple(can_codec.frame_id(name) for name in (*SENSOR_NAMES, *can_codec.CONTROLLER_FRAMES))


class FrameLink(Link[Frame]):
    """An in-memory CAN link for the Python model: frames injected per tick, frames sent kept."""

    name = "can-memory"

    def __init__(self) -> None:
        super().__init__()
        self._decoder = can_codec.CanSensorDecoder(self.events, clock=self.poll_count)
        self.pending: list[Frame] = []
        self.sent_frames: list[tuple[int, bytes]] = []

    def _receive_raw(self) -> Iterable[Frame]:
        frames, self.pending = self.pending, []
        return frames

    def _decode(self, raw: Frame) -> list[Reading]:
        flags = raw.flags
        return self._decoder.decode(
            raw.arbitration_id,
            raw.data,
            is_extended=bool(flags & FLAG_EXTENDED),
            is_remote=bool(flags & FLAG_REMOTE),
            is_error=bool(flags & FLAG_ERROR),
        )

    def _encode_command(self, command: SteeringCommand) -> list[Frame]:
        return [Frame(*can_codec.encode_command(command))]

    def _encode_status(self, status: ControllerStatus) -> list[Frame]:
        return [Frame(*can_codec.encode_status(status))]

    def _send_raw(self, raw: Frame) -> None:
        self.sent_frames.append((raw.arbitration_id, bytes(raw.data)))


class PythonStep:
    """The model: a :class:`Controller` over a :class:`FrameLink`, one call per tick."""

    def __init__(self, config: ControllerConfig, policy: Policy | None = None) -> None:
        self.link = FrameLink()
        self.controller = Controller(self.link, policy or TablePolicy(config.threshold_cm), config)
        self._period = config.period_ns

    def step(self, frames: Sequence[Frame], tick: int) -> list[tuple[int, bytes]]:
        self.link.pending, self.link.sent_frames = list(frames), []
        self.controller.tick(tick * self._period)
        return self.link.sent_frames


def compare(
    ticks: Iterable[Sequence[Frame]], config: ControllerConfig, library: Path, policy: Policy | None = None
) -> Comparison:
    """Run both steps on ``ticks`` (one frame list per tick); counts the differing output bytes."""
    model, firmware = PythonStep(config, policy), FirmwareStep(library, config, use_kernel=policy is not None)
    result = Comparison()
    for tick, frames in enumerate(ticks):
        expected, got = model.step(frames, tick), firmware.step(frames, tick)
        result.ticks += 1
        result.frames += len(expected)
        differing = frames_difference(expected, got)
        if not differing and dict(model.link.rejected) != firmware.rejected:
            differing = 1
        if differing and result.first_difference is None:
            result.first_difference = f"tick {tick}: python {expected} {dict(model.link.rejected)}, " + (
                f"C {got} {firmware.rejected}; frames in {list(frames)}"
            )
        result.differing_bytes += differing
    result.rejected = firmware.rejected
    return result


# --- seeded traffic -------------------------------------------------------------------------------


def crafted(name: str, raw: dict[str, int], checksum_ok: bool = True) -> Frame:
    """A frame of DBC message ``name`` with any raw values, its CRC right (or not)."""
    spec = can_codec.frame(name)
    values = {signal: 0 for signal in spec.signals} | raw
    data = spec.pack(values)
    data[spec.checksum_byte] = spec.checksum(data) ^ (0 if checksum_ok else 0x5A)
    return Frame(spec.frame_id, bytes(data))


def _garbage(rng: random.Random) -> Frame:
    kind = rng.randrange(6)
    if kind == 0:
        return Frame(rng.randrange(0x800), rng.randbytes(rng.randrange(10)), rng.randrange(8))
    if kind == 1:
        return crafted("HEADING", {"Heading": rng.choice((-32768, 31417, 32767, -31417))}, True)
    if kind == 2:
        return crafted(rng.choice(can_codec.CONTROLLER_FRAMES), {"Mode": 1})
    if kind == 3:
        return crafted(rng.choice(SENSOR_NAMES), {"AliveCounter": rng.randrange(256)}, rng.random() < 0.7)
    if kind == 4:
        return Frame(rng.choice(_IDS), rng.randbytes(8))
    raw = {"North": rng.randrange(-(1 << 23), 1 << 23), "East": rng.choice((0, -(1 << 23), (1 << 23) - 1))}
    return crafted("POSITION", raw | {"AliveCounter": rng.randrange(256)})


def _mutate(rng: random.Random, frame: Frame) -> Frame:
    data = bytearray(frame.data)
    kind = rng.randrange(3)
    if kind == 0 and data:
        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    elif kind == 1:
        data = data[: rng.randrange(len(data) + 1)] if rng.random() < 0.7 else data + b"\x00"
    else:
        return frame._replace(flags=rng.choice((FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR)))
    return frame._replace(data=bytes(data))


def traffic(
    rng: random.Random, config: ControllerConfig, ticks: int, fault_rate: float = 0.15
) -> Iterator[list[Frame]]:
    """``ticks`` ticks of a robot's frames with faults mixed in (see the module docstring)."""
    robot, held, silent = Robot(rng, config), list[Frame](), 0
    for _ in range(ticks):
        frames = robot.frames()
        if silent or rng.random() < 0.01:  # silence: a window of several ticks
            silent = rng.randint(1, 8) if not silent else silent - 1
            frames = [f for f in frames if rng.random() < 0.3]
        out: list[Frame] = []
        for frame in frames:
            roll = rng.random()
            if roll >= fault_rate:
                out.append(frame)
            elif roll < fault_rate * 0.2:
                continue  # dropped
            elif roll < fault_rate * 0.4:
                out += [frame, frame]  # repeated
            elif roll < fault_rate * 0.6:
                held.append(frame)  # delayed, comes later
            elif roll < fault_rate * 0.8:
                out.append(_mutate(rng, frame))
            else:
                out.append(frame)
                robot.encoder.encode(SensorBatch((None, None, None), None, None))  # the counter jumps
        if held and rng.random() < 0.3:
            out.insert(rng.randrange(len(out) + 1), held.pop(rng.randrange(len(held))))
        if rng.random() < fault_rate * 0.5:
            out.insert(rng.randrange(len(out) + 1), _garbage(rng))
        if len(out) > 1 and rng.random() < fault_rate * 0.2:
            out.reverse()
        yield out


def recorded_ticks(path: Path, period_ns: int) -> tuple[list[list[Frame]], list[tuple[int, bytes]]]:
    """A bench recording (``python -m hil --record``): each tick's sensor frames as they were on the wire,
    and the controller's frames in order (without the final shutdown STOP and its status)."""
    messages = read_log(path)
    by_tick = sensor_frames_by_tick(messages, period_ns)
    out_ids = {can_codec.frame_id(name) for name in can_codec.CONTROLLER_FRAMES}
    sent = [(m.arbitration_id, bytes(m.data)) for m in messages if m.arbitration_id in out_ids and _intact(m)]
    ticks = sum(1 for frame_id, _ in sent if frame_id == can_codec.frame_id("STEERING_CMD")) - 1
    inputs = [[frame_of(m) for m in by_tick.get(tick, ())] for tick in range(ticks)]
    return inputs, sent


def _intact(message: can.Message) -> bool:
    """A frame that passes its DLC and CRC checks (the robot's garbage may carry the controller's ids)."""
    data = bytes(message.data)
    return len(data) == 8 and not message.is_extended_id and data[7] == can_codec.checksum(message.arbitration_id, data)


def replay_recording(path: Path, config: ControllerConfig, library: Path) -> tuple[int, int]:
    """(ticks, differing bytes) of the C step on a recording against the frames the Python controller sent."""
    inputs, sent = recorded_ticks(path, config.period_ns)
    firmware = FirmwareStep(library, config)
    produced = [frame for tick, frames in enumerate(inputs) for frame in firmware.step(frames, tick)]
    return len(inputs), frames_difference(sent[: len(produced)], produced)


def _can_run(rng: random.Random, config: ControllerConfig, ticks: int, rate: float, library: Path) -> Comparison:
    return compare(traffic(rng, config, ticks, rate), config, library)


def run_oracle(
    ticks: int, seed: int, library: Path, run_ticks: int = 2000, run: RunFn = _can_run, name: str = "can"
) -> Comparison:
    """``ticks`` ticks in runs of ``run_ticks``, each with its own configuration and fault rate; the totals."""
    total = Comparison()
    rng = random.Random(f"firmware-oracle:{name}:{seed}")
    while total.ticks < ticks:
        config = random_config(rng)
        part = run(rng, config, min(run_ticks, ticks - total.ticks), rng.choice((0.02, 0.15, 0.4)), library)
        total.ticks, total.frames = total.ticks + part.ticks, total.frames + part.frames
        total.differing_bytes += part.differing_bytes
        total.first_difference = total.first_difference or part.first_difference
        for reason, n_rejected in part.rejected.items():
            total.rejected[reason] = total.rejected.get(reason, 0) + n_rejected
    return total


def compare_trials(
    trials: int, link: str = "can", firmware: str = "host", world: str = "free", obstacles: int = 50
) -> tuple[int, int, int]:
    """Lockstep trials run by the Python step and by the C step (``firmware``: host, qemu-m4 or qemu-m0) over ``link``.

    Returns (trials, trials whose commands differ at some tick or whose success differs, ticks).
    """
    differing = ticks = 0
    for seed in range(trials):
        spec = TrialSpec(world, obstacles, seed, link)
        model, target = run_lockstep(spec, TablePolicy()), run_lockstep(replace(spec, firmware=firmware), TablePolicy())
        ticks += len(model["_commands"])
        same = model["_commands"] == target["_commands"] and model["reached_goal"] == target["reached_goal"]
        differing += not same
    return trials, differing, ticks


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hil.firmware.oracle", description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=1_000_000, help="ticks to compare (default 1000000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the traffic (default 0)")
    parser.add_argument("--sanitize", action="store_true", help="build the C step with ASan/UBSan")
    parser.add_argument("--json", type=Path, help="write the result as JSON")
    parser.add_argument("--trials", type=int, default=0, help="also N Free-50 bench trials, C vs Python (default 0)")
    parser.add_argument("--link", choices=("can", "serial"), default="can", help="the protocol (default can)")
    parser.add_argument("--trials-firmware", choices=("host", "qemu-m4", "qemu-m0"), default="host",
                        help="the trials' C step: host (SIL), qemu-m4 or qemu-m0 (PIL; default host)")  # fmt: skip
    args = parser.parse_args(argv)
    run: RunFn = _can_run
    if args.link == "serial":
        run = serial_run
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="pqlf-oracle-") as folder:
        library = build_library(Path(folder), sanitize=args.sanitize)
        result = run_oracle(args.ticks, args.seed, library, run=run, name=args.link)
    trials = compare_trials(args.trials, args.link, args.trials_firmware) if args.trials > 0 else (0, 0, 0)
    seconds = time.perf_counter() - started
    if args.trials > 0:
        print(f"bench trials (free50, lockstep, {args.link}, {args.trials_firmware}): {trials[0]} run, "
              f"{trials[2]} ticks, {trials[1]} differing")  # fmt: skip
    print(f"C step vs Python Controller ({args.link}): {result.ticks} ticks, {result.frames} frames out, "
          f"{result.differing_bytes} differing bytes ({seconds:.0f} s); rejected {result.rejected}")  # fmt: skip
    if result.first_difference:
        print(f"first difference: {result.first_difference}", file=sys.stderr)
    if args.json is not None:
        extra = {"seconds": round(seconds, 1), "trials": trials[0], "trials_differing": trials[1]}
        write_json_atomic(args.json, result.to_dict() | extra)
    return 1 if result.differing_bytes or trials[1] else 0


if __name__ == "__main__":
    sys.exit(main())
