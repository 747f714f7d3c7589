"""Driving one unit with data: time-series replay and the quasi-static sweep.

Both work on any :class:`cosim.engine.component.Unit` (an FMU via
:class:`cosim.units.fmu_unit.FmuUnit`, a rig, a Python test unit) and only use its
variable names and units, so they work on any FMU with the right variables.

*Replay* (time series): the unit is initialised with the inputs of the first
row, then stepped from one time stamp of the data to the next, with the
inputs held at the sample of the interval's start (``zoh``) or interpolated
linearly at every sub-step (``linear``; sub-steps no longer than ``step_size``).
The outputs are read at every time stamp, after that time stamp's input sample
is set (an output with direct feedthrough sees the input of its own instant).

*Quasi-static sweep* (characteristic).  In ``ramp`` mode the input moves at a
slow constant rate (``input_rate``) up until x reaches the top of the data's x
range, down until it reaches the bottom, and back to its start; x and y are
sampled every ``sample_interval`` (the right mode for a model with slow modes:
the rate sets the quasi-static error, a relation that holds at every instant
is exact at any rate).  In the staircase modes the input is ramped to a new
level over ``ramp_time`` and held for ``settle_time``; the outputs x and y are
sampled at the end of the hold.  In ``target_x`` mode the next level is predicted from
the last two settled points (secant continuation) so that x lands near evenly
spaced targets over the data's x range: first up to the top of the range, then
down to the bottom (the down branch retraces the up branch, so hysteresis shows
as a residual).  In ``input_levels`` mode the levels are given.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import si_units as unit_table
from ..engine.component import Unit
from ..errors import InputError, SimulationError
from .case import MAX_SWEEP_STEPS, Case, SweepSettings, target_settles


def variable_unit(unit: Unit, name: str, role: str, causalities: Sequence[str]) -> str | None:
    """The unit string of variable ``name``, checked to exist with one of ``causalities``."""
    var = unit.variables.get(name)
    if var is None:
        raise InputError(f"{unit.name}: {role} {name!r} is not a variable of the unit")
    if var.causality not in causalities:
        raise InputError(f"{unit.name}: {role} {name!r} is a{'n' if var.causality[0] in 'aeiou' else ''} "
                         f"{var.causality}, expected {' or '.join(causalities)}")
    return var.unit


def apply_parameters(unit: Unit, parameters: dict[str, Any], where: str) -> None:
    """Set parameters (and start values) by name, each cast to its variable's type."""
    values = {}
    for name, value in parameters.items():
        var = unit.variables.get(name)
        if var is None:
            raise InputError(f"{where}: {name!r} is not a variable of unit {unit.name!r}")
        try:
            values[name] = var.cast(value)
        except (TypeError, ValueError):
            raise InputError(f"{where}: {name} = {value!r} does not fit its type {var.type}") from None
    if values:
        unit.set(values)


def start_unit(unit: Unit, parameters: dict[str, Any], start: float, stop: float | None, where: str,
               first_inputs: dict[str, float]) -> None:
    unit.setup(start, stop)
    apply_parameters(unit, parameters, where)
    if first_inputs:
        unit.set(first_inputs)
    unit.enter_initialization()
    if first_inputs:
        unit.set(first_inputs)
    unit.exit_initialization()


def _finite(unit: Unit, names: Sequence[str], values: Sequence[float], t: float) -> list[float]:
    for name, value in zip(names, values, strict=True):
        if not math.isfinite(value):
            raise SimulationError(f"{unit.name}: output {name} is {value} at t = {t:.6g} s")
    return [float(v) for v in values]


# -- time series ----------------------------------------------------------------
def replay(unit: Unit, time: np.ndarray, inputs: dict[str, np.ndarray], outputs: Sequence[str],
           parameters: dict[str, Any], hold: str = "zoh", step_size: float | None = None,
           where: str = "case") -> dict[str, np.ndarray]:
    """Replay input samples at ``time`` into ``unit``; the outputs at every time stamp."""
    names = list(inputs)
    columns = [inputs[n] for n in names]
    outputs = list(outputs)
    read = unit.reader(outputs)
    write = unit.writer(names) if names else None
    result = np.empty((len(time), len(outputs)))
    duration = float(time[-1] - time[0])
    if step_size is not None and duration / step_size > MAX_SWEEP_STEPS:
        raise InputError(f"{where}: step_size = {step_size:g} s over the data's {duration:g} s is "
                         f"{duration / step_size:.3g} macro steps, more than {MAX_SWEEP_STEPS:.0e}: "
                         "raise step_size")
    start_unit(unit, parameters, float(time[0]), float(time[-1]), where,
               {n: float(c[0]) for n, c in zip(names, columns, strict=True)})
    result[0] = _finite(unit, outputs, read(), float(time[0]))
    for k in range(len(time) - 1):
        t0, t1 = float(time[k]), float(time[k + 1])
        substeps = 1 if step_size is None else max(1, math.ceil((t1 - t0) / step_size - 1e-9))
        h = (t1 - t0) / substeps
        for j in range(substeps):
            t = t0 + j * h
            if write is not None:
                if hold == "linear":
                    w = (t - t0) / (t1 - t0)
                    write([float(c[k] + w * (c[k + 1] - c[k])) for c in columns])
                else:
                    write([float(c[k]) for c in columns])
            unit.step(t, h)
        if write is not None:  # the sample at t1, so outputs with direct feedthrough see it
            write([float(c[k + 1]) for c in columns])
        result[k + 1] = _finite(unit, outputs, read(), t1)
    return {name: result[:, i] for i, name in enumerate(outputs)}


# -- quasi-static sweep -----------------------------------------------------------
@dataclass
class SweepPoint:
    input: float
    x: float
    y: list[float]
    time: float
    drift: float  # |x(end) - x(end - 10 % of the hold)|
    branch: str


@dataclass
class SweepRun:
    points: list[SweepPoint] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    steps: int = 0


class QuasiStaticSweep:
    """Holds the unit and the clock while the input moves from level to level."""

    def __init__(self, unit: Unit, settings: SweepSettings, x_name: str, y_names: Sequence[str],
                 parameters: dict[str, Any], input_factor: float = 1.0, where: str = "case") -> None:
        self.unit, self.s = unit, settings
        self.x_name, self.y_names = x_name, list(y_names)
        self.read = unit.reader([x_name, *self.y_names])
        self.write = unit.writer([settings.input])
        self.factor = input_factor  # case input unit -> the unit's input unit
        self.h = settings.step_size
        self.t = 0.0
        self.u = settings.input_start
        self.run = SweepRun()
        start_unit(unit, parameters, 0.0, None, where, {settings.input: self.u * self.factor})

    def settle_at(self, u_new: float, branch: str) -> SweepPoint:
        s, h = self.s, self.h
        n_ramp = max(0, round(s.ramp_time / h))
        n_hold = max(1, round(s.settle_time / h))
        u_old = self.u
        k = 0
        total = n_ramp + n_hold
        check_at = total - max(1, n_hold // 10)
        x_check = math.nan
        for k in range(total):
            u = u_old + (u_new - u_old) * (k + 1) / n_ramp if k < n_ramp else u_new
            self.write([u * self.factor])
            self.unit.step(self.t, h)
            self.t += h
            if k == check_at - 1:
                x_check = float(self.read()[0])
        self.run.steps += total
        self.u = u_new
        values = _finite(self.unit, [self.x_name, *self.y_names], self.read(), self.t)
        point = SweepPoint(u_new, values[0], values[1:], self.t, abs(values[0] - x_check), branch)
        self.run.points.append(point)
        return point

    def levels(self) -> SweepRun:
        self.settle_at(self.u, "start")
        for level in self.s.input_levels:
            self.settle_at(min(max(level, self.s.input_min), self.s.input_max), "levels")
        return self.run

    def ramp(self, x_low: float, x_high: float) -> SweepRun:
        """Ramp the input at ``input_rate`` up until x reaches the top of the range, down until it
        reaches the bottom, then back to the start; sample every ``sample_interval``."""
        s, h = self.s, self.h
        shrink = (1.0 - s.margin) / 2.0 * (x_high - x_low)
        every = max(1, round(s.sample_interval / h))
        limit = max(1, round(s.max_time / h))
        du = abs(s.input_rate) * h
        first = self.settle_at(self.u, "start")
        x = first.x
        legs = (("up", 1.0, x_high - shrink), ("down", -1.0, x_low + shrink), ("back", 0.0, 0.0))
        k_total = 0
        for branch, direction, goal in legs:
            if branch == "back":
                direction = 1.0 if self.u < s.input_start else -1.0
            sign = direction if s.input_rate > 0 else -direction
            k = 0
            while k_total < limit:
                if branch == "back":
                    if (self.u - s.input_start) * direction >= 0:
                        break
                elif direction * (x - goal) >= 0:
                    break
                u_next = min(max(self.u + sign * du, s.input_min), s.input_max)
                if u_next == self.u:
                    self.run.notes.append(f"{branch} branch: input bound {self.u:.6g} reached at x = {x:.6g}")
                    break
                self.u = u_next
                self.write([self.u * self.factor])
                self.unit.step(self.t, h)
                self.t += h
                k += 1
                k_total += 1
                values = self.read()
                x = float(values[0])
                if k % every == 0:
                    values = _finite(self.unit, [self.x_name, *self.y_names], values, self.t)
                    self.run.points.append(SweepPoint(self.u, values[0], values[1:], self.t, 0.0, branch))
            if k_total >= limit:
                self.run.notes.append(f"sweep stopped after max_time = {s.max_time:g} s")
                break
        self.run.steps += k_total
        return self.run

    def targets(self, x_low: float, x_high: float) -> SweepRun:
        """Aim x at evenly spaced targets over [x_low, x_high]: up, then down."""
        s = self.s
        span = x_high - x_low
        shrink = (1.0 - s.margin) / 2.0 * span
        grid = np.linspace(x_low + shrink, x_high - shrink, s.points)
        tol = 0.25 * (grid[1] - grid[0])
        first = self.settle_at(self.u, "start")
        up = [float(g) for g in grid if g > first.x + tol]
        down = [float(g) for g in grid[::-1] if g < (max(up) if up else first.x) - tol]
        history = [(first.input, first.x)]
        last_du = s.probe
        budget = target_settles(s.points)
        for branch, targets, direction in (("up", up, 1.0), ("down", down, -1.0)):
            for target in targets:
                if direction * (target - history[-1][1]) <= tol:
                    continue  # already passed on the way here
                if budget <= 0:
                    self.run.notes.append("sweep stopped: too many settles without reaching the targets")
                    return self.run
                u_next = self._predict(history, target, last_du, direction)
                if u_next is None:
                    self.run.notes.append(
                        f"{branch} branch: input bound reached at {self.u:.6g} before x reached {target:.6g}")
                    break
                point = self.settle_at(u_next, branch)
                budget -= 1
                if point.input != history[-1][0]:
                    last_du = point.input - history[-1][0]
                history.append((point.input, point.x))
                if (direction > 0 and point.x > x_high) or (direction < 0 and point.x < x_low):
                    break  # past the end of the data: the branch is done
                if direction * (point.x - target) < -tol:
                    # short of the target (a flat stretch): aim again before moving on
                    while budget > 0 and direction * (point.x - target) < -tol:
                        u_next = self._predict(history, target, last_du, direction)
                        if u_next is None:
                            break
                        point = self.settle_at(u_next, branch)
                        budget -= 1
                        if point.input != history[-1][0]:
                            last_du = point.input - history[-1][0]
                        history.append((point.input, point.x))
        return self.run

    def _predict(self, history: list[tuple[float, float]], target: float, last_du: float,
                 direction: float) -> float | None:
        s = self.s
        u, x = history[-1]
        du = None
        if len(history) >= 2:
            u0, x0 = history[-2]
            if u != u0 and x != x0:
                slope = (x - x0) / (u - u0)
                du = (target - x) / slope
        if du is None or not math.isfinite(du):
            du = 2.0 * last_du if len(history) >= 2 else last_du
            if len(history) >= 2 and (history[-1][1] - history[-2][1]) * direction < 0:
                du = -last_du  # moved the wrong way: turn round
        limit = 4.0 * max(abs(last_du), abs(s.probe))
        du = max(-limit, min(limit, du))
        u_next = min(max(u + du, s.input_min), s.input_max)
        if u_next == u:
            return None
        return u_next


def unit_factor(from_unit: str | None, to_unit: str | None, where: str) -> tuple[float, float]:
    if not from_unit or not to_unit:
        return 1.0, 0.0
    try:
        return unit_table.conversion(from_unit, to_unit)
    except unit_table.UnitError as exc:
        raise InputError(f"{where}: {exc}") from None


def sweep_case(unit: Unit, case: Case, parameters: dict[str, Any], x_range: tuple[float, float],
               y_names: Sequence[str]) -> SweepRun:
    s = case.sweep
    assert s is not None
    input_unit = variable_unit(unit, s.input, "sweep.input", ("input",))
    factor, offset = unit_factor(s.input_unit, input_unit, f"{case.path}: sweep.input_unit")
    if offset:
        raise InputError(f"{case.path}: sweep.input_unit {s.input_unit!r} converts with an offset: "
                         "not supported")
    driver = QuasiStaticSweep(unit, s, s.x.variable, y_names, parameters, factor, where=str(case.path))
    if s.mode == "input_levels":
        return driver.levels()
    if s.mode == "ramp":
        return driver.ramp(*x_range)
    return driver.targets(*x_range)
