"""The fixed-step master: initialization, Gauss-Seidel and Jacobi stepping.

The master works on :class:`~cosim.engine.component.Unit` objects and a flat value
table: every output it needs (connected or recorded) has a slot in one Python
list, refreshed by one prepared reader per unit and type after the unit steps;
every unit's inputs are written by one prepared writer per type, gathering
their slots (with the connection's affine map where it is not the identity).

Algorithms (``algorithm=``):

``gauss-seidel`` (default)
    Units step one after another in an order computed from the connections
    and the output dependencies; a unit's inputs are written from the freshest
    values right before it steps, so a controller stepping after the plant
    sees the plant's new outputs in the same macro step.  A connection into
    an input with direct feedthrough forces its source earlier; a loop of
    such dependencies at variable level (an algebraic loop) is an
    :class:`~cosim.errors.InputError` naming the loop.

``jacobi``
    libcosim's fixed-step semantics: every unit steps on the values
    transferred at the end of the previous macro step, then outputs are read
    and transferred.  A unit with step multiple ``m`` steps every ``m`` macro
    steps with ``m * h``; a connection transfers when the step counter is a
    multiple of the lcm of both ends' multiples.

Initialization: start values and parameters are set after ``setup``; in
initialization mode every unit's outputs are read, then propagated through
feedthrough chains (Jacobi: N rounds of transfer-set-get as libcosim does;
Gauss-Seidel: passes in its order until nothing changes); then
initialization mode is left and the outputs are read and transferred once
more.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from operator import itemgetter
from typing import Any, Protocol

from ..errors import InputError, SimulationError
from .component import Unit, Variable
from .system import Connection, System

ALGORITHMS = ("gauss-seidel", "jacobi")
_SOURCE_CAUSALITIES = ("output", "local", "calculatedParameter", "parameter")
_TARGET_CAUSALITIES = ("input", "parameter")


class Observer(Protocol):
    """Receives the recorded values; see :mod:`cosim.engine.observers`."""

    def start(self, columns: list[str], units: dict[str, str | None]) -> None: ...

    def sample(self, time: float, values: Sequence[Any]) -> None: ...

    def finish(self) -> None: ...


@dataclass
class RunStats:
    steps: int = 0
    start_time: float = 0.0
    end_time: float = 0.0
    wall_time: float = 0.0
    init_wall_time: float = 0.0
    unit_time: dict[str, float] = field(default_factory=dict)  # wall time inside each unit's calls
    record_time: float = 0.0  # wall time spent recording results (CSV, memory)
    wait_time: float = 0.0  # wall time spent waiting for real-time deadlines
    overruns: int = 0  # real-time deadlines missed
    scheduling: str = ""  # what the paced loop's real-time priority request got ("": none asked)

    @property
    def simulated_time(self) -> float:
        return self.end_time - self.start_time

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.simulated_time / self.wall_time if self.wall_time > 0 else math.inf

    @property
    def time_in_units(self) -> float:
        return sum(self.unit_time.values())

    @property
    def overhead_share(self) -> float:
        """Share of the stepping wall time spent outside unit calls (the master's own cost).

        Time spent waiting for real-time deadlines is not counted (it is idle time).
        """
        busy = self.wall_time - self.wait_time
        return max(0.0, 1.0 - self.time_in_units / busy) if busy > 0 else 0.0

    @property
    def algorithm_share(self) -> float:
        """Like :attr:`overhead_share`, without the time spent recording results."""
        busy = self.wall_time - self.wait_time
        if busy <= 0:
            return 0.0
        return max(0.0, 1.0 - (self.time_in_units + self.record_time) / busy)


def pattern_matches(pattern: str, name: str) -> bool:
    """fnmatch with ``*``/``?`` wildcards; brackets are literal (``q[1]``).

    A base name (``arm.q``) also matches its vector elements (``arm.q[1]``).
    """
    if pattern == name:
        return True
    escaped = pattern.replace("[", "\0").replace("]", "[]]").replace("\0", "[[]")
    if fnmatchcase(name, escaped):
        return True
    base = name.split("[", 1)[0]
    return base != name and fnmatchcase(base, escaped)


def _whole_nanoseconds(start: float, step: float) -> tuple[int, int] | None:
    """(start, step) in integer nanoseconds if both are whole nanoseconds, else None."""
    s_ns, h_ns = round(start * 1e9), round(step * 1e9)
    if h_ns > 0 and abs(start * 1e9 - s_ns) < 1e-3 and abs(step * 1e9 - h_ns) < 1e-6 * max(1, h_ns):
        return s_ns, h_ns
    return None


def _lcm(a: int, b: int) -> int:
    return a * b // math.gcd(a, b)


def _gather(slots: list[int], maps: list[tuple[float, float]]) -> Callable[[list[Any]], list[Any]]:
    """A fast function picking ``slots`` from the value table (a tuple), applying affine maps."""
    if all(f == 1.0 and o == 0.0 for f, o in maps):
        if len(slots) == 1:
            (s,) = slots
            return lambda values: (values[s],)
        return itemgetter(*slots)  # a tuple of the values
    triples = [(s, f, o) for s, (f, o) in zip(slots, maps, strict=True)]
    return lambda values: tuple([values[s] * f + o for s, f, o in triples])


def _unless_unchanged(writer: Callable[[Sequence[Any]], None]) -> Callable[[Sequence[Any]], None]:
    """``writer`` that skips a call with the same values as the last one.

    An FMU keeps an input until it is set again, so an unchanged set only
    costs a call (and, in many FMUs, a recomputation of the outputs).
    """
    last: list[Any] = [None]

    def write(values: Sequence[Any]) -> None:
        if values != last[0]:
            writer(values)
            last[0] = values

    return write


@dataclass
class _UnitPlan:
    unit: Unit
    multiple: int
    readers: list[tuple[Callable[[], list[Any]], int, int]] = field(default_factory=list)
    # (writer, gather, lcm of source/target multiples) per input group
    writers: list[tuple[Callable[[Sequence[Any]], None], Callable[[list[Any]], Any], int]] = field(
        default_factory=list)
    time: float = 0.0
    reader_names: list[list[str]] = field(default_factory=list)
    writer_names: list[list[str]] = field(default_factory=list)
    #: the writers' gathers without input modifiers (:meth:`Master.set_input_modifier`)
    gathers: list[Callable[[list[Any]], Any]] = field(default_factory=list)
    #: the unit's fused step (set inputs, step, get outputs in one call; see :meth:`Master._fuse`):
    #: (call, gather of its inputs, slice of its outputs in the value table), or None
    fused: tuple[Callable[[Sequence[Any], float, float], list[Any]], Callable[[list[Any]], Any], int, int] \
        | None = None


class Master:
    """Runs a :class:`~cosim.engine.system.System` whose units are instantiated already."""

    def __init__(
        self,
        system: System,
        units: dict[str, Unit],
        step_size: float,
        algorithm: str = "gauss-seidel",
        record: Iterable[str] | None = None,
        step_multiples: dict[str, int] | None = None,
        also_record: Iterable[tuple[str, str]] = (),
    ) -> None:
        if algorithm not in ALGORITHMS:
            raise InputError(f"unknown algorithm {algorithm!r} (choose {' or '.join(ALGORITHMS)})")
        if not (step_size > 0 and math.isfinite(step_size)):
            raise InputError(f"step size {step_size!r} must be positive")
        self.system = system
        self.units = units
        self.step_size = float(step_size)
        self.algorithm = algorithm
        multiples = {name: comp.step_multiple for name, comp in system.components.items()}
        multiples.update(step_multiples or {})
        self.multiples = {name: max(1, int(multiples.get(name, 1))) for name in units}
        self.connections = list(system.connections)
        self._check_connections()
        self.order = self._order()
        self.record_patterns = list(record) if record else None
        #: variables recorded besides ``record`` (what a scenario or the console changes)
        self.also_record = [tuple(v) for v in also_record]
        #: input modifiers by unit (:meth:`set_input_modifier`)
        self._modifiers: dict[str, dict[str, Callable[[Any], Any]]] = {}
        self._build_tables()
        self.stats = RunStats()
        self._ns: tuple[int, int] | None = None
        self._h1 = self.step_size  # the step of a unit with multiple 1 (set again by initialize)

    # -- checks -----------------------------------------------------------------
    def variable(self, instance: str, name: str, where: str = "") -> Variable:
        unit = self.units.get(instance)
        prefix = f"{where}: " if where else ""
        if unit is None:
            raise InputError(f"{prefix}no component {instance!r} (components: {', '.join(self.units)})")
        var = unit.variables.get(name)
        if var is None:
            from ..spelling import did_you_mean

            raise InputError(f"{prefix}component {instance!r} has no variable {name!r}"
                             f"{did_you_mean(name, unit.variables)}")
        return var

    def _check_connections(self) -> None:
        seen: dict[tuple[str, str], Connection] = {}
        for c in self.connections:
            where = c.where or str(c)
            src = self.variable(*c.start, where=where)
            dst = self.variable(*c.end, where=where)
            if src.causality not in _SOURCE_CAUSALITIES:
                raise InputError(f"{where}: {c.source} is an {src.causality}; a connection starts at an "
                                 "output "
                                 f"(connects {src.causality} to {dst.causality})")
            if dst.causality not in _TARGET_CAUSALITIES:
                raise InputError(f"{where}: {c.target} is an {dst.causality}; a connection ends at an input "
                                 f"(connects {src.causality} to {dst.causality})")
            if src.type != dst.type and {src.type, dst.type} != {"Integer", "Enumeration"}:
                raise InputError(f"{where}: type mismatch: {c.source} is {src.type}, "
                                 f"{c.target} is {dst.type}")
            if c.end in seen:
                raise InputError(f"{where}: input {c.target} is connected twice ({seen[c.end]} and {c})")
            seen[c.end] = c

    # -- ordering ---------------------------------------------------------------
    def _feedthrough(self, instance: str, declared_only: bool = False) -> dict[str, list[str]]:
        """Output -> its direct-feedthrough inputs, for one unit.

        An output without declared dependencies is assumed to depend on every
        input (FMI 2.0's default) unless ``declared_only``.
        """
        unit = self.units[instance]
        inputs = unit.inputs
        deps = unit.output_dependencies
        result = {}
        for out in unit.outputs:
            if deps is not None and out in deps:
                result[out] = list(deps[out])
            else:
                result[out] = [] if declared_only else list(inputs)
        return result

    def _algebraic_loop(self) -> list[str] | None:
        """A cycle output -> input -> (feedthrough) -> output ..., as variable names, or None."""
        # only declared feedthrough makes an error: a loop through outputs whose dependencies
        # are unknown is merely assumed, and is broken in the component order instead
        feed = {name: self._feedthrough(name, declared_only=True) for name in self.units}
        # input -> outputs depending on it
        dependents: dict[tuple[str, str], list[tuple[str, str]]] = {}
        for inst, outs in feed.items():
            for out, ins in outs.items():
                for i in ins:
                    dependents.setdefault((inst, i), []).append((inst, out))
        graph: dict[tuple[str, str], list[tuple[str, str]]] = {}
        for c in self.connections:
            for out in dependents.get(c.end, []):
                graph.setdefault(c.start, []).append(out)  # output -> output through one unit
        state: dict[tuple[str, str], int] = {}
        stack: list[tuple[str, str]] = []

        def visit(node: tuple[str, str]) -> list[tuple[str, str]] | None:
            state[node] = 1
            stack.append(node)
            for nxt in graph.get(node, []):
                if state.get(nxt) == 1:
                    return stack[stack.index(nxt):] + [nxt]
                if nxt not in state:
                    found = visit(nxt)
                    if found:
                        return found
            stack.pop()
            state[node] = 2
            return None

        for node in list(graph):
            if node not in state:
                found = visit(node)
                if found:
                    return [f"{i}.{v}" for i, v in found]
        return None

    def _order(self) -> list[str]:
        names = list(self.units)
        if self.algorithm == "jacobi":
            return names
        loop = self._algebraic_loop()
        if loop:
            raise InputError("algebraic loop through units with direct feedthrough: " + " -> ".join(loop)
                             + " (break it with a unit without feedthrough, or use --algorithm jacobi)")
        feed_inputs = {name: {i for ins in self._feedthrough(name).values() for i in ins} for name in names}
        hard: dict[str, set[str]] = {n: set() for n in names}
        soft: dict[str, set[str]] = {n: set() for n in names}
        for c in self.connections:
            src, dst = c.start[0], c.end[0]
            if src == dst:
                continue
            (hard if c.end[1] in feed_inputs[dst] else soft)[dst].add(src)
        order: list[str] = []
        remaining = list(names)
        while remaining:
            done = set(order)
            ready = [n for n in remaining if (hard[n] | soft[n]) <= done]
            if not ready:
                ready = [n for n in remaining if hard[n] <= done]
            if not ready:  # unit-level cycle without a variable-level loop: break it
                ready = sorted(remaining, key=lambda n: len(hard[n] - done))[:1]
            order.append(ready[0])
            remaining.remove(ready[0])
        return order

    # -- value tables -------------------------------------------------------------
    def _recorded(self) -> list[tuple[str, str]]:
        result = []
        for inst, unit in self.units.items():
            for var in unit.variables.values():
                qualified = f"{inst}.{var.name}"
                if self.record_patterns is None:
                    if var.causality == "output":
                        result.append((inst, var.name))
                elif var.causality != "independent" and any(
                        pattern_matches(p, qualified) for p in self.record_patterns):
                    result.append((inst, var.name))
        if self.record_patterns is not None:
            for p in self.record_patterns:
                if not any(pattern_matches(p, f"{i}.{v}") for i, v in result):
                    from ..spelling import did_you_mean

                    names = [f"{i}.{v.name}" for i, u in self.units.items() for v in u.variables.values()
                             if v.causality != "independent"]
                    raise InputError(f"record {p!r} matches no variable{did_you_mean(p, names)}")
        for inst, vname in self.also_record:
            self.variable(inst, vname, where="recorded change")
            if (inst, vname) not in result:
                result.append((inst, vname))
        return result

    def _build_tables(self) -> None:
        recorded = self._recorded()
        needed: dict[str, list[str]] = {name: [] for name in self.units}
        for c in self.connections:
            if c.start[1] not in needed[c.start[0]]:
                needed[c.start[0]].append(c.start[1])
        #: recorded parameters no connection reads: their slots hold the value the master set last
        #: (:meth:`hold`), read from the unit once at initialization, not after every step
        held = [(i, v) for i, v in self.also_record if self.units[i].variables[v].causality == "parameter"
                and v not in needed[i]]
        for inst, vname in recorded:
            if vname not in needed[inst] and (inst, vname) not in held:
                needed[inst].append(vname)
        self.slot: dict[tuple[str, str], int] = {}
        self.plans: dict[str, _UnitPlan] = {}
        next_slot = 0
        for inst, unit in self.units.items():
            plan = _UnitPlan(unit, self.multiples[inst])
            by_type: dict[str, list[str]] = {}
            for vname in needed[inst]:
                by_type.setdefault(unit.variables[vname].type, []).append(vname)
            for names in by_type.values():
                for vname in names:
                    self.slot[(inst, vname)] = next_slot
                    next_slot += 1
                start = self.slot[(inst, names[0])]
                plan.readers.append((unit.reader(names), start, start + len(names)))
                plan.reader_names.append(list(names))
            self.plans[inst] = plan
        self.held: dict[tuple[str, str], int] = {}
        for key in held:
            self.slot[key] = self.held[key] = next_slot
            next_slot += 1
        self.values: list[Any] = [0.0] * next_slot
        for inst, unit in self.units.items():
            groups: dict[tuple[str, int], list[Connection]] = {}
            for c in self.connections:
                if c.end[0] != inst:
                    continue
                vtype = unit.variables[c.end[1]].type
                period = _lcm(self.multiples[c.start[0]], self.multiples[inst])
                groups.setdefault((vtype, period), []).append(c)
            for (_, period), conns in groups.items():
                writer = _unless_unchanged(unit.writer([c.end[1] for c in conns]))
                gather = _gather([self.slot[c.start] for c in conns], [(c.factor, c.offset) for c in conns])
                self.plans[inst].writers.append((writer, gather, period))
                self.plans[inst].writer_names.append([c.end[1] for c in conns])
                self.plans[inst].gathers.append(gather)
        self.recorded = recorded
        self.columns = [f"{i}.{v}" for i, v in recorded]
        self.column_units = {f"{i}.{v}": self.units[i].variables[v].unit for i, v in recorded}
        slots = [self.slot[r] for r in recorded]
        if len(slots) == 1:
            (only,) = slots
            self.row: Callable[[list[Any]], Sequence[Any]] = lambda values: (values[only],)
        elif slots:
            self.row = itemgetter(*slots)
        else:
            self.row = lambda values: ()
        for plan in self.plans.values():
            plan.fused = self._fuse(plan, with_inputs=self.algorithm == "gauss-seidel")
        self._slow_plans = [p for p in self.plans.values() if p.multiple > 1]
        #: the Gauss-Seidel sequence: (name, plan, step multiple, fused step or None)
        self._sequence = [(name, self.plans[name], self.plans[name].multiple, self.plans[name].fused)
                          for name in self.order]

    def _fuse(self, plan: _UnitPlan, with_inputs: bool = True) -> Any:
        """The unit's fused step, when it offers one (``fused_step``, the direct path to our shell's
        units): one call setting its inputs (skipped when unchanged), stepping and returning its
        outputs, with the same calls inside as the writers, ``step`` and the readers make.
        ``with_inputs`` False (Jacobi, whose transfer comes after every unit has stepped and been
        read): the step and the outputs only, the writers kept.

        Only for a unit stepping every macro step with at most one group of inputs and of outputs
        (one type each); anything else keeps the separate calls.
        """
        make = getattr(plan.unit, "fused_step", None)
        if make is None or plan.multiple != 1 or len(plan.readers) > 1:
            return None
        if with_inputs and len(plan.writers) > 1:
            return None
        inputs = plan.writer_names[0] if plan.writers and with_inputs else []
        outputs = plan.reader_names[0] if plan.readers else []
        call = make(inputs, outputs)
        if call is None:
            return None
        gather = plan.writers[0][1] if plan.writers and with_inputs else (lambda values: ())
        a, b = (plan.readers[0][1], plan.readers[0][2]) if plan.readers else (0, 0)
        return call, gather, a, b

    # -- changes during a run --------------------------------------------------------
    def connected_inputs(self) -> set[tuple[str, str]]:
        """(instance, variable) of every input a connection sets."""
        return {c.end for c in self.connections}

    def set_input_modifier(self, instance: str, name: str, modifier: Callable[[Any], Any] | None) -> None:
        """``modifier(value)`` replaces the value the connection into ``instance.name`` carries, from the
        next macro step on (libcosim's input modifiers: an override ignores the value, a bias adds to
        it); None removes it.  The input is written at once, so a Jacobi step sees the change at the
        step that follows, as libcosim's does.  The unit's fused step is not used from then on."""
        if (instance, name) not in self.connected_inputs():
            raise InputError(f"{instance}.{name}: no connection sets this input (set it directly)")
        mods = self._modifiers.setdefault(instance, {})
        if modifier is None:
            mods.pop(name, None)
        else:
            mods[name] = modifier
        plan = self.plans[instance]
        for i, base in enumerate(plan.gathers):
            writer, _gather, period = plan.writers[i]
            changes = [mods.get(n) for n in plan.writer_names[i]]
            gather = base
            if any(f is not None for f in changes):
                def gather(values: list[Any], base: Any = base,
                           changes: list[Any] = changes) -> tuple[Any, ...]:
                    return tuple([v if f is None else f(v) for v, f in zip(base(values), changes,
                                                                             strict=True)])
            plan.writers[i] = (writer, gather, period)
            if name in plan.writer_names[i]:
                writer(gather(self.values))
        if self.algorithm == "gauss-seidel" and plan.fused is not None:
            # the fused call skips inputs it set last: after a modifier it would not see the change
            plan.fused = None
            self._sequence = [(n, self.plans[n], self.plans[n].multiple, self.plans[n].fused)
                              for n in self.order]

    # -- running ------------------------------------------------------------------
    def _read(self, plan: _UnitPlan) -> None:
        values = self.values
        for reader, a, b in plan.readers:
            values[a:b] = reader()

    def _write(self, plan: _UnitPlan, counter: int | None = None) -> None:
        values = self.values
        for writer, gather, period in plan.writers:
            if counter is None or counter % period == 0:
                writer(gather(values))

    def _write_from(self, plan: _UnitPlan, values: list[Any]) -> None:
        for writer, gather, _period in plan.writers:
            writer(gather(values))

    def _timed(self, name: str, fn: Callable[[], Any]) -> Any:
        t0 = _time.perf_counter()
        try:
            return fn()
        except SimulationError as exc:
            given = (getattr(self, "_init_values", None) or {}).get(name)
            if given:  # a unit failing at start-up with values we gave it: those values are bad input
                shown = ", ".join(f"{k}={v!r}" for k, v in list(given.items())[:4])
                more = " ..." if len(given) > 4 else ""
                raise InputError(f"unit {name!r} rejected its parameter values at start-up ({shown}{more}): "
                                 f"{exc}") from None
            raise
        finally:
            self.stats.unit_time[name] = self.stats.unit_time.get(name, 0.0) + _time.perf_counter() - t0

    def initialize(self, start_time: float, stop_time: float | None,
                   values: dict[tuple[str, str], Any]) -> None:
        """Set up every unit, apply ``values`` (parameters, start values) and initialize."""
        t_wall = _time.perf_counter()
        self.start_time = float(start_time)
        self._ns = _whole_nanoseconds(self.start_time, self.step_size)
        self._h1 = self.step_of(1)
        self.time = self.start_time
        self.counter = 0
        by_unit: dict[str, dict[str, Any]] = {}
        for (inst, vname), value in values.items():
            var = self.variable(inst, vname, where="parameter")
            if var.causality not in ("parameter", "input") and var.initial not in ("exact", "approx"):
                raise InputError(f"{inst}.{vname} is an {var.causality}; only parameters, inputs and start "
                                 "values can be set")
            try:
                by_unit.setdefault(inst, {})[vname] = var.cast(value)
            except (TypeError, ValueError, OverflowError) as exc:
                if var.type == "Enumeration" and var.items:
                    raise InputError(f"{inst}.{vname} = {value!r}: not an item of the Enumeration; "
                                     f"allowed values: "
                                     f"{var.choices()}") from None
                raise InputError(f"{inst}.{vname}: {value!r} is not a valid {var.type} ({exc})") from None

        self._init_values = by_unit
        try:
            self._initialize_units(by_unit, stop_time)
        finally:
            self._init_values = None
        self.stats.start_time = self.start_time
        self.stats.end_time = self.start_time
        self.stats.init_wall_time = _time.perf_counter() - t_wall

    def _initialize_units(self, by_unit: dict[str, dict[str, Any]], stop_time: float | None) -> None:
        for name in self.order:
            unit = self.units[name]
            self._timed(name, lambda u=unit: u.setup(self.start_time, stop_time))
            if name in by_unit:
                self._timed(name, lambda u=unit, v=by_unit[name]: u.set(v))
        for name in self.order:
            self._timed(name, self.units[name].enter_initialization)
        # outputs as the units start (inputs at their start values), before anything is written
        for name in self.order:
            self._timed(name, lambda p=self.plans[name]: self._read(p))
        passes = max(1, len(self.units))
        if self.algorithm == "jacobi":
            # libcosim: N rounds in which every unit gets the values transferred after the
            # previous round, then is read; the first round (above) sets nothing
            for _ in range(passes - 1):
                snapshot = list(self.values)
                for name in self.order:
                    self._timed(name, lambda p=self.plans[name], v=snapshot: (self._write_from(p, v),
                                                                              self._read(p)))
        else:
            # in the Gauss-Seidel order, until nothing changes (acyclic feedthrough: one pass suffices)
            for _ in range(passes):
                before = list(self.values)
                for name in self.order:
                    self._timed(name, lambda p=self.plans[name]: (self._write(p), self._read(p)))
                if self.values == before:
                    break
        # the last transfer reaches the inputs before initialization mode ends (libcosim's
        # start_simulation does the same), then the outputs are read and transferred again
        snapshot = list(self.values)
        for name in self.order:
            self._timed(name, lambda p=self.plans[name], v=snapshot: self._write_from(p, v))
        for name in self.order:
            self._timed(name, self.units[name].exit_initialization)
        for name in self.order:
            self._timed(name, lambda p=self.plans[name]: self._read(p))
        for name in self.order:
            self._timed(name, lambda p=self.plans[name]: self._write(p))
        for (inst, vname), slot in self.held.items():
            self.values[slot] = self.units[inst].get([vname])[0]

    def hold(self, instance: str, name: str, value: Any) -> None:
        """The value a held slot records from now on (the master set it on the unit)."""
        slot = self.held.get((instance, name))
        if slot is not None:
            self.values[slot] = value

    def step(self) -> float:
        """One macro step; returns the new time.

        The time inside each unit (:attr:`RunStats.unit_time`) is measured with one clock reading per
        unit boundary: a unit's share includes the master's few operations between two units.
        """
        k = self.counter
        ns = self._ns
        t = (ns[0] + k * ns[1]) / 1e9 if ns is not None else self.start_time + k * self.step_size
        perf = _time.perf_counter
        unit_time = self.stats.unit_time
        if len(unit_time) != len(self.units):
            for name in self.units:
                unit_time.setdefault(name, 0.0)
        values = self.values
        if self.algorithm == "gauss-seidel":
            h = self._h1
            before = perf()
            for name, plan, m, fused in self._sequence:
                if fused is not None:
                    call, gather, a, b = fused
                    values[a:b] = call(gather(values), t, h)
                else:
                    if k % m:
                        continue
                    for writer, gather, _period in plan.writers:
                        writer(gather(values))
                    plan.unit.step(t, self.step_of(m))
                    if m == 1:
                        for reader, a, b in plan.readers:
                            values[a:b] = reader()
                now = perf()
                unit_time[name] += now - before
                before = now
            k += 1
            if self._slow_plans:
                for plan in self._slow_plans:
                    if k % plan.multiple == 0:
                        t0 = perf()
                        self._read(plan)
                        unit_time[plan.unit.name] += perf() - t0
        else:
            h = self._h1
            for name in self.order:
                plan = self.plans[name]
                m = plan.multiple
                if k % m == 0:
                    t0 = perf()
                    fused = plan.fused
                    if fused is not None:  # step and read at once: no unit sees them before the transfer
                        call, _gather, a, b = fused
                        values[a:b] = call((), t, h)
                    else:
                        plan.unit.step(t, self.step_of(m))
                    unit_time[name] += perf() - t0
            k += 1
            for name in self.order:
                plan = self.plans[name]
                if plan.fused is None and k % plan.multiple == 0:
                    t0 = perf()
                    for reader, a, b in plan.readers:
                        values[a:b] = reader()
                    unit_time[name] += perf() - t0
            for name in self.order:
                plan = self.plans[name]
                t0 = perf()
                for writer, gather, period in plan.writers:
                    if k % period == 0:
                        writer(gather(values))
                unit_time[name] += perf() - t0
        self.counter = k
        self.time = self.time_at(k)
        self.stats.steps = k
        self.stats.end_time = self.time
        return self.time

    def time_at(self, counter: int) -> float:
        """Time of macro step ``counter``.

        In integer nanoseconds when start and step are whole nanoseconds, as
        libcosim counts time: ``(t0_ns + k * h_ns) / 1e9`` is exact, does not
        drift, and hands the units the very same doubles libcosim does.
        """
        if self._ns is not None:
            return (self._ns[0] + counter * self._ns[1]) / 1e9
        return self.start_time + counter * self.step_size

    def step_of(self, multiple: int) -> float:
        """Communication step size of a unit with step multiple ``multiple``."""
        if self._ns is not None:
            return (multiple * self._ns[1]) / 1e9
        return multiple * self.step_size

    def terminate(self) -> None:
        errors = []
        for name in self.order:
            try:
                self.units[name].terminate()
            except SimulationError as exc:
                errors.append(str(exc))
        if errors:
            raise SimulationError("; ".join(errors))
