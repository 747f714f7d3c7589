"""``cosim identify``: plant parameters of the emulated rig recovered from its CAN log.

Independent reference: the emulator's true plant (``[emulator.plant]``), which the
estimator never sees; the data are the rig's CAN frames (72,000-count encoders,
commanded torques at the DBC's resolution) read back from the log.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from log_files import blf_to_asc, blf_to_mdf

from cosim.cli import main
from cosim.identification.workflow import identify
from cosim.validation.case import load_case
from cosim.validation.data import load_case_data
from hil.bench import DEFAULT_EXCITATION, bench_run, true_plant_parameters

CASE = "rig_sbw_plant"
COULOMB = ("Tsc1", "Tsc2")
NOMINAL = {"I1": 1.16e-2, "B1": 0.19, "Tsc1": 0.1, "I2": 0.235, "B2": 0.6, "K2": 1.0, "Tsc2": 0.5}


@pytest.fixture(scope="session")
def bundled(tmp_path_factory) -> Path:
    """``cosim identify rig_sbw_plant -o DIR``: bench run, validate, identify, validate."""
    out = tmp_path_factory.mktemp("identify")
    code = main(["identify", CASE, "-o", str(out)])
    assert code == 0, (out / "identify.txt").read_text() if (out / "identify.txt").exists() else code
    return out


def _estimates(path: Path) -> dict[str, dict[str, str]]:
    with path.open() as f:
        return {row["parameter"]: row for row in csv.DictReader(f)}


def _check(estimates: dict[str, float], ci: dict[str, tuple[float, float]], true: dict[str, float]) -> None:
    for name, value in true.items():
        tolerance = 0.10 if name in COULOMB else 0.05
        assert abs(estimates[name] - value) <= tolerance * abs(value), (name, estimates[name], value)
        low, high = ci[name]
        assert low <= value <= high, (name, low, value, high)
        assert low < estimates[name] < high


def test_bundled_example_recovers_the_true_plant(bundled):
    rows = _estimates(bundled / "estimates.csv")
    true = true_plant_parameters("rig_sbw_plant")
    assert list(rows) == ["I1", "B1", "Tsc1", "I2", "B2", "K2", "Tsc2"]
    assert list(next(iter(rows.values()))) == ["parameter", "true", "estimate", "ci_low", "ci_high",
                                               "ci_kind", "ci_low_robust", "ci_high_robust", "ci_robust_kind"]
    assert all(r["ci_kind"].startswith("95 % white-noise") and r["ci_robust_kind"].startswith("95 % HAC")
               for r in rows.values())
    assert {n: float(r["true"]) for n, r in rows.items()} == true
    # the perturbation is real: every true value is 14 % or more off the nominal one
    assert all(abs(true[n] / NOMINAL[n] - 1) >= 0.14 for n in true)
    _check({n: float(r["estimate"]) for n, r in rows.items()},
           {n: (float(r["ci_low"]), float(r["ci_high"])) for n, r in rows.items()}, true)
    # same model class: the HAC intervals hold the truth too
    _check({n: float(r["estimate"]) for n, r in rows.items()},
           {n: (float(r["ci_low_robust"]), float(r["ci_high_robust"])) for n, r in rows.items()}, true)
    report = (bundled / "identify.txt").read_text()
    assert "start parameters (FMU): verdict: FAIL (worst signal theta_" in report
    assert "identified parameters (FMU): verdict: PASS" in report


def test_bundled_example_residuals_are_white(bundled):
    """The residual of the right model class is the encoders' quantisation: white, and free of the
    inputs; the verdict says so and residuals.png shows it."""
    report = (bundled / "identify.txt").read_text().splitlines()
    assert "  model adequate: yes (residuals white and independent of the inputs)" in report
    for output in ("theta_1", "theta_2"):
        line = next(x for x in report if x.startswith(f"    {output}: "))
        assert line.startswith(f"    {output}: ok") and "FAILED" not in line
    png = (bundled / "residuals.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_validate_with_the_identified_ssv(bundled, capsys, tmp_path):
    log = bundled / "rig_sbw_plant.blf"
    argv = ["validate", CASE, "--data", str(log), "--no-plots", "-o", str(tmp_path)]
    assert main(argv) == 1
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("verdict:"))
    assert line.startswith("verdict: FAIL (worst signal theta_") and " at time = " in line
    assert main([*argv, "--parameters", str(bundled / "identified.ssv")]) == 0
    assert "verdict: PASS (1 of 20000 samples excluded)" in capsys.readouterr().out


def test_cosim_run_applies_the_ssv(bundled, tmp_path, capsys):
    results = tmp_path / "circle.csv"
    code = main(["run", "sbw_circle.ssp", "--stop-time", "0.05", "--quiet", "--no-metrics",
                 "--parameters", str(bundled / "identified.ssv"), "-o", str(results)])
    assert code == 0 and results.is_file()
    bad = tmp_path / "bad.ssv"
    bad.write_text((bundled / "identified.ssv").read_text().replace("sbw_plant.I1", "sbw_plant.I_none"))
    assert main(["run", "sbw_circle.ssp", "--stop-time", "0.05", "--quiet", "--no-metrics",
                 "--parameters", str(bad), "-o", str(results)]) == 2
    assert "I_none" in capsys.readouterr().err


def test_mdf4_and_asc_of_the_same_data_give_identical_estimates(bundled, tmp_path):
    """The estimation is a deterministic function of the samples the log reader hands it (the time
    base, the case's columns, the rows left out): MDF4 and ASC hand it the BLF's samples to the last
    bit, so every stage gives the bundled example's estimates from them (the output-error stage run
    from the MDF4 file, as this test did before issue 27, gave the same repr() of every estimate and
    interval); identify from the MDF4 file, end to end, gives the bundled run's stage 1."""
    case = load_case(CASE)
    blf = bundled / "rig_sbw_plant.blf"
    logs = {"blf": blf, "mf4": blf_to_mdf(blf, tmp_path / "rig.mf4"),
            "asc": blf_to_asc(blf, tmp_path / "rig.asc")}
    samples = {kind: load_case_data(case, path) for kind, path in logs.items()}
    used = ["time"] + [s.column for s in case.inputs + case.outputs]
    for kind in ("mf4", "asc"):
        for name in used:
            a, b = samples[kind].columns[name], samples["blf"].columns[name]
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), (kind, name)
        assert np.array_equal(samples[kind].excluded, samples["blf"].excluded), kind
        assert {n: samples[kind].units.get(n) for n in used} == {n: samples["blf"].units.get(n) for n in used}
    assert int(np.count_nonzero(samples["blf"].excluded)) == 1  # the one bad sample the validation reports
    case.identify = {**case.identify, "method": "equation_error"}
    from_mf4 = identify(case, tmp_path / "mf4", logs["mf4"], validate_fmu=False, echo=lambda *a: None)
    assert set(from_mf4.estimates) == set(NOMINAL)
    # the same stage 1 as the bundled run's from the BLF (its report's line: every estimate, 6 digits)
    stage_1 = [x for x in from_mf4.lines if x.startswith("  stage 1, equation error")]
    assert len(stage_1) == 1 and stage_1[0] in (bundled / "identify.txt").read_text().splitlines()


PERTURBATIONS = {
    "lighter_wheel_stiffer_rack": ({"I1": 9.5e-3, "B1": 0.25, "Tsc1": 0.07, "I2": 0.3, "B2": 0.45, "K2": 0.8,
                                    "Tsc2": 0.65}, 7),
    "mild": ({"I1": 1.3e-2, "B1": 0.165, "Tsc1": 0.12, "I2": 0.26, "B2": 0.7, "K2": 1.5, "Tsc2": 0.42}, 11),
}
CHIRP_S = 10.0  # s: the bench run and both chirps


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PERTURBATIONS))
def test_other_perturbations(name, tmp_path):
    """Two more true plants (the bundled one is the third), other latency seeds.

    The bundled example's chirps (0.2 -> 20 Hz on T_1, 0.1 -> 10 Hz on T_2) swept in 10 s instead
    of 20 s: the same bands excite the same dynamics in half the samples, so the fit, its intervals
    and the fit metrics test the same thing (measured: every estimate within 0.001 % of the truth,
    every true value inside its interval, as with the 20 s chirps) at half the bench run and replays.
    """
    plant, seed = PERTURBATIONS[name]
    log = tmp_path / f"{name}.blf"
    excitation = {ch: {**profile, "chirp_duration": CHIRP_S} for ch, profile in DEFAULT_EXCITATION.items()}
    bench_run("rig_sbw_plant", log, duration=CHIRP_S, seed=seed, plant=plant, excitation=excitation)
    result = identify(load_case(CASE), tmp_path, log, validate_fmu=False, echo=lambda *a: None)
    _check(result.estimates, result.ci, plant)
    assert all(a.nrmse < 1e-4 for a in result.fit_after)
    assert all(b.nrmse > 1e-3 for b in result.fit_before)


def test_identify_bad_cases(tmp_path, capsys):
    case = tmp_path / "case.toml"
    text = Path(load_case(CASE).path).read_text()
    case.write_text(text.replace('name = "Tsc2"\nmin = 0.0\nmax = 5.0',
                                 'name = "Tsc2"\nmin = 5.0\nmax = 1.0'))
    assert main(["identify", str(case), "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "Tsc2" in err and "min 5.0 must be below max 1.0" in err and "\n" not in err
    case.write_text(text.replace('name = "K2"', 'name = "K9"'))
    assert main(["identify", str(case), "-o", str(tmp_path), "--data", str(tmp_path / "none.blf")]) == 2
    assert "none.blf" in capsys.readouterr().err


def test_jacobian_groups_and_starts():
    """Parameters of disjoint outputs share a replay; random starts cover the bounds."""
    from cosim.identification.output_error import _groups, _latin_hypercube
    from cosim.identification.settings import read_settings

    specs = read_settings(load_case(CASE)).parameters
    groups = _groups(specs, ["theta_1", "theta_2"])
    assert len(groups) == 4  # the drive axis has four parameters, the wheel axis three
    for group in groups:
        outputs = [tuple(specs[j].outputs) for j in group]
        assert len(set(outputs)) == len(outputs)
    points = _latin_hypercube(specs, 5, seed=0)
    for j, spec in enumerate(specs):
        column = sorted(p[j] for p in points)
        # one point in each fifth of every parameter's range
        assert [int(5 * (v - spec.low) / (spec.high - spec.low)) for v in column] == [0, 1, 2, 3, 4]


MISMATCH = "rig_sbw_plant_mismatch"
TODAY = "tanh friction, ideal motors"


@pytest.fixture(scope="module")
def mismatch(tmp_path_factory):
    """``cosim identify rig_sbw_plant_mismatch``: a bench plant with stiction and motor lags, every
    candidate structure fitted (today's first), the one of the lowest BIC kept and validated."""
    out = tmp_path_factory.mktemp("mismatch")
    result = identify(load_case(MISMATCH), out, echo=lambda *a: None)
    return result, out


def test_mismatch_choice_keeps_stiction_and_lags_and_passes_validation(mismatch):
    result, out = mismatch
    report = (out / "identify.txt").read_text().splitlines()
    kept = next(x for x in report if x.startswith("  kept "))
    assert kept.startswith("  kept 'sign friction, motor lags': the lowest BIC")
    bic = {c.structure.name: c.criterion for c in result.candidates}
    assert list(bic) == [TODAY, "tanh friction, motor lags", "sign friction, motor lags"]
    assert bic["sign friction, motor lags"] < bic["tanh friction, motor lags"] < bic[TODAY]
    assert result.passed and any("identified parameters (FMU): verdict: PASS" in x for x in report)
    assert all(m.max_abs < 1e-3 for m in result.fit_after)  # the case's limit
    rows = _estimates(out / "estimates.csv")
    assert set(rows) == set(NOMINAL) | {"T_1_lag", "T_2_lag"}
    inside = []
    for name, row in rows.items():  # the right class now: within 0.2 % of the truth
        true, value = float(row["true"]), float(row["estimate"])
        assert abs(value / true - 1) < 2e-3, (name, value, true)
        if float(row["ci_low_robust"]) <= true <= float(row["ci_high_robust"]):
            inside.append(name)
    # the drive axis fits to its quantisation; the stiction fit of the wheel axis stops short of it
    # (rms 4.1e-5 against 2.5e-5 rad: the verdict says so), and B1, Tsc1, T_1_lag miss by 0.003 ... 0.15 %
    assert {"I2", "B2", "K2", "Tsc2", "T_2_lag"} <= set(inside)
    lines = [x for x in report if x.startswith("    theta_")]
    assert lines[1].startswith("    theta_2: ok")
    ssv = (out / "identified.ssv").read_text()
    assert '<ssv:Enumeration value="sign"/>' in ssv and "sbw_plant.T_2_lag" in ssv


def test_mismatch_with_today_structure_says_not_adequate_and_robust_intervals_hold(mismatch):
    """Today's structure (tanh friction, no lags), the first candidate: the white intervals miss the
    truth, the residual analysis says why, the robust intervals hold it for 6 of 7 parameters or more."""
    result, out = mismatch
    today = result.candidates[0]
    assert today.structure.name == TODAY and today.fit.names == list(NOMINAL)
    true = true_plant_parameters("rig_sbw_plant")
    assert today.analysis is not None and not today.analysis.adequate
    verdict = today.analysis.verdict()
    assert verdict.startswith("model adequate: no: theta_1 whiteness (lags 1, 2, 3")
    assert "theta_2 whiteness" in verdict and "theta_1 independence from T_1" in verdict
    fit = today.fit
    white = [n for n, lo, hi in zip(fit.names, fit.ci_low, fit.ci_high, strict=True) if lo <= true[n] <= hi]
    robust = [n for n, (lo, hi) in today.ci_robust.items() if lo <= true[n] <= hi]
    assert len(white) <= 1, white
    assert len(robust) >= 6, robust
    # wider than the white ones, but still saying something (within +-5 %)
    for j, n in enumerate(fit.names):
        lo, hi = today.ci_robust[n]
        assert lo <= fit.ci_low[j] and fit.ci_high[j] <= hi
        assert (hi - lo) / 2 < 0.05 * fit.estimates[j], n
    assert [s.extra for s in today.steps] == [["T_1_lag", "T_2_lag"]]
    report = (out / "identify.txt").read_text()
    assert f"    '{TODAY}' (as the case): BIC " in report and ", adequate no" in report
    assert (out / "residuals.png").is_file()


def test_structure_settings_errors(tmp_path, capsys):
    text = Path(load_case(MISMATCH).path).read_text()
    case = tmp_path / "case.toml"
    case.write_text(text.replace('name = "sign friction, motor lags"', 'name = "tanh friction, motor lags"'))
    assert main(["identify", str(case), "-o", str(tmp_path)]) == 2
    assert "two structures have the same name" in capsys.readouterr().err
    assert main(["identify", MISMATCH, "-o", str(tmp_path), "--structure", "none such"]) == 2
    err = capsys.readouterr().err.strip()
    assert "keep_structure = 'none such' is none of the structures" in err and "\n" not in err
    case.write_text(text.replace('set = { friction = "sign" }', 'set = { I1 = 0.1 }'))
    assert main(["identify", str(case), "-o", str(tmp_path)]) == 2
    assert "I1 already estimated" in capsys.readouterr().err
