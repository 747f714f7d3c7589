"""The fused Gauss-Seidel step of our shell's units on the direct path (cosim.engine.master, fmus/shell.py).

* every unit of a bundled system is stepped by one fused call; the outputs it returns are the
  ones a get on the slave returns afterwards, and the FMU state taken after fused steps restores
  a run that continues bit for bit (the pending outputs are consumed, not lost);
* the errors name the unit, the call and the time as the separate calls did: a failed step
  (fmi2DoStep ... Discard, with the FMU log), outputs that cannot be computed (fmi2GetReal), a
  NaN output (the variable).

Bit-identity with the binary path on every bundled system is tests/test_unit_loader.py.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest

from cosim.engine.master import Master
from cosim.errors import SimulationError
from cosim.export.systems import resolve_system
from cosim.simulation import open_system


@pytest.fixture()
def master() -> Iterator[Master]:
    system, _owned = open_system(resolve_system("sbw_circle.ssp"))
    units = {name: comp.make_unit("python") for name, comp in system.components.items()}
    m = Master(system, units, float(system.experiment.step_size))
    m.initialize(0.0, 1.0, system.parameter_values(None))
    try:
        yield m
    finally:
        for unit in units.values():
            unit.close()
        system.close()


def _model(m: Master, name: str) -> Any:
    return m.units[name]._slave._model  # type: ignore[attr-defined]


def test_every_unit_is_fused_and_a_get_sees_the_fused_outputs(master: Master) -> None:
    assert all(plan.fused is not None for plan in master.plans.values())
    for _ in range(30):
        master.step()
    for name, plan in master.plans.items():
        unit = master.units[name]
        names = plan.reader_names[0]
        vrs = [unit.variables[n].value_reference for n in names]
        _call, _gather, a, b = plan.fused
        # the binary path's get: the shell's get_real, consuming the pending outputs
        assert unit._slave.get_real(vrs) == master.values[a:b], name  # type: ignore[attr-defined]
        assert any(v != 0.0 for v in master.values[a:b])


def test_the_fmu_state_after_fused_steps_continues_bit_for_bit(master: Master) -> None:
    for _ in range(20):
        master.step()
    slaves = {name: unit._slave for name, unit in master.units.items()}  # type: ignore[attr-defined]
    states = {name: s._get_fmu_state() for name, s in slaves.items()}
    saved_values, counter, t = list(master.values), master.counter, master.time
    rows = []
    for _ in range(15):
        master.step()
        rows.append(list(master.values))
    for name, s in slaves.items():
        s._set_fmu_state(states[name])
    master.values[:] = saved_values
    master.counter, master.time = counter, t
    for plan in master.plans.values():  # the fused inputs are set again after a state change
        plan.fused = master._fuse(plan)
    master._sequence = [(n, p, p.multiple, p.fused) for n, p, _m, _f in master._sequence]
    again = []
    for _ in range(15):
        master.step()
        again.append(list(master.values))
    assert again == rows


def test_a_failed_step_names_the_unit_the_call_and_the_time(master: Master) -> None:
    model = _model(master, "sbw_plant")

    def broken(t: float, dt: float, inputs: dict[str, Any]) -> None:
        raise ValueError("the gearbox jammed")

    for _ in range(3):
        master.step()
    model.step = broken
    with pytest.raises(SimulationError) as info:
        master.step()
    text = str(info.value)
    assert text.startswith("unit 'sbw_plant': fmi2DoStep(t=0.003, h=0.001) returned Discard at t=0.003")
    assert "the gearbox jammed" in text  # the FMU log


def test_outputs_that_cannot_be_computed_are_the_gets_failure(master: Master) -> None:
    model = _model(master, "mrac")

    def broken(t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        raise ZeroDivisionError("float division by zero")

    model.outputs = broken
    with pytest.raises(SimulationError) as info:
        master.step()
    text = str(info.value)
    assert text.startswith("unit 'mrac': fmi2GetReal(")
    assert "returned Error at t=0.001: ZeroDivisionError: float division by zero" in text


def test_a_nan_output_is_named(master: Master) -> None:
    model = _model(master, "sbw_reference")
    real = model.outputs
    first = next(iter(real(0.0, master.units["sbw_reference"]._slave.inputs())))  # type: ignore[attr-defined]

    def poisoned(t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        out = dict(real(t, inputs))
        out[first] = math.nan
        return out

    master.step()
    model.outputs = poisoned
    with pytest.raises(SimulationError, match=rf"unit 'sbw_reference': output '{first}(\[1\])?' = nan "
                                              r"at t=0\.002"):
        master.step()


@pytest.mark.parametrize(("algorithm", "multiples"), [("jacobi", None), ("gauss-seidel", {"mrac": 2})])
def test_jacobi_and_a_slower_unit_stay_bit_identical_to_the_binary(algorithm: str, multiples: Any,
                                                                    tmp_path: Any) -> None:
    # Jacobi fuses step and read (the transfer comes after); a unit with step multiple 2 keeps the
    # separate calls while the others are fused
    import numpy as np

    from cosim.simulation import simulate

    runs = {loader: simulate(resolve_system("sbw_circle.ssp"), stop_time=0.3, algorithm=algorithm,
                             step_multiples=multiples, unit_loader=loader, output=tmp_path / f"{loader}.csv")
            for loader in ("binary", "python")}
    assert runs["binary"].names == runs["python"].names
    for name in runs["binary"].names:
        assert np.array_equal(runs["binary"][name], runs["python"][name]), name
    assert (tmp_path / "binary.csv").read_bytes() == (tmp_path / "python.csv").read_bytes()


def test_the_memory_recorder_keeps_the_doubles_the_csv_writes(tmp_path: Any) -> None:
    # both pack a row in one call (struct); the inline CSV writer formats each value with %.17g
    import numpy as np

    from cosim.engine.observers import MemoryRecorder
    from cosim.engine.results_csv import read_header, read_numbers
    from cosim.simulation import simulate

    ssp = resolve_system("sbw_circle.ssp")
    memory = simulate(ssp, stop_time=0.2, in_memory=True, output=tmp_path / "run.csv")
    names, lines = read_header(tmp_path / "run.csv")
    table = read_numbers(tmp_path / "run.csv", lines, len(names))
    assert np.array_equal(memory.time, table[:, 0])
    for i, name in enumerate(names[1:], start=1):
        assert np.array_equal(memory[name], table[:, i]), name
    recorder = MemoryRecorder()
    recorder.start(["a", "b", "c"], {}, ["Real", "Integer", "Real"])
    recorder.sample(0.0, (0.1, 7, -0.0))
    recorder.sample(0.5, (math.inf, 2**53 + 1, 1e-310))
    got = recorder.column_arrays()
    assert got["a"].tolist() == [0.1, math.inf] and got["b"].tolist() == [7.0, float(2**53 + 1)]
    assert math.copysign(1.0, got["c"][0]) == -1.0 and got["c"][1] == 1e-310


class _Decay:
    """x' = -a x + u; outputs x, its square, a 2-vector; ``hidden`` is declared but never returned."""

    def __init__(self, a: float) -> None:
        self.a, self.x = a, 1.0

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        if inputs["u"] > 1e6:
            raise ValueError("input out of range")
        self.x += dt * (-self.a * self.x + inputs["u"] + inputs["w"][1])

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        return {"x": self.x, "x2": self.x * self.x + t, "v": [self.x / 3, inputs["u"] / 7]}


def _slave_class() -> type:
    from fmus.shell import ShellSlave, Var

    class Decay(ShellSlave):
        VARIABLES = (
            Var("u", "input"), Var("w", "input", size=2),
            Var("x", "output"), Var("x2", "output"), Var("v", "output", size=2),
            Var("hidden", "output", start=5.0),
            Var("a", "parameter", start=2.0),
        )

        def make_model(self, params: dict[str, Any]) -> Any:
            return _Decay(params["a"])

    return Decay


def test_the_shells_fused_step_is_the_three_calls() -> None:
    cls = _slave_class()
    fused, separate = cls(instance_name="f"), cls(instance_name="s")
    vr = {v.name: k for k, v in fused.vars.items()}
    outs = [vr[n] for n in ("v[2]", "x", "hidden", "x2", "v[1]")]  # vector elements, a missing output
    ins = [vr["u"], vr["w[2]"]]
    for slave in (fused, separate):
        slave.setup_experiment(0.0, None, None)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
    step = fused.prepare_step(outs, ins)
    scalar_step = fused.prepare_step([vr["x"], vr["x2"]], [vr["u"]])
    t = 0.0
    for k in range(40):  # inputs changing every 5th step; unchanged ones not set again (None)
        given = (0.1 * (k // 5), 1 - 0.05 * (k // 5))
        separate.set_real(ins, list(given))
        assert separate.do_step(t, 0.01)
        assert step(None if k % 5 else given, t, 0.01) == separate.get_real(outs)
        t += 0.01
    # from here on set every step, and compare every step (and what a later get sees)
    for k in range(10):
        given = (0.3 + k, -0.2 * k)
        separate.set_real(ins, list(given))
        assert separate.do_step(t, 0.01)
        got = step(given, t, 0.01)
        assert got == separate.get_real(outs)
        assert fused.get_real(outs) == got  # the pending outputs, consumed by a get
        t += 0.01
    assert fused._get_fmu_state()["values"] == separate._get_fmu_state()["values"]
    separate.set_real([vr["u"]], [2.5])
    assert separate.do_step(t, 0.01)
    assert scalar_step((2.5,), t, 0.01) == separate.get_real([vr["x"], vr["x2"]])
    assert step((2e6, 0.0), t + 0.01, 0.01) is None  # the failed step: logged, as do_step does
    assert "input out of range" in str(fused.log_queue[-1].msg)
    with pytest.raises(ValueError, match="Real inputs only"):
        fused.prepare_step(outs, [vr["x"]])
