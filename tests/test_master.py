"""Closed-form checks of the master algorithms with small units (pure Python and FMUs)."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from python_units import Clock, Exploder, Gain, Mass, SpringDamper, StepLogger, python_system
from ssp_factory import msd_ssp

from cosim.engine.master import pattern_matches
from cosim.errors import InputError, SimulationError
from cosim.simulation import simulate

M, K, C, X0 = 1.0, 4.0, 0.4, 1.0


def msd_exact(t: np.ndarray) -> np.ndarray:
    """x(t) of m x'' + c x' + k x = 0, x(0) = X0, x'(0) = 0 (underdamped)."""
    w0 = math.sqrt(K / M)
    zeta = C / (2 * math.sqrt(K * M))
    wd = w0 * math.sqrt(1 - zeta**2)
    return X0 * np.exp(-zeta * w0 * t) * (np.cos(wd * t) + zeta * w0 / wd * np.sin(wd * t))


def msd_python(step: float, stop: float = 5.0):
    return python_system(
        "msd", {"mass": lambda: Mass("mass"), "spring": lambda: SpringDamper("spring")},
        [("mass.x", "spring.x"), ("mass.v", "spring.v"), ("spring.F", "mass.F")], stop=stop, step=step,
        parameters={"mass.m": M, "mass.x0": X0, "spring.k": K, "spring.c": C},
    )


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_mass_spring_damper_converges_first_order(algorithm: str) -> None:
    errors = []
    for h in (0.02, 0.01, 0.005):
        res = simulate(msd_python(h), algorithm=algorithm)
        exact = msd_exact(res.time)
        errors.append(float(np.max(np.abs(res["mass.x"] - exact))))
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    # a force held over the macro step (zero-order hold) is a first-order coupling
    assert all(0.85 < p < 1.15 for p in orders), (algorithm, errors, orders)
    assert errors[-1] < 0.05


def test_gauss_seidel_is_more_accurate_than_jacobi() -> None:
    h = 0.01
    err = {}
    for algorithm in ("gauss-seidel", "jacobi"):
        res = simulate(msd_python(h), algorithm=algorithm)
        err[algorithm] = float(np.max(np.abs(res["mass.x"] - msd_exact(res.time))))
    # Jacobi holds a force one step older than Gauss-Seidel's: a larger error constant
    assert err["jacobi"] > 1.5 * err["gauss-seidel"]


def chain(algorithm: str, stop: float = 0.1, step: float = 0.01):
    system = python_system(
        "chain", {"clock": lambda: Clock("clock"), "g1": lambda: Gain("g1", k=2.0),
                  "g2": lambda: Gain("g2", k=3.0)},
        [("clock.y", "g1.u"), ("g1.y", "g2.u")], stop=stop, step=step)
    return simulate(system, algorithm=algorithm)


def test_feedthrough_chain_gauss_seidel_same_step() -> None:
    res = chain("gauss-seidel")
    np.testing.assert_allclose(res["g1.y"], 2 * res.time, rtol=0, atol=1e-15)
    np.testing.assert_allclose(res["g2.y"], 6 * res.time, rtol=0, atol=1e-15)


def test_feedthrough_chain_jacobi_one_step_delay_per_stage() -> None:
    res = chain("jacobi")
    t = res.time
    h = 0.01
    # initialization propagated the chain at t0; then each stage lags one macro step
    assert res["g2.y"][0] == 0.0
    np.testing.assert_allclose(res["g1.y"][1:], 2 * (t[1:] - h), atol=1e-15)
    np.testing.assert_allclose(res["g2.y"][2:], 6 * (t[2:] - 2 * h), atol=1e-15)


def test_initialization_propagates_through_feedthrough_chain() -> None:
    for algorithm in ("gauss-seidel", "jacobi"):
        system = python_system(
            "chain", {"g2": lambda: Gain("g2", k=3.0), "g1": lambda: Gain("g1", k=2.0),
                      "clock": lambda: Clock("clock")},
            [("clock.y", "g1.u"), ("g1.y", "g2.u")], stop=0.02, step=0.01)
        res = simulate(system, algorithm=algorithm, start_time=0.5, stop_time=0.52)
        assert res.time[0] == 0.5
        assert res["g2.y"][0] == pytest.approx(3.0), algorithm  # 3 * 2 * 0.5, units declared out of order


def test_algebraic_loop_is_an_input_error_naming_the_loop() -> None:
    system = python_system("loop", {"a": lambda: Gain("a"), "b": lambda: Gain("b")},
                           [("a.y", "b.u"), ("b.y", "a.u")])
    with pytest.raises(InputError, match=r"algebraic loop.*(a\.y -> b\.y -> a\.y|b\.y -> a\.y -> b\.y)"):
        simulate(system)
    # Jacobi has no loop problem: every value is one step old
    res = simulate(system, algorithm="jacobi", stop_time=0.05)
    assert len(res) == 6


def test_loop_through_a_state_is_fine_and_ordered_source_first() -> None:
    # mass (no feedthrough) -> spring (feedthrough) -> mass: the spring must step after the mass
    from cosim.engine.master import Master

    system = msd_python(0.01)
    units = {n: c.make_unit() for n, c in system.components.items()}
    master = Master(system, units, 0.01)
    assert master.order == ["mass", "spring"]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_step_multiple(algorithm: str) -> None:
    made: dict[str, StepLogger] = {}

    def logger() -> StepLogger:
        made["slow"] = StepLogger("slow")
        return made["slow"]

    system = python_system("multi", {"clock": lambda: Clock("clock"), "slow": logger},
                           [("clock.y", "slow.u")], stop=0.1, step=0.01, multiples={"slow": 3})
    res = simulate(system, algorithm=algorithm)
    log = made["slow"].log
    assert [round(t, 12) for t, _, _ in log] == [0.0, 0.03, 0.06, 0.09]
    assert all(h == pytest.approx(0.03) for _, h, _ in log)
    # its output changes only when a slow step has completed
    n = res["slow.n"]
    assert list(n[:8]) == [0, 0, 0, 1, 1, 1, 2, 2]
    # Gauss-Seidel: the clock stepped first, so the slow unit sees its fresh output (t + h);
    # Jacobi: the value transferred at the last multiple of the step multiple (t)
    expected = [0.01, 0.04, 0.07, 0.10] if algorithm == "gauss-seidel" else [0.0, 0.03, 0.06, 0.09]
    assert [u for _, _, u in log] == pytest.approx(expected)


def test_nan_output_is_a_simulation_error_naming_unit_variable_time(tmp_path: Path) -> None:
    from ssp_factory import component, connector, ssd, write_ssp

    ramp = component("ramp", "engine_ramp", [connector("y", "output", unit="deg")])
    text = ssd("nan", [ramp], [], stop=1.0)
    ssp = write_ssp(tmp_path / "nan.ssp", text, ["engine_ramp"])
    with pytest.raises(SimulationError, match=r"unit 'ramp'.*'y'.*t=0\.3"):
        simulate(ssp, set_values={"ramp.blow_up_at": 0.3}, output=tmp_path / "nan.csv")
    rows = (tmp_path / "nan.csv").read_text().splitlines()
    assert rows[0] == "time,ramp.y" and len(rows) == 1 + 30  # t = 0 .. 0.29: every completed step kept


def test_python_unit_exception_becomes_simulation_error() -> None:
    system = python_system("bad", {"x": lambda: Exploder("x"), "log": lambda: StepLogger("log")},
                           [("x.y", "log.u")], stop=0.1, step=0.01)

    class Boom(StepLogger):
        def advance(self, time: float, step_size: float) -> None:
            raise ZeroDivisionError("boom")

    system.components["log"].factory = lambda: Boom("log")
    with pytest.raises(SimulationError, match="ZeroDivisionError: boom"):
        simulate(system)


def test_fmus_match_python_units_bit_for_bit(tmp_path: Path) -> None:
    ssp = msd_ssp(tmp_path / "msd.ssp", stop=2.0, step=0.01)
    for algorithm in ("gauss-seidel", "jacobi"):
        fmu_res = simulate(ssp, algorithm=algorithm)
        py_res = simulate(msd_python(0.01, stop=2.0), algorithm=algorithm)
        for name in ("mass.x", "mass.v", "spring.F"):
            np.testing.assert_array_equal(fmu_res[name], py_res[name])


def test_replace_units_swaps_an_fmu_for_another_unit(tmp_path: Path) -> None:
    ssp = msd_ssp(tmp_path / "msd.ssp", stop=1.0, step=0.01)
    plain = simulate(ssp)
    stand_in = SpringDamper("spring", k=K, c=C)
    swapped = simulate(ssp, replace_units={"spring": stand_in})
    np.testing.assert_array_equal(plain["mass.x"], swapped["mass.x"])
    with pytest.raises(InputError, match="no component 'nope'"):
        simulate(ssp, replace_units={"nope": stand_in})


def test_set_values_reach_the_units(tmp_path: Path) -> None:
    ssp = msd_ssp(tmp_path / "msd.ssp", stop=0.5, step=0.01)
    res = simulate(ssp, set_values={"mass.x0": "2.0", "spring.c": 0.0})
    # at t0 the spring force reflects the new start position
    assert res["spring.F"][0] == pytest.approx(-K * 2.0)
    with pytest.raises(InputError, match="no variable 'nope'"):
        simulate(ssp, set_values={"mass.nope": 1.0})
    with pytest.raises(InputError, match="'x'.*output|output.*'x'|mass.x is an output"):
        simulate(ssp, set_values={"mass.x": 1.0})


# paced by the wall clock, in the parallel part: it asserts lower bounds only (a step never before its
# deadline, a run never faster than its factor), which a loaded machine cannot break (issue 27)
def test_real_time_pacing_follows_the_wall_clock() -> None:
    # lower bounds only: pacing can make a run slower, never faster than its factor; how close to
    # the factor a run gets depends on the machine's load (benchmarks/timing_figures.py prints it)
    system = msd_python(0.01, stop=0.3)
    t0 = time.perf_counter()
    res = simulate(system, real_time=1.0)
    assert time.perf_counter() - t0 >= 0.29  # never faster than real time
    assert 0 < res.stats.real_time_factor <= 1.02
    t0 = time.perf_counter()
    fast = simulate(msd_python(0.01, stop=0.3), real_time=3.0)
    assert time.perf_counter() - t0 >= 0.29 / 3
    assert 0 < fast.stats.real_time_factor <= 3.06


# paced by the wall clock, in the parallel part: it asserts lower bounds only (a step never before its
# deadline, a run never faster than its factor), which a loaded machine cannot break (issue 27)
def test_real_time_unit_paces_without_flag() -> None:
    class Paced(SpringDamper):
        real_time = True

    system = msd_python(0.01, stop=0.2)
    system.components["spring"].factory = lambda: Paced("spring", k=K, c=C)
    t0 = time.perf_counter()
    simulate(system)
    assert time.perf_counter() - t0 >= 0.19


def test_output_interval_and_record() -> None:
    res = simulate(msd_python(0.01, stop=1.0), output_interval=0.1, record=["mass.x"])
    assert res.names == ["mass.x"]
    np.testing.assert_allclose(res.time, np.arange(11) * 0.1, atol=1e-12)
    with pytest.raises(InputError, match="matches no variable"):
        simulate(msd_python(0.01, stop=0.1), record=["nothing.*"])


def test_record_patterns_treat_brackets_literally() -> None:
    assert pattern_matches("arm.q[1]", "arm.q[1]")
    assert not pattern_matches("arm.q[1]", "arm.q1")
    assert pattern_matches("arm.q", "arm.q[2]")
    assert pattern_matches("arm.*", "arm.q[2]")
    assert pattern_matches("*.e_?", "mrac.e_1")
    assert not pattern_matches("mrac.e", "mrac.e_1")


def test_bad_experiment_values() -> None:
    with pytest.raises(InputError, match="step size"):
        simulate(msd_python(0.01), step_size=-1.0)
    with pytest.raises(InputError, match="stop time"):
        simulate(msd_python(0.01), stop_time=-1.0)
    with pytest.raises(InputError, match="unknown algorithm"):
        simulate(msd_python(0.01), algorithm="newton")


class _FakeClock:
    """time.perf_counter and time.sleep of a clock that only the test moves: the pacer's schedule
    checked exactly, whatever the machine's load (a real clock under load gives any gap)."""

    def __init__(self) -> None:
        self.now = 100.0

    def perf_counter(self) -> float:
        self.now += 1e-7  # a spin loop reading the clock advances it
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


def test_pacer_absolute_deadlines_and_no_catch_up_burst(monkeypatch: pytest.MonkeyPatch) -> None:
    import cosim.engine.pacing as pacing
    from cosim.engine.pacing import Pacer

    clock = _FakeClock()
    monkeypatch.setattr(pacing, "time", clock)
    h = 0.01
    pacer = Pacer(1.0)
    pacer.start(0.0)
    start = clock.now
    stamps = []
    for k in range(1, 31):
        clock.now += 1e-3  # the step's own work
        if k == 10:
            clock.sleep(0.06)  # a step that overruns its deadline by ~5 steps
        pacer.wait_until(k * h, h)
        stamps.append(clock.now)
    gaps = np.diff(stamps)
    assert pacer.overruns == 1 and pacer.max_late == pytest.approx(0.051, abs=1e-4)  # 1 ms work + 60 ms
    # before the overrun every step ends on its absolute deadline (no drift from the work or jitter)
    np.testing.assert_allclose(stamps[:9], start + h * np.arange(1, 10), atol=1e-5)
    # after the overrun the schedule restarts from "now": no burst of back-to-back steps, the period kept
    np.testing.assert_allclose(gaps[9:], h, atol=1e-5)


# paced by the wall clock, in the parallel part: it asserts lower bounds only (a step never before its
# deadline, a run never faster than its factor), which a loaded machine cannot break (issue 27)
def test_pacer_never_runs_a_step_before_its_deadline() -> None:
    """On the real clock, under any load: a step may be late, never early (the deadline is absolute,
    re-anchored at the present after an overrun)."""
    from cosim.engine.pacing import Pacer

    h = 0.005
    pacer = Pacer(1.0)
    pacer.start(0.0)
    for k in range(1, 21):
        if k == 10:
            time.sleep(0.03)
        pacer.wait_until(k * h, h)
        assert time.perf_counter() >= pacer._wall0 + k * h
    assert pacer.overruns >= 1


def test_repeated_runs_share_one_extraction_whose_files_stay(tmp_path: Path) -> None:
    """A per-process property, so in a fresh interpreter: an xdist worker's earlier tests may have run
    the same FMUs through fmpy.simulate_fmu in this one (test_master_crosstool), which imports the
    FMUs' packages and then deletes its extraction, leaving modules whose files are gone."""
    script = textwrap.dedent(f"""
        import sys
        from pathlib import Path
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        import numpy as np
        from ssp_factory import msd_ssp
        import cosim.units.fmu_unit as fmu_unit
        from cosim.simulation import simulate

        ssp = msd_ssp(Path({str(tmp_path)!r}) / "msd.ssp", stop=0.05)
        simulate(ssp)
        extracted = dict(fmu_unit._EXTRACTED)
        first = simulate(ssp)
        second = simulate(ssp)
        assert fmu_unit._EXTRACTED == extracted, "the same FMU content is extracted once per process"
        np.testing.assert_array_equal(first["mass.x"], second["mass.x"])
        # the bundled packages the FMUs imported into this interpreter still have their files
        modules = [m for name, m in sys.modules.items() if name.startswith("_hc_engine_mass")]
        assert modules, "no package of the FMUs imported"
        gone = [m.__file__ for m in modules if getattr(m, "__file__", None) and not Path(m.__file__).exists()]
        assert not gone, gone
        print("checked", len(modules), "modules")
        """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "checked" in done.stdout


def test_loop_through_unknown_dependencies_is_broken_not_an_error() -> None:
    class Opaque(Gain):
        DEPENDENCIES = None  # like an FMU without ModelStructure dependencies

    system = python_system("opaque", {"a": lambda: Opaque("a"), "b": lambda: Opaque("b")},
                           [("a.y", "b.u"), ("b.y", "a.u")], stop=0.05)
    from cosim.engine.master import Master

    units = {n: c.make_unit() for n, c in system.components.items()}
    assert Master(system, units, 0.01).order == ["a", "b"]  # component order breaks the loop
    assert len(simulate(system)) == 6
