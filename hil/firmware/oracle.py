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
from controller.firmware import FLAG_ERROR, FLAG_EXTENDED, FLAG_FD, FLAG_REMOTE, FirmwareStep, Frame, frame_of
from controller.freshness import Freshness
from controller.keys import random_key
from controller.link import ControllerStatus, Link
from controller.loop import Controller, ControllerConfig
from controller.messages import Reading, SteeringCommand
from controller.policies import Policy, TablePolicy
from controller.security import Key
from export.controller_sil import build_library
from hil.firmware.compare import Comparison, Robot, RunFn, first_fv, frames_difference, random_config
from hil.firmware.serial_oracle import secured_serial_run, serial_run
from hil.lockstep import run_lockstep
from hil.recording import read_log, sensor_frames_by_tick
from hil.trial import TrialSpec

SENSOR_NAMES: Final = can_codec.SENSOR_FRAMES
_IDS: Final = tuple(can_codec.frame_id(name) for name in (*SENSOR_NAMES, *can_codec.CONTROLLER_FRAMES))


class FrameLink(Link[Frame]):
    """An in-memory CAN link for the Python model: frames injected per tick, frames sent kept."""

    name = "can-memory"

    def __init__(self, key: Key | None = None) -> None:
        """Plain, or with ``key`` secured as :class:`~controller.links.can_link.CanLink` is: the same decoder,
        encoders and in-memory freshness values."""
        super().__init__()
        self.key = key
        self.freshness = Freshness() if key is not None else None
        self._decoder = can_codec.CanSensorDecoder(self.events, clock=self.poll_count, key=key)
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
        if self.freshness is None:
            return [Frame(*can_codec.encode_command(command))]
        return [Frame(*can_codec.encode_command(command, self.key, self.freshness.take_tx()))]

    def _encode_status(self, status: ControllerStatus) -> list[Frame]:
        if self.freshness is None:
            return [Frame(*can_codec.encode_status(status))]
        return [Frame(*can_codec.encode_status(status, self.key, self.freshness.current_tx()))]

    def _after_drain(self) -> None:
        if self.freshness is not None:
            self.freshness.note_rx(self._decoder.counters.last_accepted())

    def _send_raw(self, raw: Frame) -> None:
        self.sent_frames.append((raw.arbitration_id, bytes(raw.data)))


class PythonStep:
    """The model: a :class:`Controller` over a :class:`FrameLink`, one call per tick."""

    def __init__(self, config: ControllerConfig, policy: Policy | None = None, key: Key | None = None) -> None:
        self.link = FrameLink(key)
        self.controller = Controller(self.link, policy or TablePolicy(config.threshold_cm), config)
        self._period = config.period_ns

    def step(self, frames: Sequence[Frame], tick: int) -> list[tuple[int, bytes]]:
        self.link.pending, self.link.sent_frames = list(frames), []
        self.controller.tick(tick * self._period)
        return self.link.sent_frames


def compare(
    ticks: Iterable[Sequence[Frame]],
    config: ControllerConfig,
    library: Path,
    policy: Policy | None = None,
    key: Key | None = None,
) -> Comparison:
    """Run both steps on ``ticks`` (one frame list per tick); counts the differing output bytes.

    With ``key`` both are secured under it: the Python link's decoder and encoders, and the C step
    (``pqlf_set_key``).
    """
    model, firmware = PythonStep(config, policy, key), FirmwareStep(library, config, use_kernel=policy is not None)
    if key is not None:
        firmware.set_key(key)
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


def _silence(rng: random.Random, frames: list[Frame], silent: int) -> tuple[list[Frame], int]:
    """A silence window of several ticks (1 % of ticks start one) in which 30 % of the frames get through."""
    if silent or rng.random() < 0.01:
        silent = rng.randint(1, 8) if not silent else silent - 1
        frames = [f for f in frames if rng.random() < 0.3]
    return frames, silent


def traffic(
    rng: random.Random, config: ControllerConfig, ticks: int, fault_rate: float = 0.15
) -> Iterator[list[Frame]]:
    """``ticks`` ticks of a robot's frames with faults mixed in (see the module docstring)."""
    robot, held, silent = Robot(rng, config), list[Frame](), 0
    for _ in range(ticks):
        frames = robot.frames()
        frames, silent = _silence(rng, frames, silent)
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


# --- seeded secured traffic: a keyed robot with an attacker on the bus --------------------------------

_SENSOR_SEC_IDS: Final = tuple(can_codec.frame_id(name) + can_codec.SECURED_ID_OFFSET for name in SENSOR_NAMES)
_HISTORY: Final = 256
"""Genuine frames kept for replays (a few seconds of a robot's traffic)."""


def _fv_of(data: bytes) -> int:
    return data[6] | int.from_bytes(data[8:11], "little") << 8


def _with_fv(frame_id: int, data: bytes, fv: int, key: Key) -> bytes:
    """``data`` (a secured frame of ``frame_id``) with freshness value ``fv``, its CRC and its MAC under ``key``."""
    out = bytearray(data)
    fv %= can_codec.FV_MODULUS
    out[6], out[8:11] = fv & 0xFF, (fv >> 8).to_bytes(3, "little")
    out[7] = can_codec.checksum(frame_id, bytes(out[:8]))
    out[11:16] = key.tag(frame_id.to_bytes(2, "little") + bytes(out[:11]), can_codec.MAC_BYTES)
    return bytes(out)


def _attack(rng: random.Random, genuine: Frame, history: Sequence[Frame], other_key: Key, key: Key) -> Frame:
    """One attacker's frame made from this tick's ``genuine`` secured frame (or from the history)."""
    frame_id, data = genuine.arbitration_id, bytearray(genuine.data)
    kind = rng.randrange(9)
    if kind == 0:  # forged under another key, at a freshness value the receiver would take
        fv = _fv_of(genuine.data) + rng.choice((0, 1, 2, 1000, 1 << 20))
        return genuine._replace(data=_with_fv(frame_id, genuine.data, fv, other_key))
    if kind == 1:  # a guessed MAC
        data[11:16] = rng.randbytes(can_codec.MAC_BYTES)
    elif kind == 2:  # a bit flipped in the signals, the FV or the MAC, and the CRC made right again
        at = rng.choice((*range(7), *range(8, 16)))
        data[at] ^= 1 << rng.randrange(8)
        data[7] = can_codec.checksum(frame_id, bytes(data[:8]))
    elif kind == 3:  # a replay of an earlier genuine frame
        return rng.choice(history) if history else genuine
    elif kind == 4:  # the plain frame of the same signals and counter (no MAC)
        plain_id = frame_id - can_codec.SECURED_ID_OFFSET
        plain = bytearray(data[:8])
        plain[7] = can_codec.checksum(plain_id, bytes(plain))
        return Frame(plain_id, bytes(plain))
    elif kind == 5:  # truncated or overlong, flagged FD or not
        data = data[: rng.randrange(16)] if rng.random() < 0.8 else data + rng.randbytes(rng.randrange(1, 4))
        return Frame(frame_id, bytes(data), rng.choice((0, FLAG_FD)))
    elif kind == 6:  # garbage under a secured id
        return Frame(rng.choice(_SENSOR_SEC_IDS), rng.randbytes(16), FLAG_FD)
    elif kind == 7:  # the controller's own secured frames reflected back (authentic, but not a sensor's)
        name = rng.choice(can_codec.CONTROLLER_FRAMES)
        spec = can_codec.frame(name + can_codec.SECURED_SUFFIX)
        mode = rng.choice((0, 1, 2, 3))
        body = crafted(name, {"Mode": mode}).data[:6]
        sec_id = spec.frame_id
        return Frame(sec_id, _with_fv(sec_id, body + bytes(10), _fv_of(genuine.data) + 1, key), FLAG_FD)
    else:  # another sensor's genuine frame moved under this id (the MAC covers the id)
        other_id = rng.choice([i for i in _SENSOR_SEC_IDS if i != frame_id])
        data[7] = can_codec.checksum(other_id, bytes(data[:8]))
        return Frame(other_id, bytes(data), FLAG_FD)
    return genuine._replace(data=bytes(data))


def secured_traffic(
    rng: random.Random, config: ControllerConfig, ticks: int, key: Key, other_key: Key, fault_rate: float = 0.15
) -> Iterator[list[Frame]]:
    """``ticks`` ticks of a keyed robot's secured frames (:func:`first_fv` on) with the faults of :func:`traffic`
    and an attacker's frames (:func:`_attack`: forgeries under ``other_key``, guessed MACs, bit flips with the
    CRC fixed, replays, plain frames, truncated, garbage, reflections) mixed in."""
    robot, held, history, silent = Robot(rng, config, key, first_fv(rng)), list[Frame](), list[Frame](), 0
    for _ in range(ticks):
        frames = robot.frames()
        frames, silent = _silence(rng, frames, silent)
        out: list[Frame] = []
        for frame in frames:
            roll = rng.random()
            if roll >= fault_rate:
                out.append(frame)
            elif roll < fault_rate * 0.15:
                continue  # dropped
            elif roll < fault_rate * 0.3:
                out += [frame, frame]
            elif roll < fault_rate * 0.45:
                held.append(frame)
            elif roll < fault_rate * 0.55:
                out.append(frame)
                robot.encoder.encode(SensorBatch((None, None, None), None, None))  # the FV jumps
            elif roll < fault_rate * 0.8:  # the attacker's frame before the genuine one (or instead of it)
                out.append(_attack(rng, frame, history, other_key, key))
                if rng.random() < 0.7:
                    out.append(frame)
            else:  # and after it
                out += [frame, _attack(rng, frame, history, other_key, key)]
        history += frames
        del history[:-_HISTORY]
        if held and rng.random() < 0.3:
            out.insert(rng.randrange(len(out) + 1), held.pop(rng.randrange(len(held))))
        if rng.random() < fault_rate * 0.3:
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


def secured_can_run(rng: random.Random, config: ControllerConfig, ticks: int, rate: float, library: Path) -> Comparison:
    """One keyed run: a new key (in memory only) for both sides, and another one for the attacker."""
    key, other_key = random_key("oracle"), random_key("attacker")
    return compare(secured_traffic(rng, config, ticks, key, other_key, rate), config, library, key=key)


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
    parser.add_argument("--keyed", action="store_true",
                        help="secured links (a new in-memory key per run) with attacks mixed in")  # fmt: skip
    parser.add_argument("--trials-firmware", choices=("host", "qemu-m4", "qemu-m0"), default="host",
                        help="the trials' C step: host (SIL), qemu-m4 or qemu-m0 (PIL; default host)")  # fmt: skip
    args = parser.parse_args(argv)
    runs: dict[tuple[str, bool], RunFn] = {
        ("can", False): _can_run,
        ("serial", False): serial_run,
        ("can", True): secured_can_run,
        ("serial", True): secured_serial_run,
    }
    run = runs[args.link, args.keyed]
    name = f"{args.link}-keyed" if args.keyed else args.link
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="pqlf-oracle-") as folder:
        library = build_library(Path(folder), sanitize=args.sanitize)
        result = run_oracle(args.ticks, args.seed, library, run=run, name=name)
    trials = compare_trials(args.trials, args.link, args.trials_firmware) if args.trials > 0 else (0, 0, 0)
    seconds = time.perf_counter() - started
    if args.trials > 0:
        print(f"bench trials (free50, lockstep, {args.link}, {args.trials_firmware}): {trials[0]} run, "
              f"{trials[2]} ticks, {trials[1]} differing")  # fmt: skip
    print(f"C step vs Python Controller ({name}): {result.ticks} ticks, {result.frames} frames out, "
          f"{result.differing_bytes} differing bytes ({seconds:.0f} s); rejected {result.rejected}")  # fmt: skip
    if result.first_difference:
        print(f"first difference: {result.first_difference}", file=sys.stderr)
    if args.json is not None:
        extra = {"seconds": round(seconds, 1), "trials": trials[0], "trials_differing": trials[1], "keyed": args.keyed}
        write_json_atomic(args.json, result.to_dict() | extra)
    return 1 if result.differing_bytes or trials[1] else 0


if __name__ == "__main__":
    sys.exit(main())
