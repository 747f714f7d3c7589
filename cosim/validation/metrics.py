"""Agreement metrics between a model signal and data, and the verdict against limits.

* ``rmse``: root mean square of the residual ``model - data``;
* ``nrmse``: ``rmse`` divided by the data's range ``max(data) - min(data)``;
* ``max_abs``: the largest ``|model - data|``, with the abscissa (time, or the
  swept input's value) and the data line where it occurs;
* ``r2``: coefficient of determination ``1 - SS_res / SS_tot``.

Limits: ``rmse``, ``nrmse`` and ``max_abs`` are upper bounds, ``r2`` a lower bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

#: limit name -> (metric attribute, True when the metric must stay at or below the limit)
LIMITS = {"rmse": ("rmse", True), "nrmse": ("nrmse", True), "max_abs": ("max_abs", True), "r2": ("r2", False)}


@dataclass
class SignalMetrics:
    name: str
    unit: str
    rmse: float
    nrmse: float
    max_abs: float
    r2: float
    worst_index: int
    worst_at: float  # abscissa of the worst point
    worst_model: float
    worst_data: float
    points: int
    worst_input: float | None = None  # the swept input's value at the worst point (characteristic)
    limits: dict[str, float] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.failures

    def as_dict(self) -> dict[str, float]:
        return {"rmse": self.rmse, "nrmse": self.nrmse, "max_abs": self.max_abs, "r2": self.r2}


def compare(name: str, unit: str, model: np.ndarray, data: np.ndarray, abscissa: np.ndarray) -> SignalMetrics:
    model = np.asarray(model, dtype=float)
    data = np.asarray(data, dtype=float)
    if model.shape != data.shape or model.size == 0:
        raise ValueError(f"{name}: model and data must be non-empty arrays of one shape")
    residual = model - data
    rmse = float(np.sqrt(np.mean(residual**2)))
    span = float(np.max(data) - np.min(data))
    nrmse = rmse / span if span > 0 else (0.0 if rmse == 0 else math.inf)
    ss_res = float(np.sum(residual**2))
    ss_tot = float(np.sum((data - np.mean(data)) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else (1.0 if ss_res == 0 else -math.inf)
    worst = int(np.argmax(np.abs(residual)))
    return SignalMetrics(
        name=name, unit=unit, rmse=rmse, nrmse=nrmse, max_abs=float(abs(residual[worst])), r2=r2,
        worst_index=worst, worst_at=float(abscissa[worst]), worst_model=float(model[worst]),
        worst_data=float(data[worst]), points=int(model.size),
    )


def check_limits(metrics: SignalMetrics, limits: dict[str, float], where: str = "case") -> SignalMetrics:
    """Fill ``metrics.failures`` with one sentence per violated limit."""
    for key in limits:
        if key not in LIMITS:
            raise InputError(f"{where}: unknown limit {key!r} (known: {', '.join(LIMITS)})")
    metrics.limits = dict(limits)
    metrics.failures = []
    for key, bound in limits.items():
        attr, upper = LIMITS[key]
        value = getattr(metrics, attr)
        ok = value <= bound if upper else value >= bound
        if not ok or math.isnan(value):
            relation = ">" if upper else "<"
            metrics.failures.append(f"{key} = {value:.6g} {relation} limit {bound!r}")
    return metrics
