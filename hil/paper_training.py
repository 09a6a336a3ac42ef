"""Training for the paper's evaluation: the perceptron, Q-learning, PQLF, Table 12's variants, Fig. 5's seeds.

Every model is trained in its own job (a process pool of ``workers``); a job's summary carries its wall
time. Fig. 5 needs the training curves of several seeds: seed 0 is the evaluated model, seeds
1 … ``curve_seeds − 1`` are trained only for their curves (``models/seeds/s<k>/``).
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Final

import numpy as np

from hil import paper_tables as pt
from hil.paper_values import TABLE12_SENSITIVITY


@dataclass(frozen=True)
class TrainJob:
    algo: str
    """"ql", "pqlf" or "pqlf-paper"."""
    out: str
    """Folder the model (and its curves) go to."""
    seed: int
    episodes: int
    max_steps: int
    perceptron: str = ""
    overrides: tuple[tuple[str, float], ...] = ()
    """PQLF hyperparameters changed from the defaults (sensitivity variants)."""
    configuration: str = ""
    """pqlf-paper only: train on this one configuration (e.g. "regular100", Fig. 5's); "" cycles the nine."""


def train_job(job: TrainJob) -> dict[str, Any]:
    """Train one model into ``job.out``; returns its summary (wall seconds included)."""
    from controller.mlp import DenseReluNetwork
    from training import pqlf, qlearning
    from training.rl_common import write_curves

    started = time.perf_counter()
    out = Path(job.out)
    if job.algo == "ql":
        ql_cfg = replace(qlearning.QLearningConfig(), episodes=job.episodes, max_steps=job.max_steps)
        ql_state = qlearning.train(ql_cfg, job.seed)
        ql_state.table.save(out / "qtable.json")
        write_curves(ql_state.history, out, "Q-learning")
        history = ql_state.history
    elif job.algo == "pqlf-paper":
        from training import pqlf_paper

        overrides: dict[str, Any] = dict(job.overrides)
        pp_cfg = replace(pqlf_paper.PaperPqlfConfig(), episodes=job.episodes, max_steps=job.max_steps,
                         configuration=job.configuration, **overrides)  # fmt: skip
        pp_state = pqlf_paper.train(pp_cfg, job.seed, DenseReluNetwork.load(Path(job.perceptron)))
        pqlf_paper.to_network(pp_state.params, pp_cfg, job.seed, pp_state.episodes_done).save(out / "model.json")
        write_curves(pp_state.history, out, "PQLF (paper recipe)")
        history = pp_state.history
    else:
        tuned: dict[str, Any] = dict(job.overrides)
        pq_cfg = replace(pqlf.PqlfConfig(), episodes=job.episodes, max_steps=job.max_steps, **tuned)
        pq_state = pqlf.train(pq_cfg, job.seed, DenseReluNetwork.load(Path(job.perceptron)))
        network = pqlf.to_network(pq_state.params, pq_state.prior, pq_cfg, job.seed, pq_state.episodes_done)
        network.save(out / "model.json")
        write_curves(pq_state.history, out, "PQLF")
        history = pq_state.history
    last = history[-50:]
    return {"algo": job.algo, "out": job.out, "overrides": dict(job.overrides), "episodes": len(history),
            "seconds": round(time.perf_counter() - started, 1),
            "last50_success": float(np.mean([r.success for r in last])) if last else None}  # fmt: skip


def sensitivity_variants(defaults: dict[str, float] | None = None) -> list[tuple[str, tuple[tuple[str, float], ...]]]:
    """(name, overrides) of every Table 12 value that is not already the default (the tuned PQLF's unless given)."""
    defaults = defaults or sensitivity_defaults()
    field_of = {"alpha": "learning_rate", "gamma": "gamma", "epsilon": "epsilon"}
    return [(pt.variant_name(param, value), ((field_of[param], value),))
            for param, values in TABLE12_SENSITIVITY.items() for value in values
            if not np.isclose(value, defaults[param])]  # fmt: skip


def paper_defaults() -> dict[str, float]:
    """α, γ, ε of the paper's recipe (0.01 / 0.9 / 0.01)."""
    from training.pqlf_paper import PaperPqlfConfig

    c = PaperPqlfConfig()
    return {"alpha": c.learning_rate, "gamma": c.gamma, "epsilon": c.epsilon}


def sensitivity_defaults() -> dict[str, float]:
    from training.pqlf import PqlfConfig

    c = PqlfConfig()
    return {"alpha": c.learning_rate, "gamma": c.gamma, "epsilon": c.epsilon}


def train_perceptron_into(folder: Path, epochs: int, seed: int) -> None:
    """The supervised perceptron with its accuracy history (Fig. 7's data) and plot."""
    from training.perceptron import PerceptronConfig
    from training.perceptron import train as train_perceptron
    from training.report import plot_accuracy, write_history

    result = train_perceptron(replace(PerceptronConfig(), max_epochs=epochs), seed)
    result.network.save(folder / "model.json")
    write_history(result.history, folder / "history.csv")
    plot_accuracy(result.history, folder / "accuracy.png")


@dataclass(frozen=True)
class Budget:
    """How much is trained and run: the full evaluation or ``--quick``."""

    trials: int
    max_ticks: int
    perceptron_epochs: int
    ql_episodes: int
    pqlf_episodes: int
    train_max_steps: int
    curve_seeds: int
    """Training seeds whose curves Fig. 5 averages (seed 0 is the evaluated model)."""
    paper_episodes: int
    """The evaluated pqlf-paper model's episodes (the paper's 1000)."""
    paper_r100_episodes: int
    """pqlf-paper runs on Regular100 alone (Fig. 5's seeds and Table 12's variants): fewer, to fit the time."""


FULL = Budget(trials=30, max_ticks=3000, perceptron_epochs=1000, ql_episodes=600, pqlf_episodes=400,
              train_max_steps=1000, curve_seeds=5, paper_episodes=1000, paper_r100_episodes=300)  # fmt: skip
QUICK = Budget(trials=1, max_ticks=500, perceptron_epochs=20, ql_episodes=9, pqlf_episodes=2, train_max_steps=150,
               curve_seeds=2, paper_episodes=2, paper_r100_episodes=2)  # fmt: skip
PAPER_R100: Final = "paper-regular100"
"""Folder (under the models) of the pqlf-paper runs on Regular100 alone: ``s<k>`` per seed, one per variant."""


def paper_r100_folder(models: Path, name: str) -> Path:
    """A Regular100-only pqlf-paper run: ``s0`` … for Fig. 5's seeds (``s0`` is Table 12's default row)."""
    return models / PAPER_R100 / name


def seed_folder(models: Path, seed: int) -> Path:
    """Where training seed ``seed``'s models are: the main ones for seed 0, Fig. 5's extra seeds beside them."""
    return models if seed == 0 else models / "seeds" / f"s{seed}"


def training_jobs(models: Path, budget: Budget, seed: int, sensitivity: bool, paper: bool = True) -> list[TrainJob]:
    """PQLF (both recipes), Q-learning, Table 12's variants and Fig. 5's further seeds (longest first)."""
    perceptron = str(models / "perceptron")
    jobs = []
    if paper:
        jobs.append(TrainJob("pqlf-paper", str(models / "pqlf-paper"), seed, budget.paper_episodes,
                             budget.train_max_steps, perceptron))  # fmt: skip
        runs: list[tuple[str, int, tuple[tuple[str, float], ...]]] = [
            (f"s{k}", seed + k, ()) for k in range(budget.curve_seeds)
        ]
        runs += (
            [(name, seed, overrides) for name, overrides in sensitivity_variants(paper_defaults())]
            if sensitivity
            else []
        )
        jobs += [TrainJob("pqlf-paper", str(paper_r100_folder(models, name) / "pqlf-paper"), s,
                          budget.paper_r100_episodes, budget.train_max_steps, perceptron, overrides, "regular100")
                 for name, s, overrides in runs]  # fmt: skip
    for k in range(budget.curve_seeds):
        folder = seed_folder(models, k)
        jobs.append(TrainJob("pqlf", str(folder / "pqlf"), seed + k, budget.pqlf_episodes, budget.train_max_steps,
                             perceptron))  # fmt: skip
    if sensitivity:
        jobs += [TrainJob("pqlf", str(models / "sensitivity" / name / "pqlf"), seed, budget.pqlf_episodes,
                          budget.train_max_steps, perceptron, overrides)
                 for name, overrides in sensitivity_variants()]  # fmt: skip
    jobs += [TrainJob("ql", str(seed_folder(models, k) / "ql"), seed + k, budget.ql_episodes, budget.train_max_steps,
                      perceptron) for k in range(budget.curve_seeds)]  # fmt: skip
    return jobs


def train_models(models: Path, budget: Budget, seed: int, workers: int, sensitivity: bool,
                 progress: Any = None, paper: bool = True) -> list[dict[str, Any]]:  # fmt: skip
    """Perceptron (if missing), then the :func:`training_jobs` in parallel; ``progress(n)`` after each job."""
    started = time.perf_counter()
    perceptron_dir = models / "perceptron"
    if not (perceptron_dir / "model.json").is_file():
        train_perceptron_into(perceptron_dir, budget.perceptron_epochs, seed)
    summaries = [{"algo": "perceptron", "seconds": round(time.perf_counter() - started, 1)}]
    jobs = training_jobs(models, budget, seed, sensitivity, paper)
    if workers <= 1:
        for job in jobs:
            summaries.append(train_job(job))
            if progress is not None:
                progress(1)
        return summaries
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(train_job, job) for job in jobs]
        for future in as_completed(futures):  # counted as they finish; reported in job order
            future.result()
            if progress is not None:
                progress(1)
    return summaries + [f.result() for f in futures]


def regular100_curves(models: Path, seeds: int, algo: str) -> np.ndarray:
    """Episode rewards (seeds × episodes) of ``algo``'s Regular100 training episodes, per training seed found.

    The tuned PQLF and Q-learning cycle through the nine configurations: Fig. 5 (the paper's: Regular100)
    takes every ninth episode. The pqlf-paper runs for Fig. 5 train on Regular100 alone.
    """
    import csv

    from training.rl_common import CONFIGURATIONS

    every, first = len(CONFIGURATIONS), CONFIGURATIONS.index(("regular", 100))
    if algo == "pqlf-paper":  # trained on Regular100 alone, as the paper's Fig. 5
        every, first = 1, 0
    rows = []
    for k in range(seeds):
        folder = paper_r100_folder(models, f"s{k}") if algo == "pqlf-paper" else seed_folder(models, k)
        path = folder / algo / "history.csv"
        if path.is_file():
            with path.open() as f:
                rows.append([float(r["reward"]) for r in csv.DictReader(f) if int(r["episode"]) % every == first])
    length = min((len(r) for r in rows), default=0)
    return np.array([r[:length] for r in rows]).reshape(len(rows), length)
