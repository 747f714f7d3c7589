"""The design of a sweep: every run's parameter values, from the factors, samples and seed.

Deterministic factors (levels) are crossed in a full-factorial grid, the first
factor varying slowest.  Random factors are drawn ``samples`` times (jointly:
draw ``j`` of every random factor goes into sample ``j``); every grid point is
run with the same ``samples`` draws (common random numbers, so grid points
compare without sampling noise).  Run ``i`` is grid point ``i // samples``
with sample ``i % samples``; with no random factor ``samples`` must be 1.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

from ..errors import InputError
from .spec import MAX_RUNS, Factor


@dataclass(frozen=True)
class Run:
    index: int
    parameters: dict[str, Any]  # instance.variable -> value


@dataclass
class Design:
    factors: list[Factor]
    samples: int
    seed: int
    runs: list[Run]
    units: dict[str, str] = field(default_factory=dict)  # instance.variable -> unit of the varied parameters
    metric_units: dict[str, str] = field(default_factory=dict)  # metric -> unit, where its expression says

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.factors]

    @property
    def grid_factors(self) -> list[Factor]:
        return [f for f in self.factors if not f.random]


def make_design(factors: list[Factor], samples: int | None = None, seed: int = 0) -> Design:
    if not factors:
        raise InputError("a sweep needs at least one --vary INSTANCE.VAR=SPEC")
    names = [f.name for f in factors]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise InputError(f"parameter(s) varied twice: {', '.join(dupes)}")
    random = [f for f in factors if f.random]
    grid = [f for f in factors if not f.random]
    if random and samples is None:
        raise InputError(f"{', '.join(f.name for f in random)}: a random SPEC needs --samples N")
    if not random and samples not in (None, 1):
        raise InputError("--samples applies to random SPECs (±P%, uniform(), normal()); "
                         "every factor here is a fixed list or range")
    n = samples if random else 1
    assert n is not None
    if n < 1:
        raise InputError("--samples must be at least 1")
    total = math.prod(len(f.levels) for f in grid) * n
    if total > MAX_RUNS:
        sizes = " x ".join([str(len(f.levels)) for f in grid] + ([f"{n} samples"] if random else []))
        raise InputError(f"the design has {total:.3g} runs ({sizes}), more than the bound of {MAX_RUNS}: "
                         "split the sweep (fewer levels or samples per sweep)")
    draws = {f.name: f.draw(n, seed) for f in random}
    runs = []
    index = 0
    for point in itertools.product(*(f.levels for f in grid)):
        fixed = dict(zip((f.name for f in grid), point, strict=True))
        for j in range(n):
            params = {}
            for f in factors:  # columns in the declared order
                params[f.name] = fixed[f.name] if f.name in fixed else draws[f.name][j]
            runs.append(Run(index, params))
            index += 1
    return Design(list(factors), n, seed, runs)
