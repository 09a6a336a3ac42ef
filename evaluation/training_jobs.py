"""Training for the paper's evaluation: the perceptron, Q-learning, PQLF, Table 12's variants, Fig. 5's seeds.

Every model is trained in its own job (a process pool of ``workers``); a job's summary carries its wall
time. The evaluated models (``models/ql``, ``models/pqlf``, ``models/pqlf-paper``) cycle through the nine
configurations. Fig. 5 and Table 12 are the paper's Regular100 experiments: their runs train on Regular100
alone, ``Budget.r100_episodes`` each, under ``models/regular100/<run>/<algo>/`` — ``s<k>`` for Fig. 5's
training seed k (``s0`` is also Table 12's default row), a variant's name for Table 12's other rows.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Final

import numpy as np

from evaluation.report import tables
from evaluation.report.published import TABLE12_SENSITIVITY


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
    """Train on this one configuration (e.g. "regular100", Fig. 5's); "" cycles the nine."""


def train_job(job: TrainJob) -> dict[str, Any]:
    """Train one model into ``job.out``; returns its summary (wall seconds included)."""
    from controller.mlp import DenseReluNetwork
    from training import pqlf, qlearning
    from training.rl_common import write_curves

    started = time.perf_counter()
    out = Path(job.out)
    if job.algo == "ql":
        ql_cfg = replace(qlearning.QLearningConfig(), episodes=job.episodes, max_steps=job.max_steps,
                         configuration=job.configuration)  # fmt: skip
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
    elif job.algo == "pqlf" and not job.configuration and not job.overrides:  # the evaluated, shipped PQLF
        from training import pqlf_evidence

        ev_cfg = replace(pqlf_evidence.EvidenceConfig(), episodes=job.episodes, max_steps=job.max_steps)
        patterns = pqlf_evidence.prior_patterns(DenseReluNetwork.load(Path(job.perceptron)), ev_cfg)
        result = pqlf_evidence.train(ev_cfg, job.seed, patterns)
        pqlf_evidence.write_result(result, ev_cfg, job.seed, patterns, out)
        history = result.history
    else:  # the TD learner (training.pqlf): Fig. 5's PQLF curves
        tuned: dict[str, Any] = dict(job.overrides)
        pq_cfg = replace(pqlf.PqlfConfig(), episodes=job.episodes, max_steps=job.max_steps,
                         configuration=job.configuration, **tuned)  # fmt: skip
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
    return [(tables.variant_name(param, value), ((field_of[param], value),))
            for param, values in TABLE12_SENSITIVITY.items() for value in values
            if not np.isclose(value, defaults[param])]  # fmt: skip


def paper_defaults() -> dict[str, float]:
    """α, γ, ε of the paper's recipe (0.01 / 0.9 / 0.01)."""
    from training.pqlf_paper import PaperPqlfConfig

    c = PaperPqlfConfig()
    return {"alpha": c.learning_rate, "gamma": c.gamma, "epsilon": c.epsilon}


def sensitivity_defaults() -> dict[str, float]:
    """α, γ, ε of the tuned PQLF."""
    from training.pqlf import PqlfConfig

    c = PqlfConfig()
    return {"alpha": c.learning_rate, "gamma": c.gamma, "epsilon": c.epsilon}


def table12_defaults(algo: str) -> dict[str, float]:
    """The α, γ, ε ``algo``'s Table 12 varies around: the paper's for pqlf-paper, the tuned PQLF's for pqlf."""
    return paper_defaults() if algo == "pqlf-paper" else sensitivity_defaults()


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
    """The evaluated PQLF's training episodes per evidence iteration (:mod:`training.pqlf_evidence`)."""
    train_max_steps: int
    curve_seeds: int
    """Training seeds of Fig. 5's Regular100-only runs, per algorithm (``s0`` … under ``models/regular100``)."""
    paper_episodes: int
    """The evaluated pqlf-paper model's episodes (the paper's 1000)."""
    r100_episodes: int
    """Each Regular100-only run (Fig. 5's seeds, Table 12's rows): fewer than the evaluated models', to fit
    ``make paper`` in 30 minutes on two cores."""


FULL = Budget(trials=30, max_ticks=3000, perceptron_epochs=1000, ql_episodes=600, pqlf_episodes=240,
              train_max_steps=1000, curve_seeds=5, paper_episodes=1000, r100_episodes=40)  # fmt: skip
QUICK = Budget(trials=1, max_ticks=500, perceptron_epochs=20, ql_episodes=9, pqlf_episodes=2, train_max_steps=150,
               curve_seeds=2, paper_episodes=2, r100_episodes=2)  # fmt: skip
REGULAR100: Final = "regular100"
"""The configuration of Fig. 5 and Table 12, and the models folder of their runs."""
CURVE_ALGOS: Final = ("ql", "pqlf", "pqlf-paper")
"""Fig. 5's algorithms."""


def r100_folder(models: Path, run: str) -> Path:
    """A Regular100-only run: ``s<k>`` for Fig. 5's training seed k (``s0`` is Table 12's default row), else a
    Table 12 variant's name."""
    return models / REGULAR100 / run


def training_jobs(models: Path, budget: Budget, seed: int, sensitivity: Sequence[str] = ("pqlf-paper",),
                  algos: Sequence[str] = CURVE_ALGOS) -> list[TrainJob]:  # fmt: skip
    """The evaluated models of ``algos``, Fig. 5's seeds and Table 12's variants of the ``sensitivity``
    algorithms (the longest jobs first: the evaluated PQLF's evidence, then the pqlf-paper runs)."""
    perceptron, r100, steps = str(models / "perceptron"), budget.r100_episodes, budget.train_max_steps
    episodes = {"ql": budget.ql_episodes, "pqlf": budget.pqlf_episodes, "pqlf-paper": budget.paper_episodes}
    jobs = []
    for algo in sorted(algos, key=lambda a: (a != "pqlf", a != "pqlf-paper")):
        jobs.append(TrainJob(algo, str(models / algo), seed, episodes[algo], steps, perceptron))
        jobs += [TrainJob(algo, str(r100_folder(models, f"s{k}") / algo), seed + k, r100, steps, perceptron, (),
                          REGULAR100) for k in range(budget.curve_seeds)]  # fmt: skip
        if algo in sensitivity:
            variants = sensitivity_variants(table12_defaults(algo))
            jobs += [TrainJob(algo, str(r100_folder(models, name) / algo), seed, r100, steps, perceptron, overrides,
                              REGULAR100) for name, overrides in variants]  # fmt: skip
    return jobs


def train_models(models: Path, budget: Budget, seed: int, workers: int, sensitivity: Sequence[str],
                 progress: Any = None, algos: Sequence[str] = CURVE_ALGOS) -> list[dict[str, Any]]:  # fmt: skip
    """Perceptron (if missing), then the :func:`training_jobs` in parallel; ``progress(n)`` after each job."""
    started = time.perf_counter()
    perceptron_dir = models / "perceptron"
    missing = not (perceptron_dir / "model.json").is_file()
    jobs = training_jobs(models, budget, seed, sensitivity, algos)
    if workers <= 1:
        if missing:
            train_perceptron_into(perceptron_dir, budget.perceptron_epochs, seed)
        summaries = [{"algo": "perceptron", "seconds": round(time.perf_counter() - started, 1)}]
        for job in jobs:
            summaries.append(train_job(job))
            if progress is not None:
                progress(1)
        return summaries
    with ProcessPoolExecutor(max_workers=workers) as pool:
        # Q-learning needs no perceptron: its jobs run beside the perceptron's training, the PQLFs after it
        perceptron = (
            pool.submit(train_perceptron_into, perceptron_dir, budget.perceptron_epochs, seed) if missing else None
        )
        futures = {i: pool.submit(train_job, job) for i, job in enumerate(jobs) if job.algo == "ql"}
        if perceptron is not None:
            perceptron.result()
        summaries = [{"algo": "perceptron", "seconds": round(time.perf_counter() - started, 1)}]
        futures |= {i: pool.submit(train_job, job) for i, job in enumerate(jobs) if i not in futures}
        for future in as_completed(futures.values()):  # counted as they finish; reported in job order
            future.result()
            if progress is not None:
                progress(1)
    return summaries + [futures[i].result() for i in range(len(jobs))]


def regular100_curves(models: Path, seeds: int, algo: str) -> np.ndarray:
    """Episode rewards (seeds × episodes) of ``algo``'s Regular100-only runs (Fig. 5's), per training seed found."""
    import csv

    rows = []
    for k in range(seeds):
        path = r100_folder(models, f"s{k}") / algo / "history.csv"
        if path.is_file():
            with path.open() as f:
                rows.append([float(r["reward"]) for r in csv.DictReader(f)])
    length = min((len(r) for r in rows), default=0)
    return np.array([r[:length] for r in rows]).reshape(len(rows), length)
