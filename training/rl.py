"""``python -m training.rl --algo ql|pqlf --out DIR``: train tabular Q-learning or PQLF on the sim_stub environment.

Writes into OUT: the model (``qtable.json`` for Q-learning; ``model.json``, a
``DenseReluNetwork`` that ``python -m export`` takes, for PQLF), ``history.csv``
(per-episode reward and mean max Q), ``reward.png`` (Fig. 5), ``max_q.png``
(Fig. 8), ``summary.json`` and ``checkpoint.*``. ``--resume`` continues from
the checkpoint in OUT (same seed and config) up to ``--episodes``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from controller.cli_args import HelpFormatter
from controller.files import write_json_atomic
from controller.mlp import MODEL_FILENAME, DenseReluNetwork
from training import pqlf, qlearning
from training.rl_common import progress_bar, write_curves

DEFAULT_PERCEPTRON = Path("build/artifacts/perceptron")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m training.rl", description=__doc__.splitlines()[0], formatter_class=HelpFormatter
    )
    parser.add_argument("--algo", choices=["ql", "pqlf"], required=True, help="tabular Q-learning or PQLF")
    parser.add_argument("--out", type=Path, required=True, help="output folder (model, curves, checkpoint)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (episodes, exploration, init)")
    parser.add_argument("--episodes", type=int, help="training episodes (default: the config's)")
    parser.add_argument("--max-steps", type=int, help="decisions per episode before truncation")
    parser.add_argument("--lr", type=float, help="learning rate (α for Q-learning, Adam step for PQLF)")
    parser.add_argument("--gamma", type=float, help="discount factor per tick (default: the config's)")
    parser.add_argument("--epsilon", type=float, help="exploration rate (PQLF: on clear ticks; Q-learning's final ε)")
    parser.add_argument("--n-step", type=int, help="PQLF: ticks per TD target (n-step return)")
    parser.add_argument("--decision-hold", type=int, help="PQLF: ticks a class chosen while blocked is kept")
    parser.add_argument("--blocked-epsilon", type=float, help="PQLF: exploration rate on ticks with a sonar blocked")
    parser.add_argument(
        "--perceptron",
        type=Path,
        default=DEFAULT_PERCEPTRON,
        help="PQLF: folder or file of the trained perceptron (model.json), the prior PQLF starts from",
    )
    parser.add_argument("--resume", action="store_true", help="continue from OUT's checkpoint")
    parser.add_argument("--checkpoint-every", type=int, default=25, help="episodes between checkpoints")
    parser.add_argument("--no-plot", action="store_true", help="skip the PNG plots")
    parser.add_argument("--progress", choices=["auto", "on", "off"], default="auto",
                        help="progress bar: auto shows it only on a terminal")  # fmt: skip
    return parser.parse_args(argv)


def ql_config(args: argparse.Namespace) -> qlearning.QLearningConfig:
    c = qlearning.QLearningConfig()
    overrides = {"episodes": args.episodes, "max_steps": args.max_steps, "alpha": args.lr, "gamma": args.gamma,
                 "epsilon_end": args.epsilon}  # fmt: skip
    return replace(c, **{k: v for k, v in overrides.items() if v is not None})


def pqlf_config(args: argparse.Namespace) -> pqlf.PqlfConfig:
    c = pqlf.PqlfConfig()
    overrides = {"episodes": args.episodes, "max_steps": args.max_steps, "learning_rate": args.lr,
                 "gamma": args.gamma, "epsilon": args.epsilon, "n_step": args.n_step,
                 "blocked_epsilon": args.blocked_epsilon, "decision_hold": args.decision_hold}  # fmt: skip
    return replace(c, **{k: v for k, v in overrides.items() if v is not None})


def load_perceptron(path: Path) -> DenseReluNetwork:
    return DenseReluNetwork.load(path)


def train_ql(args: argparse.Namespace) -> dict[str, Any]:
    config, out = ql_config(args), args.out
    ckpt = out / "checkpoint.json"
    state = None
    if args.resume and ckpt.is_file():
        state, header = qlearning.load_checkpoint(ckpt)
        config = replace(qlearning.QLearningConfig(**_tuples(header["config"])), episodes=config.episodes)
    started = time.perf_counter()
    bar = progress_bar(config.episodes, state.episodes_done if state else 0, "q-learning", args.progress)

    def on_episode(s: qlearning.QLearningState) -> None:
        _tick(bar, s.history[-1])
        if s.episodes_done % args.checkpoint_every == 0:
            qlearning.save_checkpoint(s, config, args.seed, ckpt)

    state = qlearning.train(config, args.seed, state, on_episode)
    if bar is not None:
        bar.close()
    qlearning.save_checkpoint(state, config, args.seed, ckpt)
    state.table.save(out / "qtable.json")
    write_curves(state.history, out, "Q-learning", plots=not args.no_plot)
    return qlearning.summary(state, config, args.seed, time.perf_counter() - started)


def train_pqlf(args: argparse.Namespace) -> dict[str, Any]:
    config, out = pqlf_config(args), args.out
    ckpt = out / "checkpoint.npz"
    state, perceptron = None, None
    if args.resume and ckpt.is_file():
        state, header = pqlf.load_checkpoint(ckpt)
        config = replace(pqlf.PqlfConfig(**header["config"]), episodes=config.episodes)
    else:
        perceptron = load_perceptron(args.perceptron)
    started = time.perf_counter()
    bar = progress_bar(config.episodes, state.episodes_done if state else 0, "pqlf", args.progress)

    def on_episode(s: pqlf.PqlfState) -> None:
        _tick(bar, s.history[-1])
        if s.episodes_done % args.checkpoint_every == 0:
            pqlf.save_checkpoint(s, config, args.seed, ckpt)

    state = pqlf.train(config, args.seed, perceptron, state, on_episode)
    if bar is not None:
        bar.close()
    pqlf.save_checkpoint(state, config, args.seed, ckpt)
    network = pqlf.to_network(state.params, state.prior, config, args.seed, state.episodes_done)
    network.metadata["perceptron"] = str(args.perceptron)
    network.save(out / MODEL_FILENAME)
    write_curves(state.history, out, "PQLF", plots=not args.no_plot)
    last = state.history[-50:]
    return {"algo": "pqlf", "seed": args.seed, "episodes": state.episodes_done, "updates": state.updates,
            "seconds": round(time.perf_counter() - started, 3),
            "last50_success": float(np.mean([r.success for r in last])) if last else None,
            "last50_reward": float(np.mean([r.reward for r in last])) if last else None,
            "config": asdict(config), "time_note": "wall time; not part of any artefact hash"}  # fmt: skip


def _tuples(config: dict[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in config.items()}


def _tick(bar: Any, record: Any) -> None:
    if bar is not None:
        bar.update(1)
        bar.set_postfix(reward=f"{record.reward:.2f}", ok=int(record.success))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    summary = train_ql(args) if args.algo == "ql" else train_pqlf(args)
    write_json_atomic(args.out / "summary.json", summary)
    print(
        f"{args.algo}: {summary['episodes']} episodes in {summary['seconds']} s; last 50 episodes: "
        f"success {summary['last50_success']:.2f}, reward {summary['last50_reward']:.2f}; files in {args.out}/"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
