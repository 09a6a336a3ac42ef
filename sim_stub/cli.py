"""``python -m sim_stub``: draw a scenario, or measure the plant's speed.

python -m sim_stub plot --world free --obstacles 50 --seed 3 --out build/free50-s3.png
python -m sim_stub bench --ticks 5000
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from sim_stub.maps import OBSTACLE_COUNTS, MapType, Scenario
from sim_stub.plant import TICK_S, Plant
from sim_stub.plot import plot_scenario

log = logging.getLogger("sim_stub")  # the package's logger: -q/-v set its level


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sim_stub", description=__doc__.split("\n")[0].replace("``", ""))
    sub = parser.add_subparsers(dest="command", required=True)
    plot = sub.add_parser("plot", help="draw one scenario (map, obstacles, A* guidance path) to a PNG")
    _scenario_args(plot)
    _verbosity(plot)
    plot.add_argument("--out", required=True, type=_png_path, help="PNG file to write")
    bench = sub.add_parser("bench", help="plant ticks per second (step + sonar, position, heading reads)")
    bench.add_argument("--ticks", type=_count(1), default=5000, help="ticks per configuration (default 5000)")
    bench.add_argument("--seed", type=_count(0), default=0, help="scenario seed (default 0)")
    _verbosity(bench)
    return parser


def _verbosity(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("-q", "--quiet", action="store_const", const=logging.WARNING, dest="level",
                       default=logging.INFO, help="only warnings and errors on stderr")  # fmt: skip
    group.add_argument("-v", "--verbose", action="store_const", const=logging.DEBUG, dest="level",
                       help="also debug messages on stderr")  # fmt: skip


class _Formatter(logging.Formatter):
    """Information as it is, warnings and errors with their level ("warning: ...")."""

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        return text if record.levelno < logging.WARNING else f"{record.levelname.lower()}: {text}"


# sim_stub imports nothing of the project, so not controller.cli_args.setup_logging either: its own handler.
def _log_to_stderr() -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter())
    log.handlers[:] = [handler]
    log.setLevel(logging.INFO)
    log.propagate = False


def _scenario_args(parser: argparse.ArgumentParser) -> None:
    # --world as in `python -m hil`; --map, the old spelling, still works (hidden from --help)
    parser.add_argument("--world", choices=[m.value for m in MapType], default="free", help="map type (default free)")
    parser.add_argument(
        "--map", choices=[m.value for m in MapType], dest="world", action=_DeprecatedAlias, help=argparse.SUPPRESS
    )
    parser.add_argument(
        "--obstacles", type=_count(0), default=50, help="obstacle elements, paper: 50/100/150 (default 50)"
    )
    parser.add_argument("--seed", type=_count(0), default=0, help="scenario seed, non-negative (default 0)")


class _DeprecatedAlias(argparse.Action):
    """An old spelling of an option: stores as the new one and says so on stderr."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: object,
                 option_string: str | None = None) -> None:  # fmt: skip
        log.warning("%s is deprecated, use --%s", option_string, self.dest)
        setattr(namespace, self.dest, values)


# sim_stub imports nothing of the project (controller.cli_args included), so its two argument types live here.
def _count(low: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be at least {low}, got {text!r}")
        return value

    return parse


def _png_path(text: str) -> Path:
    path = Path(text)
    if path.suffix.lower() != ".png" or path.is_dir():
        raise argparse.ArgumentTypeError(f"must be a .png file, got {text!r}")
    return path


def bench_ticks_per_second(map_type: MapType, n_obstacles: int, seed: int, ticks: int) -> float:
    """Plant ticks per second (CPU time) with a weaving command and all sensors read every tick."""
    plant = Plant(Scenario.generate(map_type, n_obstacles, seed))
    start = time.process_time()
    for k in range(ticks):
        plant.read_sonars()
        plant.read_position()
        plant.read_heading()
        plant.step(TICK_S, 10.0 if k % 50 < 25 else -10.0, 0.2)
    return ticks / max(time.process_time() - start, 1e-9)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    _log_to_stderr()  # before parsing: a deprecated option is reported while parsing
    args = _parser().parse_args(argv)
    log.setLevel(args.level)
    if args.command == "plot":
        scenario = Scenario.generate(args.world, args.obstacles, args.seed)
        try:
            out = plot_scenario(scenario, args.out)
        except OSError as error:
            log.error("cannot write %s: %s", args.out, error.strerror or error)
            return 1
        print(f"{scenario.name}: straight {scenario.straight_m:.2f} m, shortest {scenario.shortest_m:.2f} m")
        log.info("wrote %s", out)
        return 0
    for map_type in MapType:
        for n in OBSTACLE_COUNTS:
            rate = bench_ticks_per_second(map_type, n, args.seed, args.ticks)
            print(f"{map_type.value}{n:<4d} {rate:8.0f} ticks/s")
    return 0
