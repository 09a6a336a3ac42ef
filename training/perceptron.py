"""The supervised perceptron: one hidden ReLU layer, softmax cross-entropy, minibatch gradient descent.

Read top to bottom: the config (the paper's hyperparameters are the defaults),
initialisation, one minibatch step, the epoch loop with early stopping, and
the result. All randomness comes from one seeded generator.

Imbalance: the split is stratified (see ``dataset``), and the loss weights each
sample by the inverse frequency of its class in the training set
(``class_weighting="balanced"``), so the rare all-blocked class pulls as hard
as the common clear class.

Verification over the finite domain (:class:`DomainRepairConfig`): the firmware sees whole cm, clamped
to the trained range, so after the paper's training every one of the ~10⁶ integer inputs is checked
against the table, and the inputs it gets wrong are trained on until none is left.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.domain import domain_points, integer_box
from controller.mlp import DenseLayer, DenseReluNetwork
from controller.steering import NUM_CLASSES, STEERING_TABLE, classify_many
from training.dataset import SENSOR_NAMES, Dataset, DatasetConfig, make_dataset

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DomainRepairConfig:
    """Counterexample-guided fine-tuning until the network agrees with the table on every integer input.

    The firmware sees whole cm, clamped to the trained range, so after the paper's training every one of
    the ~10⁶ integer inputs is checked against the table. Inputs where the network is wrong, or right by
    less than a logit margin (the fixed-point export's output error must not flip them), are added with
    their neighbours to the training set, weighted, and training continues; repeated until none is left
    or the round budget is spent. The Algorithm 2 dataset stays the training set; the domain only adds
    the points the network gets wrong.
    """

    max_rounds: int = 40
    """Budget of repair rounds; 0 skips the step (the domain is still checked and reported)."""
    epochs_per_round: int = 5
    """Epochs over the training set plus the counterexamples after each check."""
    margin: float = 1.0
    """A domain point counts as a counterexample unless the table's class leads every other logit by
    this much: ~20x the fixed-point export's worst output error (0.05), so quantisation cannot flip it."""
    weight: float = 4.0
    """Loss weight of a counterexample, relative to a training sample of the same class."""
    radius: int = 1
    """Neighbours within this many cm on every axis are added with each counterexample."""
    max_new_per_round: int = 2000
    """At most this many counterexamples (seeded draw) seed new points per round."""


@dataclass(frozen=True)
class PerceptronConfig:
    """Hyperparameters. Paper: lr 0.01, batch 64, up to 1000 epochs, gradient descent."""

    hidden: int = 16
    """Units in the single hidden layer (the paper does not give a size)."""
    learning_rate: float = 0.01
    """Step size (paper: 0.01)."""
    batch_size: int = 64
    """Minibatch size (paper: 64)."""
    max_epochs: int = 1000
    """Upper bound on epochs (paper: 1000)."""
    optimizer: str = "adam"
    """"adam" (default; β1 0.9, β2 0.999) or "sgd" (plain minibatch gradient descent).
    Plain SGD at lr 0.01 reaches only ~97 % in 1000 epochs on this task; Adam at the same
    learning rate reaches the accuracy the paper reports."""
    class_weighting: str = "balanced"
    """"balanced" (inverse class frequency) or "none"."""
    validation_fraction: float = 0.1
    """Share of the training set held back for early stopping (never the test set)."""
    patience: int = 0
    """Stop after this many epochs without a better validation loss; 0 (default) trains the full
    budget and keeps the epoch with the lowest training loss."""
    weight_decay: float = 0.0
    """L2 penalty on the weights (not the biases), added to the gradient."""
    l1_input: float = 1e-3
    """L1 penalty on the first layer's weights. It drives each hidden unit towards one sonar, so
    the 20 cm edge learnt where data is dense carries over to the sparse all-blocked corner
    (class 7, 0.8 % of samples); without it that corner is where the errors are."""
    input_low_cm: float = 0.0
    input_high_cm: float = 100.0
    """The trained input range: inputs are clamped to it inside the model."""
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    repair: DomainRepairConfig = field(default_factory=DomainRepairConfig)


@dataclass
class EpochRecord:
    epoch: int
    train_loss: float
    train_accuracy: float
    validation_loss: float
    test_accuracy: float


@dataclass
class RepairRound:
    """One check of the domain and the fine-tuning it triggered."""

    round: int
    disagreements: int
    """Domain points whose argmax is not the table's class, before this round's fine-tuning."""
    below_margin: int
    """Points wrong or right by less than the margin, before this round's fine-tuning."""
    added: int
    """Domain points newly added to the training set (counterexamples and neighbours)."""


@dataclass
class DomainReport:
    """The exhaustive check of the trained network on every integer input of its clamp box."""

    n_points: int
    agreement: float
    """Share of the domain where the argmax is the table's class (1.0: exact)."""
    disagreements: int
    below_margin: int
    min_margin: float
    """Smallest lead of the table's class over the other logits (negative: a disagreement)."""
    margin: float
    repair_rounds: int
    """Fine-tuning rounds it took (0: the paper's training alone was exact with the margin)."""
    n_added: int
    rounds: list[RepairRound]
    seconds: float


@dataclass
class TrainingResult:
    network: DenseReluNetwork
    history: list[EpochRecord]
    best_epoch: int
    stopped_early: bool
    seconds: float
    dataset: Dataset
    n_fit: int
    n_validation: int
    domain: DomainReport

    def summary(self, config: PerceptronConfig, seed: int) -> dict[str, Any]:
        y_test_pred = self.network.predict(self.dataset.x_test)
        y_train_pred = self.network.predict(self.dataset.x_train)
        return {
            "test_accuracy": accuracy(y_test_pred, self.dataset.y_test),
            "train_accuracy": accuracy(y_train_pred, self.dataset.y_train),
            "per_class_accuracy": per_class_accuracy(y_test_pred, self.dataset.y_test),
            "confusion_matrix": confusion_matrix(y_test_pred, self.dataset.y_test).tolist(),
            "epochs": len(self.history),
            "best_epoch": self.best_epoch,
            "stopped_early": self.stopped_early,
            "seed": seed,
            "n_train": len(self.dataset.y_train),
            "n_fit": self.n_fit,
            "n_validation": self.n_validation,
            "n_test": len(self.dataset.y_test),
            "seconds": round(self.seconds, 3),
            "domain": asdict(self.domain),
            "config": config_dict(config),
        }


def config_dict(config: PerceptronConfig) -> dict[str, Any]:
    return asdict(config)


def accuracy(predicted: NDArray[np.int64], truth: NDArray[np.int64]) -> float:
    return float(np.mean(predicted == truth))


def per_class_accuracy(predicted: NDArray[np.int64], truth: NDArray[np.int64]) -> dict[str, float | None]:
    """Recall per class, keyed by class id (``None`` for a class absent from ``truth``)."""
    result: dict[str, float | None] = {}
    for row in STEERING_TABLE:
        members = truth == row.class_id
        result[str(row.class_id)] = float(np.mean(predicted[members] == row.class_id)) if members.any() else None
    return result


def confusion_matrix(predicted: NDArray[np.int64], truth: NDArray[np.int64]) -> NDArray[np.int64]:
    """Rows: true class; columns: predicted class."""
    matrix = np.zeros((NUM_CLASSES, NUM_CLASSES), dtype=np.int64)
    np.add.at(matrix, (truth, predicted), 1)
    return matrix


# --- the network as plain arrays during training ------------------------------------------------


def init_params(n_in: int, hidden: int, n_out: int, rng: np.random.Generator) -> list[FloatArray]:
    """He-normal weights for the ReLU layer, Glorot for the output, zero biases."""
    w1 = rng.normal(0.0, np.sqrt(2.0 / n_in), size=(hidden, n_in))
    w2 = rng.normal(0.0, np.sqrt(2.0 / (hidden + n_out)), size=(n_out, hidden))
    return [w1, np.zeros(hidden), w2, np.zeros(n_out)]


def softmax_cross_entropy(
    params: list[FloatArray], u: FloatArray, y: NDArray[np.int64], weights: FloatArray
) -> tuple[float, list[FloatArray]]:
    """Weighted mean cross-entropy and its gradient for one batch of conditioned inputs."""
    w1, b1, w2, b2 = params
    z = u @ w1.T + b1
    h = np.maximum(z, 0.0)
    logits = h @ w2.T + b2
    logits -= logits.max(axis=1, keepdims=True)
    log_prob = logits - np.log(np.exp(logits).sum(axis=1, keepdims=True))
    norm = weights.sum()
    loss = float(-(weights * log_prob[np.arange(len(y)), y]).sum() / norm)
    grad_logits = np.exp(log_prob)
    grad_logits[np.arange(len(y)), y] -= 1.0
    grad_logits *= (weights / norm)[:, None]
    grad_h = grad_logits @ w2
    grad_z = grad_h * (z > 0)
    return loss, [grad_z.T @ u, grad_z.sum(0), grad_logits.T @ h, grad_logits.sum(0)]


class Optimizer:
    """Adam or plain gradient descent over a list of arrays, updated in place."""

    def __init__(self, kind: str, learning_rate: float, params: list[FloatArray]) -> None:
        if kind not in ("adam", "sgd"):
            raise ValueError(f"optimizer must be 'adam' or 'sgd', got {kind!r}")
        self.kind, self.lr, self.step_count = kind, learning_rate, 0
        self.m = [np.zeros_like(p) for p in params]
        self.v = [np.zeros_like(p) for p in params]

    def step(self, params: list[FloatArray], grads: list[FloatArray]) -> None:
        self.step_count += 1
        if self.kind == "sgd":
            for p, g in zip(params, grads, strict=True):
                p -= self.lr * g
            return
        beta1, beta2, eps = 0.9, 0.999, 1e-8
        c1, c2 = 1 - beta1**self.step_count, 1 - beta2**self.step_count
        for p, g, m, v in zip(params, grads, self.m, self.v, strict=True):
            m *= beta1
            m += (1 - beta1) * g
            v *= beta2
            v += (1 - beta2) * g * g
            p -= self.lr * (m / c1) / (np.sqrt(v / c2) + eps)


def add_penalties(params: list[FloatArray], grads: list[FloatArray], config: PerceptronConfig) -> None:
    """Regularisation gradients, in place: L2 on both weight matrices, L1 on the input layer."""
    if config.weight_decay:
        grads[0] += config.weight_decay * params[0]
        grads[2] += config.weight_decay * params[2]
    if config.l1_input:
        grads[0] += config.l1_input * np.sign(params[0])


def class_weights(labels: NDArray[np.int64], mode: str) -> FloatArray:
    if mode == "none":
        return np.ones(NUM_CLASSES)
    if mode != "balanced":
        raise ValueError(f"class weighting must be 'balanced' or 'none', got {mode!r}")
    counts = np.bincount(labels, minlength=NUM_CLASSES).astype(np.float64)
    return np.where(counts > 0, len(labels) / (NUM_CLASSES * np.maximum(counts, 1)), 0.0)


def to_network(params: list[FloatArray], config: PerceptronConfig, seed: int) -> DenseReluNetwork:
    w1, b1, w2, b2 = (p.copy() for p in params)
    return DenseReluNetwork(
        input_low=np.full(3, config.input_low_cm),
        input_high=np.full(3, config.input_high_cm),
        layers=[DenseLayer(w1, b1), DenseLayer(w2, b2)],
        input_names=list(SENSOR_NAMES),
        output_names=[row.name for row in STEERING_TABLE],
        metadata={"kind": "perceptron", "seed": seed, "config": config_dict(config)},
    )


def train(
    config: PerceptronConfig,
    seed: int,
    on_epoch: Callable[[EpochRecord], None] | None = None,
) -> TrainingResult:
    """Draw the dataset, train, and return the network with the best validation loss."""
    started = time.perf_counter()
    rng = np.random.default_rng(seed)
    data = make_dataset(config.dataset, seed=int(rng.integers(2**31)))
    n_val = round(len(data.y_train) * config.validation_fraction) if config.patience > 0 else 0
    fit_x, fit_y = data.x_train[n_val:], data.y_train[n_val:]
    val_x, val_y = data.x_train[:n_val], data.y_train[:n_val]

    params = init_params(3, config.hidden, NUM_CLASSES, rng)
    conditioner = to_network(params, config, seed)  # only its input conditioning is used here
    u_fit, u_val, u_test = (conditioner.condition(x) for x in (fit_x, val_x, data.x_test))
    weights = class_weights(fit_y, config.class_weighting)
    optimizer = Optimizer(config.optimizer, config.learning_rate, params)

    history: list[EpochRecord] = []
    best_loss, best_epoch, best_params = np.inf, 0, [p.copy() for p in params]
    stopped_early = False
    fit_weights = weights[fit_y]
    for epoch in range(1, config.max_epochs + 1):
        run_epoch(params, optimizer, (u_fit, fit_y, fit_weights), config, rng)
        record = evaluate_epoch(epoch, params, (u_fit, fit_y), (u_val, val_y), (u_test, data.y_test), weights)
        history.append(record)
        if on_epoch is not None:
            on_epoch(record)
        monitored = record.validation_loss if n_val else record.train_loss
        if monitored < best_loss:
            best_loss, best_epoch, best_params = monitored, epoch, [p.copy() for p in params]
        elif config.patience > 0 and epoch - best_epoch >= config.patience:
            stopped_early = True
            break
    domain = repair_on_domain(best_params, optimizer, config, rng, conditioner, (u_fit, fit_y, weights))
    network = to_network(best_params, config, seed)
    return TrainingResult(
        network, history, best_epoch, stopped_early, time.perf_counter() - started, data, len(fit_y), n_val, domain
    )


def run_epoch(
    params: list[FloatArray],
    optimizer: Optimizer,
    samples: tuple[FloatArray, NDArray[np.int64], FloatArray],
    config: PerceptronConfig,
    rng: np.random.Generator,
) -> None:
    """One pass over (conditioned inputs, labels, per-sample loss weights) in shuffled minibatches."""
    u, y, w = samples
    order = rng.permutation(len(y))
    for start in range(0, len(order), config.batch_size):
        batch = order[start : start + config.batch_size]
        _, grads = softmax_cross_entropy(params, u[batch], y[batch], w[batch])
        add_penalties(params, grads, config)
        optimizer.step(params, grads)


# --- verification over the finite input domain --------------------------------------------------

_CHUNK = 1 << 16


def domain_margins(params: list[FloatArray], u: FloatArray, labels: NDArray[np.int64]) -> FloatArray:
    """Per point: the table class's logit minus the best other logit (in chunks: the domain is ~10⁶)."""
    w1, b1, w2, b2 = params
    result = np.empty(len(labels))
    for start in range(0, len(labels), _CHUNK):
        y = labels[start : start + _CHUNK]
        logits = np.maximum(u[start : start + _CHUNK] @ w1.T + b1, 0.0) @ w2.T + b2
        rows = np.arange(len(y))
        own = logits[rows, y].copy()
        logits[rows, y] = -np.inf
        result[start : start + _CHUNK] = own - logits.max(axis=1)
    return result


def neighbour_indices(points: NDArray[np.int64], low: list[int], high: list[int], radius: int) -> NDArray[np.int64]:
    """Lexicographic domain indices of every point within ``radius`` on each axis of ``points`` (clipped)."""
    lo, hi = np.array(low), np.array(high)
    strides = np.cumprod([1, *(hi - lo + 1)[::-1][:-1]])[::-1]
    offsets = np.array(list(itertools.product(range(-radius, radius + 1), repeat=len(low))))
    near = np.clip(points[:, None, :] + offsets[None, :, :], lo, hi).reshape(-1, len(low))
    return np.unique((near - lo) @ strides)


def repair_on_domain(
    params: list[FloatArray],
    optimizer: Optimizer,
    config: PerceptronConfig,
    rng: np.random.Generator,
    conditioner: DenseReluNetwork,
    fit: tuple[FloatArray, NDArray[np.int64], FloatArray],
) -> DomainReport:
    """Check every integer input of the clamp box; fine-tune ``params`` in place on the counterexamples.

    ``fit`` is (conditioned training inputs, labels, class weights). Counterexamples are points
    whose table class does not lead by ``config.repair.margin``; each round adds up to
    ``max_new_per_round`` of them (a seeded draw) with their neighbours to the training set.
    """
    started = time.perf_counter()
    repair = config.repair
    low, high = integer_box(conditioner.input_low.tolist(), conditioner.input_high.tolist())
    points = domain_points(low, high)
    labels = classify_many(points.astype(np.float64))
    u_domain = conditioner.condition(points)
    u_fit, fit_y, class_w = fit
    taken = np.zeros(len(points), dtype=bool)
    rounds: list[RepairRound] = []
    margins = domain_margins(params, u_domain, labels)
    while len(rounds) < repair.max_rounds and np.any(margins < repair.margin):
        failing = np.flatnonzero(margins < repair.margin)
        seeds = rng.choice(failing, size=min(len(failing), repair.max_new_per_round), replace=False)
        new = neighbour_indices(points[np.sort(seeds)], low, high, repair.radius)
        new = new[~taken[new]]
        taken[new] = True
        extra = np.flatnonzero(taken)
        samples = (
            np.concatenate([u_fit, u_domain[extra]]),
            np.concatenate([fit_y, labels[extra]]),
            np.concatenate([class_w[fit_y], class_w[labels[extra]] * repair.weight]),
        )
        for _ in range(repair.epochs_per_round):
            run_epoch(params, optimizer, samples, config, rng)
        wrong = int(np.sum(margins < 0))
        rounds.append(RepairRound(len(rounds) + 1, wrong, len(failing), len(new)))
        margins = domain_margins(params, u_domain, labels)
    network_pred = to_network(params, config, 0).predict(points)
    disagreements = int(np.sum(network_pred != labels))
    return DomainReport(
        n_points=len(points),
        agreement=1.0 - disagreements / len(points),
        disagreements=disagreements,
        below_margin=int(np.sum(margins < repair.margin)),
        min_margin=float(margins.min()),
        margin=repair.margin,
        repair_rounds=len(rounds),
        n_added=int(taken.sum()),
        rounds=rounds,
        seconds=round(time.perf_counter() - started, 3),
    )


def evaluate_epoch(
    epoch: int,
    params: list[FloatArray],
    fit: tuple[FloatArray, NDArray[np.int64]],
    val: tuple[FloatArray, NDArray[np.int64]],
    test: tuple[FloatArray, NDArray[np.int64]],
    weights: FloatArray,
) -> EpochRecord:
    def loss_and_accuracy(u: FloatArray, y: NDArray[np.int64]) -> tuple[float, float]:
        if len(y) == 0:
            return float("nan"), float("nan")
        loss, _ = softmax_cross_entropy(params, u, y, weights[y])
        w1, b1, w2, b2 = params
        predicted = (np.maximum(u @ w1.T + b1, 0.0) @ w2.T + b2).argmax(axis=1)
        return loss, float(np.mean(predicted == y))

    train_loss, train_acc = loss_and_accuracy(*fit)
    val_loss, _ = loss_and_accuracy(*val)
    _, test_acc = loss_and_accuracy(*test)
    return EpochRecord(epoch, train_loss, train_acc, val_loss, test_acc)
