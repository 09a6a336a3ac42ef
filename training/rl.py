"""``python -m training.rl --algo ql|pqlf-evidence|pqlf|pqlf-paper --out DIR``: train Q-learning or PQLF.

``pqlf-evidence`` is the shipped PQLF (:mod:`training.pqlf_evidence`: the perceptron's prior overruled where
paired Monte Carlo evidence is significant), ``pqlf`` the project's TD learner (:mod:`training.pqlf`, not
shipped), ``pqlf-paper`` the paper's recipe as literally as the paper allows (:mod:`training.pqlf_paper`).
Writes into OUT: the model (``qtable.json`` for Q-learning; ``model.json``, a
``DenseReluNetwork`` that ``python -m export`` takes, for both PQLFs), ``history.csv``
(per-episode reward and mean max Q), ``reward.png`` (Fig. 5), ``max_q.png``
(Fig. 8), ``summary.json`` and ``checkpoint.*``. ``--resume`` continues from
the checkpoint in OUT (same seed and config) up to ``--episodes``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from controller.cli_args import HelpFormatter
from controller.files import write_json_atomic
from controller.mlp import MODEL_FILENAME, DenseReluNetwork
from training import pqlf, pqlf_paper, qlearning
from training.rl_common import progress_bar, write_curves

DEFAULT_PERCEPTRON = Path("build/artifacts/perceptron")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m training.rl", description=__doc__.splitlines()[0], formatter_class=HelpFormatter
    )
    parser.add_argument("--algo", choices=["ql", "pqlf-evidence", "pqlf", "pqlf-paper"], required=True,
                        help="tabular Q-learning, the shipped PQLF, the TD learner or the paper's recipe")  # fmt: skip
    parser.add_argument("--out", type=Path, required=True, help="output folder (model, curves, checkpoint)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (episodes, exploration, init)")
    parser.add_argument("--episodes", type=int, help="training episodes (default: the config's)")
    parser.add_argument("--max-steps", type=int, help="decisions per episode before truncation")
    parser.add_argument("--lr", type=float, help="learning rate (α for Q-learning, Adam step for PQLF, "
                        "gradient-descent step for pqlf-paper)")  # fmt: skip
    parser.add_argument("--gamma", type=float, help="discount factor per tick (default: the config's)")
    parser.add_argument("--epsilon", type=float, help="exploration rate (PQLF: on clear ticks; Q-learning's final ε)")
    parser.add_argument("--n-step", type=int, help="PQLF: ticks per TD target (n-step return)")
    parser.add_argument("--decision-hold", type=int, help="PQLF: ticks a class chosen while blocked is kept")
    parser.add_argument("--blocked-epsilon", type=float, help="PQLF: exploration rate on ticks with a sonar blocked")
    parser.add_argument("--rollout-probability", type=float,
                        help="PQLF: share of blocked decisions also valued by paired rollouts (0: off)")  # fmt: skip
    parser.add_argument("--rollout-horizon", type=int, help="PQLF: ticks of each paired rollout")
    parser.add_argument("--rollout-hold", type=int, help="PQLF: ticks a rollout keeps a class chosen while blocked")
    parser.add_argument("--iterations", type=int, help="pqlf-evidence: policy-iteration steps")
    parser.add_argument("--confidence-z", type=float, help="pqlf-evidence: z of the lower bound that overrules")
    parser.add_argument("--workers", type=int, default=1, help="pqlf-evidence: processes for the rollouts")
    parser.add_argument(
        "--perceptron",
        type=Path,
        default=DEFAULT_PERCEPTRON,
        help="PQLF: folder or file of the trained perceptron (model.json), the prior PQLF starts from",
    )
    parser.add_argument("--configuration", help="pqlf-paper: train on one configuration only, e.g. regular100 "
                        "(the paper's Fig. 5); default: the nine in turn")  # fmt: skip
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
                 "blocked_epsilon": args.blocked_epsilon, "decision_hold": args.decision_hold,
                 "rollout_probability": args.rollout_probability, "rollout_horizon": args.rollout_horizon,
                 "rollout_hold": args.rollout_hold}  # fmt: skip
    return replace(c, **{k: v for k, v in overrides.items() if v is not None})


def paper_config(args: argparse.Namespace) -> pqlf_paper.PaperPqlfConfig:
    """The paper's recipe with the CLI's overrides; raises ``SystemExit`` for a tuned-PQLF-only flag."""
    tuned_only = {"--n-step": args.n_step, "--decision-hold": args.decision_hold,
                  "--blocked-epsilon": args.blocked_epsilon, "--rollout-probability": args.rollout_probability,
                  "--rollout-horizon": args.rollout_horizon, "--rollout-hold": args.rollout_hold}  # fmt: skip
    given = [flag for flag, value in tuned_only.items() if value is not None]
    if given:
        raise SystemExit(f"pqlf-paper is one-step, tick by tick: {', '.join(given)} apply to --algo pqlf only")
    overrides = {"episodes": args.episodes, "max_steps": args.max_steps, "learning_rate": args.lr,
                 "gamma": args.gamma, "epsilon": args.epsilon, "configuration": args.configuration}  # fmt: skip
    return replace(pqlf_paper.PaperPqlfConfig(), **{k: v for k, v in overrides.items() if v is not None})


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
    trained = _checkpointed(
        args, config.episodes, state, "q-learning",
        lambda on_episode: qlearning.train(config, args.seed, state, on_episode),
        lambda s: qlearning.save_checkpoint(s, config, args.seed, ckpt),
    )  # fmt: skip
    trained.table.save(out / "qtable.json")
    write_curves(trained.history, out, "Q-learning", plots=not args.no_plot)
    return qlearning.summary(trained, config, args.seed, time.perf_counter() - started)


def train_pqlf(args: argparse.Namespace) -> dict[str, Any]:
    config, ckpt = pqlf_config(args), args.out / "checkpoint.npz"
    state, perceptron = None, None
    if args.resume and ckpt.is_file():
        state, header = pqlf.load_checkpoint(ckpt)
        config = replace(pqlf.PqlfConfig(**header["config"]), episodes=config.episodes)
    else:
        perceptron = load_perceptron(args.perceptron)
    started = time.perf_counter()
    trained = _checkpointed(
        args, config.episodes, state, "pqlf",
        lambda on_episode: pqlf.train(config, args.seed, perceptron, state, on_episode),
        lambda s: pqlf.save_checkpoint(s, config, args.seed, ckpt),
    )  # fmt: skip
    network = pqlf.to_network(trained.params, trained.prior, config, args.seed, trained.episodes_done)
    _write_q_network(args, network, trained.history, "PQLF")
    return _rl_summary("pqlf", args.seed, trained, started, asdict(config))


def train_paper(args: argparse.Namespace) -> dict[str, Any]:
    config, ckpt = paper_config(args), args.out / "checkpoint.npz"
    state, perceptron = None, None
    if args.resume and ckpt.is_file():
        state, stored, _ = pqlf_paper.load_checkpoint(ckpt)
        config = replace(stored, episodes=config.episodes)
    else:
        perceptron = load_perceptron(args.perceptron)
    started = time.perf_counter()
    trained = _checkpointed(
        args, config.episodes, state, "pqlf-paper",
        lambda on_episode: pqlf_paper.train(config, args.seed, perceptron, state, on_episode),
        lambda s: pqlf_paper.save_checkpoint(s, config, args.seed, ckpt),
    )  # fmt: skip
    network = pqlf_paper.to_network(trained.params, config, args.seed, trained.episodes_done)
    _write_q_network(args, network, trained.history, "PQLF (paper's recipe)")
    return _rl_summary(pqlf_paper.ALGO, args.seed, trained, started, asdict(config))


S = TypeVar("S", qlearning.QLearningState, pqlf.PqlfState, pqlf_paper.PaperState)


def _checkpointed(args: argparse.Namespace, episodes: int, state: S | None, desc: str,
                  train: Callable[[Callable[[S], None]], S], save: Callable[[S], None]) -> S:  # fmt: skip
    """Run ``train`` with a progress bar and a checkpoint every ``--checkpoint-every`` episodes and at the end."""
    bar = progress_bar(episodes, state.episodes_done if state else 0, desc, args.progress)

    def on_episode(s: S) -> None:
        _tick(bar, s.history[-1])
        if s.episodes_done % args.checkpoint_every == 0:
            save(s)

    trained = train(on_episode)
    if bar is not None:
        bar.close()
    save(trained)
    return trained


def _write_q_network(args: argparse.Namespace, network: DenseReluNetwork, history: list[Any], title: str) -> None:
    network.metadata["perceptron"] = str(args.perceptron)
    network.save(args.out / MODEL_FILENAME)
    write_curves(history, args.out, title, plots=not args.no_plot)


def train_evidence(args: argparse.Namespace) -> dict[str, Any]:
    from training import pqlf_evidence

    if args.resume:
        raise SystemExit("pqlf-evidence has no checkpoint: an iteration is minutes; run it again")
    overrides = {"episodes": args.episodes, "max_steps": args.max_steps, "gamma": args.gamma,
                 "iterations": args.iterations, "confidence_z": args.confidence_z,
                 "configuration": args.configuration}  # fmt: skip
    config = replace(pqlf_evidence.EvidenceConfig(), **{k: v for k, v in overrides.items() if v is not None})
    started, perceptron = time.perf_counter(), load_perceptron(args.perceptron)
    patterns = pqlf_evidence.prior_patterns(perceptron, config)
    result = pqlf_evidence.train(config, args.seed, patterns, args.workers)
    pqlf_evidence.write_result(result, config, args.seed, patterns, args.out)
    last = result.history[-50:]
    return {"algo": "pqlf-evidence", "seed": args.seed, "episodes": len(result.history), "samples": result.samples,
            "decisions": len(result.policy.decisions), "seconds": round(time.perf_counter() - started, 3),
            "last50_success": float(np.mean([r.success for r in last])),
            "last50_reward": float(np.mean([r.reward for r in last])),
            "config": asdict(config), "time_note": "wall time; not part of any artefact hash"}  # fmt: skip


def _rl_summary(algo: str, seed: int, state: pqlf.PqlfState | pqlf_paper.PaperState, started: float,
                config: dict[str, Any]) -> dict[str, Any]:  # fmt: skip
    last = state.history[-50:]
    return {"algo": algo, "seed": seed, "episodes": state.episodes_done, "updates": state.updates,
            "seconds": round(time.perf_counter() - started, 3),
            "last50_success": float(np.mean([r.success for r in last])) if last else None,
            "last50_reward": float(np.mean([r.reward for r in last])) if last else None,
            "config": config, "time_note": "wall time; not part of any artefact hash"}  # fmt: skip


def _tuples(config: dict[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in config.items()}


def _tick(bar: Any, record: Any) -> None:
    if bar is not None:
        bar.update(1)
        bar.set_postfix(reward=f"{record.reward:.2f}", ok=int(record.success))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    trainers = {"ql": train_ql, "pqlf-evidence": train_evidence, "pqlf": train_pqlf, "pqlf-paper": train_paper}
    summary = trainers[args.algo](args)
    write_json_atomic(args.out / "summary.json", summary)
    print(
        f"{args.algo}: {summary['episodes']} episodes in {summary['seconds']} s; last 50 episodes: "
        f"success {summary['last50_success']:.2f}, reward {summary['last50_reward']:.2f}; files in {args.out}/"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
