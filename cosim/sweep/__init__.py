"""``cosim sweep``: parameter sweeps and Monte Carlo studies on dask.distributed.

* :mod:`.spec` parses a SPEC (list, range, ±band, uniform, normal);
* :mod:`.design` crosses the factors (full factorial x Monte Carlo samples);
* :mod:`.execute` is one run in a worker (simulate + metrics, errors recorded);
* :mod:`.runner` runs the design on a LocalCluster / existing cluster / serially;
* :mod:`.output` writes rows as they arrive and resumes from the file;
* :mod:`.expressions` evaluates user metrics; :mod:`.plot` draws results;
* :mod:`.sweep_file` reads TOML sweep files; :mod:`.studies` makes the README's figures.

Programmatic use (the local cluster spawns worker processes that re-import the
calling script: guard it with ``if __name__ == "__main__":``)::

    from cosim.sweep import sweep
    if __name__ == "__main__":
        summary = sweep("sbw_slalom.ssp", {"sbw_plant.I1": "±30%"}, samples=8, seed=1,
                        stop_time=2.0, workers=2, output=Path("out.csv"))
        print("\n".join(summary.lines()))
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from ..errors import InputError
from .design import Design, make_design
from .execute import SAMPLE_MAX_STEP_WALL_TIME, SAMPLE_MAX_WALL_TIME, RunSettings, SystemRef
from .runner import SweepSummary, run_sweep
from .spec import parse_spec


def system_path(system: str | Path) -> Path:
    """An SSP path: an existing file/folder, or a bundled system built on demand."""
    path = Path(system)
    if path.exists():
        return path
    try:
        from ..export.systems import resolve_system
    except ImportError as exc:
        raise InputError(f"{system}: no such file, and bundled systems are unavailable ({exc})") from None
    return Path(resolve_system(str(system)))


class SystemParameters:
    """Nominal values and checks of ``instance.variable`` names of one system.

    The nominal value is the ``--set`` value, else the SSP's parameter set, else
    the FMU's start value.
    """

    def __init__(self, path: Path, parameter_set: str | None, fixed: Mapping[str, Any],
                 bindings: str = "ssp") -> None:
        from ..ssp import load_ssp

        self.system = load_ssp(path, bindings)
        self.values = self.system.parameter_values(parameter_set)
        self.fixed = fixed
        self._variables: dict[str, dict] = {}

    def variables(self, instance: str) -> dict:
        if instance not in self._variables:
            unit = self.system.components[instance].make_unit()
            try:
                self._variables[instance] = dict(unit.variables)
            finally:
                unit.close()
        return self._variables[instance]

    def __call__(self, name: str) -> float:
        inst, var = self.system.split_name(name)
        if name in self.fixed:
            return _as_float(name, self.fixed[name])
        if (inst, var) in self.values:
            return _as_float(name, self.values[(inst, var)])
        return _as_float(name, self.variables(inst)[var].start)

    def check(self, name: str) -> None:
        inst, var = self.system.split_name(name)
        variable = self.variables(inst).get(var)
        if variable is None:
            from ..spelling import did_you_mean

            raise InputError(f"{name}: component {inst!r} has no variable {var!r}"
                             f"{did_you_mean(var, self.variables(inst))}")
        if variable.causality not in ("parameter", "input"):
            article = "an" if variable.causality[0] in "aeiou" else "a"
            raise InputError(f"{name}: {var!r} is {article} {variable.causality}; only parameters "
                             "(and start values of inputs) can be set")

    def check_value(self, name: str, value: Any, where: str) -> None:
        """``value`` converts to the variable's type (else every run would fail on it)."""
        inst, var = self.system.split_name(name)
        variable = self.variables(inst)[var]
        try:
            variable.cast(value)
        except (TypeError, ValueError):
            text, shown = str(value), repr(value)
            if len(shown) > 40:  # an integer of 400 digits
                text = shown = shown[:37] + "..."
            if variable.type == "Enumeration" and getattr(variable, "items", ()):
                raise InputError(f"{where} {name}={text}: {shown} is not an item of the Enumeration; "
                                 f"allowed values: {variable.choices()}") from None
            article = "an" if variable.type[0] in "AEIOU" else "a"
            raise InputError(f"{where} {name}={text}: {shown} is not a valid {variable.type} "
                             f"({name} is {article} {variable.type} {variable.causality})") from None

    def unit(self, name: str) -> str:
        inst, var = self.system.split_name(name)
        return getattr(self.variables(inst).get(var), "unit", None) or ""

    def dummy_columns(self) -> dict[str, Any]:
        """A column of ones for every variable of every component (a superset of what a run records)."""
        import numpy as np

        columns: dict[str, Any] = {"time": np.arange(3.0)}
        for inst in self.system.components:
            for var in self.variables(inst):
                columns[f"{inst}.{var}"] = np.ones(3)
        return columns

    def close(self) -> None:
        self.system.close()


def _as_float(name: str, value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: nominal value {value!r} is not a number: a band needs a numeric "
                         "parameter") from None


def _column_units(nominal: SystemParameters) -> Callable[[str], str]:
    """name -> unit of a result column ("" when the name is no variable)."""
    def unit(name: str) -> str:
        try:
            return nominal.unit(name)
        except Exception:  # noqa: BLE001 - not instance.variable, or no such component
            return ""
    return unit


def prepare(system: str | Path, vary: Mapping[str, Any], samples: int | None = None, seed: int = 0,
            stop_time: float | None = None, step_size: float | None = None, start_time: float | None = None,
            algorithm: str = "gauss-seidel", parameter_set: str | None = None,
            parameter_bindings: str = "ssp",
            fixed: Mapping[str, Any] | None = None, metrics: Mapping[str, str] | None = None,
            system_metrics: bool = True, trajectories: str | Path | None = None,
            record: list[str] | None = None, max_wall_time: float | None = SAMPLE_MAX_WALL_TIME,
            max_step_wall_time: float | None = SAMPLE_MAX_STEP_WALL_TIME, unit_loader: str = "auto",
            reuse_units: bool = True) -> tuple[Design, RunSettings]:
    """The design and the per-run settings of a sweep (checks names against the system).

    ``unit_loader``: auto | binary | python (``cosim run --unit-loader``); ``reuse_units``: every worker
    keeps the system's units across its runs, reset between them (:mod:`cosim.units.unit_pool`).
    """
    from ..simulation import time_axis
    from ..units.provenance import LOADERS
    from .expressions import Expression

    if unit_loader not in LOADERS:
        raise InputError(f"--unit-loader {unit_loader!r}: choose from {', '.join(LOADERS)}")

    path = system_path(system)
    fixed = dict(fixed or {})
    nominal = SystemParameters(path, parameter_set, fixed, parameter_bindings)
    try:
        time_axis(nominal.system, start_time, stop_time, step_size)  # bad times: one error, not N failed runs
        for name in list(vary) + list(fixed):
            nominal.check(name)
        factors = [parse_spec(name, spec, nominal) for name, spec in vary.items()]
        for factor in factors:
            for level in factor.levels:
                nominal.check_value(factor.name, level, "--vary")
        for name, value in fixed.items():
            nominal.check_value(name, value, "--set")
        units = {name: unit for name in list(vary) + list(fixed) if (unit := nominal.unit(name))}
        column_unit = _column_units(nominal)
        metric_units: dict[str, str] = {}
        # parse now, and try on a column per variable: a typo is an input error, not 200 failed runs
        expressions = [Expression(name, text) for name, text in (metrics or {}).items()]
        columns = nominal.dummy_columns() if expressions else {}
        for expression in expressions:
            if (unit := expression.unit(column_unit)) is not None:
                metric_units[expression.name] = unit  # the metric axis of 'cosim sweep plot'
            try:
                expression.evaluate(columns)
            except InputError as exc:
                if "no result column" in str(exc):
                    raise
            except Exception:  # noqa: BLE001 - values of the dummy columns are meaningless
                pass
    finally:
        nominal.close()
    design = make_design(factors, samples, seed)
    design.units = units
    design.metric_units = metric_units
    settings = RunSettings(
        system=SystemRef.from_path(path), stop_time=stop_time, step_size=step_size, start_time=start_time,
        algorithm=algorithm, parameter_set=parameter_set, parameter_bindings=parameter_bindings,
        fixed=tuple(fixed.items()),
        expressions=tuple((metrics or {}).items()), system_metrics=system_metrics,
        trajectories=str(trajectories) if trajectories else None, record=tuple(record) if record else None,
        max_wall_time=max_wall_time, max_step_wall_time=max_step_wall_time,
        unit_loader=unit_loader, reuse_units=bool(reuse_units),
    )
    return design, settings


def sweep(system: str | Path, vary: Mapping[str, Any], *, output: Path | None = None, workers: int = 2,
          scheduler: str | None = None, serial: bool = False, fresh: bool = False, retry_failed: bool = False,
          progress: bool = False, **options: Any) -> SweepSummary:
    design, settings = prepare(system, vary, **options)
    return run_sweep(design, settings, output, workers=workers, scheduler=scheduler, serial=serial,
                     fresh=fresh, retry_failed=retry_failed, progress=progress)


__all__ = ["Design", "RunSettings", "SweepSummary", "make_design", "prepare", "run_sweep", "sweep"]
