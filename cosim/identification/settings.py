"""The ``[identify]`` table of a validation case.

::

    [identify]
    method = "output_error"          # or "equation_error"
    starts = 0                       # extra random starts (Latin hypercube in the bounds) for
                                     # output_error, beside the equation-error start (default 0
                                     # with [[identify.equations]], else 4)
    seed = 0                         # of those starts
    [[identify.parameters]]
    name = "I1"
    min = 1e-3                       # bounds (required)
    max = 0.1
    start = 1.16e-2                  # default: the case's [parameters] value, else the unit's
    outputs = ["theta_1"]            # outputs it affects (default: all); the Jacobian groups
                                     # parameters of disjoint outputs into one evaluation
    [[identify.equations]]           # second-order axes for the equation-error method
    output = "theta_1"               # the measured angle
    inertia = "I1"                   # parameter names; a name not estimated keeps its value
    damping = "B1"
    stiffness = "K1"
    coulomb = "Tsc1"
    torque = { T_1 = 1.0, tau_sw = "alpha1" }   # input -> gain (a number or a parameter name)
    cutoff_hz = 40.0                 # zero-phase low-pass applied to both sides of the equation
    criterion = "bic"                # structure choice: "bic" or "aic" (with [[identify.structures]])
    keep_structure = "NAME"          # no choice: fit this one of the structures; the others only
                                     # widen the robust intervals (structure sensitivity)
    [[identify.structures]]          # candidate model structures (output_error): each is fitted, the
    name = "sign friction, lags"     # one of the lowest criterion kept; none listed: the case's own
    set = { friction = "sign" }      # parameter values the structure fixes (not estimated)
    [[identify.structures.parameters]]   # parameters it estimates beside [[identify.parameters]]
    name = "T_1_lag"
    min = 0.0
    max = 0.02
    start = 1e-3
    outputs = ["theta_1"]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from ..errors import InputError

METHODS = ("output_error", "equation_error")
CRITERIA = ("bic", "aic")


@dataclass
class ParameterSpec:
    name: str
    low: float
    high: float
    start: float | None = None
    outputs: list[str] | None = None  # None: every output


@dataclass
class AxisEquation:
    output: str
    inertia: str
    damping: str
    stiffness: str
    coulomb: str
    torque: dict[str, float | str]
    cutoff_hz: float = 40.0


@dataclass
class Structure:
    """A candidate model structure: values it fixes, parameters it estimates beside the case's."""

    name: str
    fixed: dict[str, Any] = field(default_factory=dict)
    parameters: list[ParameterSpec] = field(default_factory=list)


@dataclass
class IdentifySettings:
    method: str = "output_error"
    parameters: list[ParameterSpec] = field(default_factory=list)
    equations: list[AxisEquation] = field(default_factory=list)
    starts: int = 0
    seed: int = 0
    structures: list[Structure] = field(default_factory=list)
    criterion: str = "bic"
    keep_structure: str | None = None

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]


#: most extra random starts (each is one least-squares fit over the whole replay)
MAX_STARTS = 64
#: largest magnitude of a parameter bound or start (a physical parameter; 1e308 bounds overflow the
#: scaled problem and hang LAPACK)
MAX_BOUND = 1e12
#: the seed of the random starts: a non-negative 64-bit integer
MAX_SEED = 2**63 - 1


def _number(where: str, key: str, value: Any, bound: float = MAX_BOUND) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{where}: {key} must be a finite number, not {value!r}")
    try:
        number = float(value)
    except OverflowError:
        raise InputError(f"{where}: {key} = {str(value)[:20]}... is beyond the range of a double") from None
    if not (math.isfinite(number) and abs(number) <= bound):
        raise InputError(f"{where}: {key} must be a finite number of magnitude at most {bound:g}, "
                         f"not {value!r}")
    return number


def _count(where: str, key: str, value: Any, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= high:
        raise InputError(f"{where}: {key} must be an integer from 0 to {high}, not {value!r}")
    return value


def _name(where: str, key: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"{where}: {key} must be a parameter name (a string), not {value!r}")
    return value


def _parameter(w: str, item: Any, outputs: set[str]) -> ParameterSpec:
    if not isinstance(item, dict) or not isinstance(item.get("name"), str):
        raise InputError(f"{w}: needs name = \"...\"")
    extra = sorted(set(item) - {"name", "min", "max", "start", "outputs"})
    if extra:
        raise InputError(f"{w}: unknown key(s) {', '.join(extra)} "
                         "(known: name, min, max, start, outputs)")
    if "min" not in item or "max" not in item:
        raise InputError(f"{w} ({item['name']}): needs bounds min and max")
    low, high = _number(w, "min", item["min"]), _number(w, "max", item["max"])
    if not low < high:
        raise InputError(f"{w} ({item['name']}): min {low} must be below max {high}")
    start = _number(w, "start", item["start"]) if "start" in item else None
    if start is not None and not low <= start <= high:
        raise InputError(f"{w} ({item['name']}): start {start} must lie within [min, max] = "
                         f"[{low}, {high}]")
    if item["name"] in outputs:
        raise InputError(f"{w}: {item['name']!r} is a compared output of the case, not a parameter")
    outs = item.get("outputs")
    if outs is not None:
        if not isinstance(outs, list) or not all(isinstance(o, str) for o in outs):
            raise InputError(f"{w}: outputs must be a list of output variable names")
        bad = sorted(set(outs) - outputs)
        if bad:
            raise InputError(f"{w}: outputs {', '.join(bad)} are not compared outputs of the case "
                             f"({', '.join(sorted(outputs))})")
    return ParameterSpec(item["name"], low, high, start, outs)


def _structures(where: str, raw: Any, outputs: set[str], names: list[str]) -> list[Structure]:
    if not isinstance(raw, list) or not raw:
        raise InputError(f"{where}: structures must be a list of [[identify.structures]] tables")
    result = []
    for i, item in enumerate(raw):
        w = f"{where} structures[{i}]"
        if not isinstance(item, dict) or not isinstance(item.get("name"), str):
            raise InputError(f"{w}: needs name = \"...\"")
        extra = sorted(set(item) - {"name", "set", "parameters"})
        if extra:
            raise InputError(f"{w} ({item['name']}): unknown key(s) {', '.join(extra)} "
                             "(known: name, set, parameters)")
        fixed = item.get("set", {})
        if not isinstance(fixed, dict):
            raise InputError(f"{w} ({item['name']}): set must be a table parameter = value")
        specs = [_parameter(f"{w} parameters[{j}]", p, outputs)
                 for j, p in enumerate(item.get("parameters", []))]
        clash = sorted((set(fixed) | {p.name for p in specs}) & set(names))
        if clash:
            raise InputError(f"{w} ({item['name']}): {', '.join(clash)} already estimated by "
                             "[[identify.parameters]]")
        both = sorted(set(fixed) & {p.name for p in specs})
        if both:
            raise InputError(f"{w} ({item['name']}): {', '.join(both)} both set and estimated")
        result.append(Structure(item["name"], dict(fixed), specs))
    if len({s.name for s in result}) != len(result):
        raise InputError(f"{where}: two structures have the same name")
    return result


def read_settings(case: Any) -> IdentifySettings:
    """The case's ``[identify]`` table, checked (errors name the case file and key)."""
    where = f"{case.path}: [identify]"
    table = case.identify
    if table is None:
        raise InputError(f"{case.path}: no [identify] table: which parameters to estimate?")
    if case.kind != "time_series":
        raise InputError(f"{case.path}: identification needs a time_series case, not {case.kind}")
    known = {"method", "parameters", "equations", "starts", "seed", "structures", "criterion",
             "keep_structure"}
    unknown = sorted(set(table) - known)
    if unknown:
        raise InputError(f"{where}: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    settings = IdentifySettings(method=str(table.get("method", "output_error")))
    if settings.method not in METHODS:
        raise InputError(f"{where}: method = {settings.method!r}: must be one of {', '.join(METHODS)}")
    outputs = {s.variable for s in case.outputs}
    raw = table.get("parameters", [])
    if not isinstance(raw, list) or not raw:
        raise InputError(f"{where}: needs [[identify.parameters]] (name, min, max)")
    for i, item in enumerate(raw):
        settings.parameters.append(_parameter(f"{where} parameters[{i}]", item, outputs))
    names = settings.names
    if len(set(names)) != len(names):
        raise InputError(f"{where}: a parameter is listed twice")
    equations = table.get("equations", [])
    if not isinstance(equations, list):
        raise InputError(f"{where}: equations must be an array of tables ([[identify.equations]])")
    for i, item in enumerate(equations):
        w = f"{where} equations[{i}]"
        need = ("output", "inertia", "damping", "stiffness", "coulomb", "torque")
        if not isinstance(item, dict) or any(k not in item for k in need):
            raise InputError(f"{w}: needs {', '.join(need)}")
        extra = sorted(set(item) - set(need) - {"cutoff_hz"})
        if extra:
            raise InputError(f"{w}: unknown key(s) {', '.join(extra)}")
        if item["output"] not in outputs:
            raise InputError(f"{w}: output {item['output']!r} is not a compared output of the case")
        torque = item["torque"]
        if not isinstance(torque, dict) or not torque:
            raise InputError(f"{w}: torque must be a table input = gain")
        gains: dict[str, float | str] = {}
        for name, gain in torque.items():
            gains[name] = _name(w, f"torque.{name}", gain) if isinstance(gain, str) else \
                _number(w, f"torque.{name}", gain)
        cutoff = _number(w, "cutoff_hz", item.get("cutoff_hz", 40.0))
        if not cutoff > 0:
            raise InputError(f"{w}: cutoff_hz must be > 0, not {cutoff!r}")
        settings.equations.append(AxisEquation(
            item["output"], *(_name(w, k, item[k]) for k in ("inertia", "damping", "stiffness", "coulomb")),
            gains, cutoff))
    if settings.method == "equation_error" and not settings.equations:
        raise InputError(f"{where}: method = 'equation_error' needs [[identify.equations]]")
    if "structures" in table:
        if settings.method != "output_error":
            raise InputError(f"{where}: structures need method = 'output_error'")
        settings.structures = _structures(where, table["structures"], outputs, names)
    if "keep_structure" in table:
        settings.keep_structure = str(table["keep_structure"])
        known_names = [st.name for st in settings.structures]
        if settings.keep_structure not in known_names:
            raise InputError(f"{where}: keep_structure = {settings.keep_structure!r} is none of the "
                             f"structures ({', '.join(map(repr, known_names)) or 'none listed'})")
    settings.criterion = str(table.get("criterion", "bic"))
    if settings.criterion not in CRITERIA:
        raise InputError(f"{where}: criterion = {settings.criterion!r}: must be one of {', '.join(CRITERIA)}")
    settings.starts = _count(where, "starts", table.get("starts", 0 if settings.equations else 4), MAX_STARTS)
    settings.seed = _count(where, "seed", table.get("seed", 0), MAX_SEED)
    return settings
