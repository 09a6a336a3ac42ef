"""Cheap, fully independent deep copies of the simulator's mutable objects.

Training deep-copies the environment mid-episode for every rollout, so a copy must be fast; ``copy.deepcopy``'s
generic walk spends most of its time on data that never changes (the scenario, the planning graph) or that holds
only immutable items (the trajectory log: tuples of floats). The helpers here let a class say which attributes it
shares (immutable), which it copies one level deep (containers of immutable items), and deep-copy the rest, so
an attribute added later is deep-copied unless someone decides otherwise.
"""

from __future__ import annotations

import copy
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")


def copy_generator(rng: np.random.Generator) -> np.random.Generator:
    """An independent generator in ``rng``'s exact state (its seed sequence too), about twice as fast as
    ``copy.deepcopy`` (which pickles the bit generator's state dict)."""
    bits = rng.bit_generator
    seq = bits.seed_seq
    if not isinstance(seq, np.random.SeedSequence):  # a generator not built from a seed: the generic way
        return copy.deepcopy(rng)
    twin = type(bits)(copy.deepcopy(seq))  # the seed sequence only matters to spawn(); kept exact
    twin.state = bits.state
    return np.random.Generator(twin)


def deepcopy_sharing(obj: T, memo: dict[int, Any], shared: frozenset[str], shallow: frozenset[str] = frozenset()) -> T:
    """A deep copy of ``obj`` (a plain ``__dict__`` object) that keeps the attributes in ``shared`` (immutable data)
    as they are, copies those in ``shallow`` (lists / dicts of immutable items) one level deep, and deep-copies
    every other attribute, generators through :func:`copy_generator`."""
    cls = type(obj)
    new = cls.__new__(cls)
    memo[id(obj)] = new
    attrs = new.__dict__
    for name, value in obj.__dict__.items():
        if name in shared:
            attrs[name] = value
        elif name in shallow:
            attrs[name] = copy.copy(value)
        elif isinstance(value, np.random.Generator):
            twin = memo.get(id(value))  # one generator referenced twice stays one generator
            if twin is None:
                twin = memo[id(value)] = copy_generator(value)
            attrs[name] = twin
        else:
            attrs[name] = copy.deepcopy(value, memo)
    return new
