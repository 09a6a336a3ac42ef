"""A bounded, seeded fuzzer of every decoder and every link's receive path: 0 escapes or it fails.

``python -m hil.fuzz --inputs 1000000 --json build/fuzz/fuzz.json`` (``make fuzz``). Targets: the decoders
(CAN, binary serial, MaxBotix ASCII, MAVLink) and the links as the controller opens them (python-can
``virtual``, pyserial ``loop://``, MAVLink ``udpin`` on 127.0.0.1). An input is one CAN frame, serial chunk
or datagram: valid frames, mutations of them, another node's traffic (:mod:`hil.wire.units`) and garbage,
interleaved; every generator is seeded by (seed, target).

An **escape** is an exception out of a decoder or a poll, an accepted frame that fails the fuzzer's own
re-check (id, DLC, CRC, counter, sender, length), readings that differ from what the accepted frame carries,
a buffer above its bound, or counters that do not add up. Lost valid frames are availability, not safety:
reported as ``lost``. docs/HIL.md describes the targets and counters in full.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Final

from controller.cli_args import HelpFormatter, bounded_int, output_file
from controller.files import write_json_atomic
from hil.fuzz_plain import (
    Result,
    fuzz_can,
    fuzz_can_link,
    fuzz_mavlink,
    fuzz_mavlink_link,
    fuzz_serial_ascii,
    fuzz_serial_binary,
    fuzz_serial_link,
)
from hil.fuzz_secured import (
    fuzz_can_secured,
    fuzz_can_secured_link,
    fuzz_mavlink_signing,
    fuzz_serial_secured,
    fuzz_serial_secured_link,
)

DECODERS: Final = ("can", "serial-binary", "serial-ascii", "mavlink", "can-sec", "serial-sec", "mavlink-sign")
LINKS: Final = ("can-link", "serial-link", "mavlink-link", "can-sec-link", "serial-sec-link")
TARGETS: Final = (*DECODERS, *LINKS)

RUNNERS: Final[dict[str, Callable[[int, int], Result]]] = {
    "can": fuzz_can,
    "serial-binary": fuzz_serial_binary,
    "serial-ascii": fuzz_serial_ascii,
    "mavlink": fuzz_mavlink,
    "can-link": fuzz_can_link,
    "serial-link": fuzz_serial_link,
    "mavlink-link": fuzz_mavlink_link,
    "can-sec": fuzz_can_secured,
    "serial-sec": fuzz_serial_secured,
    "mavlink-sign": fuzz_mavlink_signing,
    "can-sec-link": fuzz_can_secured_link,
    "serial-sec-link": fuzz_serial_secured_link,
}


def run(target: str, n: int, seed: int) -> Result:
    started = time.perf_counter()
    result = RUNNERS[target](n, seed)
    result.seconds = round(time.perf_counter() - started, 2)
    return result


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m hil.fuzz", formatter_class=HelpFormatter,
                                     description=__doc__.split("\n\n")[0])  # fmt: skip
    parser.add_argument("--inputs", type=bounded_int(1), default=1_000_000, metavar="N", help="inputs per target")
    parser.add_argument("--seed", type=bounded_int(0), default=0, metavar="N", help="seed (default 0)")
    parser.add_argument("--targets", nargs="+", choices=TARGETS, default=list(TARGETS), metavar="T",
                        help=f"targets (default all: {', '.join(TARGETS)})")  # fmt: skip
    parser.add_argument("--json", type=output_file, default=Path("build/fuzz/fuzz.json"), metavar="FILE",
                        help="the report (default build/fuzz/fuzz.json)")  # fmt: skip
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Exit 0 with no escape anywhere, 1 otherwise, 2 for bad arguments."""
    args = build_parser().parse_args(argv)
    results = []
    for target in args.targets:
        result = run(target, args.inputs, args.seed)
        results.append(result)
        print(f"{target:14} {result.inputs:>9} inputs  {result.accepted:>8} accepted  escapes {result.escapes}  "
              f"collisions {result.collisions}  lost {result.lost}  {result.seconds:.1f} s", flush=True)  # fmt: skip
        for example in result.examples:
            print(f"    escape: {example}", flush=True)
    escapes = sum(r.escapes for r in results)
    report = {"seed": args.seed, "inputs_per_target": args.inputs, "escapes": escapes,
              "targets": [r.to_dict() for r in results]}  # fmt: skip
    write_json_atomic(args.json, report)
    print(f"{'0 escapes' if not escapes else f'{escapes} ESCAPES'}; wrote {args.json}", flush=True)
    return 0 if not escapes else 1


if __name__ == "__main__":
    sys.exit(main())
