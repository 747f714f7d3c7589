"""The rig loop across the envelope a real rig brings (issue 22): one row per case, as a table.

    python benchmarks/sbw_rig_envelope.py                   # the full envelope: 60 s runs, 40 samples
    python benchmarks/sbw_rig_envelope.py --reduced         # 10 s runs, 8 samples, a subset of the steps
    python benchmarks/sbw_rig_envelope.py --only step --stop 4 --algorithm jacobi --jobs 2

Every case runs with the MRAC and with the same loop with every Gamma = 0, Gauss-Seidel and Jacobi
(Jacobi with the systems' ``jacobi`` parameter set: the MRAC told the cycles that stepping adds).
Cases that replace the driver profile (steps, ramps, chirps, let-go) run on ``sbw_circle_rig`` only:
with the profile replaced the two rig systems are the same system (they differ in nothing else).
The nominal cases, the CAN delays and the Monte Carlo of the plant run on both.

Columns: claims (``cosim run``'s SBW claims passed / judged, :mod:`cosim.metrics.sbw`), the true
e_1 = theta_sw - theta_1 and e_2 = theta_1 - theta_2 (plant angles, not the encoder readings) after
1 s in counts, the peak demand (``mrac.T_i_demand``: the law's request before the clamp and rate
limit), command (``mrac.T_i``) and applied torque (``sbw_plant.T_i_motor``), the estimates' growth
(the largest second-half excursion of an estimate over its first half's: above 3 means growing), the
steady bias of the driver torque the reference sees (held-torque cases) and faults (any result column
named ``safety.*`` or containing ``fault``: its largest value; ``-`` when the run has none).
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

Q = 2.0 * math.pi / 72_000
SYSTEMS = ("circle", "slalom")
ALGORITHMS = ("gauss-seidel", "jacobi")
GAMMA_ZERO: dict[str, Any] = {**{f"mrac.Gamma_1[{i}]": 0.0 for i in range(1, 6)},
                              **{f"mrac.Gamma_2[{i}]": 0.0 for i in range(1, 11)}}
#: the plant parameters the Monte Carlo draws within +-50 % of nominal (spec sbw.md table 5.1)
PLANT_NOMINAL = {"I1": 1.16e-2, "B1": 0.19, "Tsc1": 0.1, "alpha1": 0.1,
                 "I2": 0.235, "B2": 0.6, "K2": 1.0, "Tsc2": 0.5, "alpha2": 1.0}
#: what the systems' "jacobi" parameter set tells the MRAC: (command, measurement) cycles
JACOBI_DELAY = (2, 1)
STEPS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5)
STEPS_REDUCED = (0.5, 1.75, 4.5)


@dataclass(frozen=True)
class Case:
    name: str
    sets: dict[str, Any] = field(default_factory=dict)
    systems: tuple[str, ...] = ("circle",)
    #: (t0, t1, torque): the driver holds ``torque`` over [t0, t1]: the reference's bias is judged there
    held: tuple[float, float, float] | None = None


def _table(times: list[float], torques: list[float]) -> dict[str, Any]:
    sets: dict[str, Any] = {"driver.profile": "table", "driver.table_points": len(times)}
    for i, (t, v) in enumerate(zip(times, torques, strict=True), start=1):
        sets[f"driver.table_time[{i}]"] = t
        sets[f"driver.table_torque[{i}]"] = v
    return sets


def delay_sets(told: int, actual: int) -> dict[str, Any]:
    """``actual`` cycles of CAN delay on the commands and on the readings, the MRAC told ``told``."""
    return {"sbw_bus.command_delay": actual, "sbw_sensors.measurement_delay": actual,
            "mrac.command_delay": told, "mrac.measurement_delay": told}


def plant_sample(rng: random.Random) -> dict[str, Any]:
    return {f"sbw_plant.{name}": value * rng.uniform(0.5, 1.5) for name, value in PLANT_NOMINAL.items()}


def envelope(stop: float, samples: int, reduced: bool) -> list[Case]:
    cases = [Case("nominal", systems=SYSTEMS)]
    for amplitude in (STEPS_REDUCED if reduced else STEPS):
        for sign in (1.0, -1.0):
            a = sign * amplitude
            cases.append(Case(f"step {a:+g}", {"driver.profile": "step", "driver.step_amplitude": a},
                              held=(1.1, stop, a)))
    rise = min(4.5, stop / 2 - 0.5)  # N.m/s such that the ramp tops out at 4.5 N.m by stop/2
    cases.append(Case("ramp to 4.5", {"driver.profile": "ramp", "driver.ramp_rate": 4.5 / rise,
                                      "driver.ramp_limit": 4.5}))
    cases.append(Case("ramp 4.5 and back", _table([0.0, rise, rise + 1.0, 2 * rise + 1.0],
                                                 [0.0, 4.5, 4.5, 0.0])))
    for amplitude in (0.3, 0.8, 1.5):
        chirp = {"driver.profile": "chirp", "driver.chirp_amplitude": amplitude, "driver.chirp_f0": 0.1,
                 "driver.chirp_f1": 10.0, "driver.chirp_duration": stop}
        cases.append(Case(f"chirp {amplitude:g}", chirp))
    for amplitude in (0.9, 1.4, 2.0):
        let_go = min(3.0, stop / 2)
        cases.append(Case(f"let go {amplitude:g}", _table([0.0, 0.3, let_go, let_go + 1e-3],
                                                          [0.0, amplitude, amplitude, 0.0]),
                          held=(let_go + 1.0, stop, 0.0)))
    for d in range(4):
        cases.append(Case(f"delay {d} told", delay_sets(d, d), systems=SYSTEMS))
        cases.append(Case(f"delay {d + 1}, told {d}", delay_sets(d, d + 1), systems=SYSTEMS))
    rng = random.Random(22)
    for k in range(samples):
        cases.append(Case(f"plant MC {k + 1}", plant_sample(rng), systems=SYSTEMS))
    return cases


def fault_columns(names: list[str]) -> list[str]:
    return [n for n in names if n.startswith("safety.") or "fault" in n]


def _claim_name(line: str) -> str:
    """A short name of a claim line: e_1, e_2, settle, safety, T_1, T_2."""
    for key, name in (("mrac.e_1", "e_1"), ("mrac.e_2", "e_2"), ("settle", "settle"), ("safety", "safety"),
                      ("mrac.T_1", "T_1"), ("mrac.T_2", "T_2")):
        if key in line:
            return name
    return line[:20]


def simulate_rig(system_name: str, sets: dict[str, Any], stop: float, algorithm: str = "gauss-seidel",
                 parameter_set: str | None = None) -> tuple[Any, Any]:
    """One run of ``sbw_<system_name>_rig.ssp`` and its SBW metrics (a failed run raises)."""
    from cosim.metrics import sbw as metrics
    from cosim.simulation import open_system, simulate

    system, owned = open_system(f"sbw_{system_name}_rig.ssp")
    try:
        res = simulate(system, stop_time=stop, quiet=True, set_values=sets, algorithm=algorithm,
                       parameter_set=parameter_set)
        return res, metrics.compute(res, system)
    finally:
        if owned:
            system.close()


def judged_claims(m: Any) -> list[str]:
    """The claim lines that judged: "[PASS] ..." or "[FAIL] ..." ("[not judged]" lines are not counted)."""
    return [line.strip() for line in m.lines if line.strip().startswith(("[PASS]", "[FAIL]"))]


def run(system_name: str, case: Case, algorithm: str, gamma_zero: bool, stop: float) -> dict[str, Any]:
    """One run's row."""
    from cosim.metrics import sbw as metrics

    sets = dict(case.sets)
    if gamma_zero:
        sets.update(GAMMA_ZERO)
    parameter_set = None
    if algorithm == "jacobi":
        # the rig systems' "jacobi" set tells the MRAC the cycles Jacobi stepping adds (two on the
        # commands, one on the readings: JACOBI_DELAY); a told CAN delay comes on top of them
        parameter_set = "jacobi"
        for key, extra in zip(("mrac.command_delay", "mrac.measurement_delay"), JACOBI_DELAY, strict=True):
            if key in sets:
                sets[key] += extra
    row: dict[str, Any] = {"system": system_name, "case": case.name, "algorithm": algorithm,
                           "law": "Gamma=0" if gamma_zero else "MRAC"}
    started = time.perf_counter()
    try:
        res, m = simulate_rig(system_name, sets, stop, algorithm, parameter_set)
    except Exception as exc:  # noqa: BLE001 - a failed run is a row of the table, not the end of it
        row["error"] = str(exc).splitlines()[0][:120]
        return row
    row["wall"] = time.perf_counter() - started
    t = np.asarray(res.time)
    after = t >= 1.0 - 1e-9
    th_sw, th_1, th_2 = (np.asarray(res[n]) for n in ("sbw_reference.theta_sw", "sbw_plant.theta_1",
                                                       "sbw_plant.theta_2"))
    row["e1"] = float(np.max(np.abs(th_sw - th_1)[after])) / Q
    row["e2"] = float(np.max(np.abs(th_1 - th_2)[after])) / Q
    judged = judged_claims(m)
    row["claims"] = f"{sum(line.startswith('[PASS]') for line in judged)}/{len(judged)}"
    row["failed"] = [_claim_name(line) for line in judged if line.startswith("[FAIL]")]
    for i in (1, 2):
        row[f"demand_{i}"] = float(np.max(np.abs(res[f"mrac.T_{i}_demand"])))
        row[f"command_{i}"] = float(np.max(np.abs(res[f"mrac.T_{i}"])))
        row[f"applied_{i}"] = float(np.max(np.abs(res[f"sbw_plant.T_{i}_motor"])))
    est = np.array([np.asarray(res[n]) for n in metrics.ESTIMATES])
    half = t >= t[-1] / 2
    first, second = np.ptp(est[:, ~half], axis=1), np.ptp(est[:, half], axis=1)
    row["growth"] = float(np.max(second) / np.max(first)) if np.max(first) > 0 else (
        0.0 if np.max(second) == 0 else math.inf)
    if case.held is not None:
        t0, t1, torque = case.held
        window = (t >= t0) & (t <= t1)
        seen = np.asarray(res["sbw_sensors.tau_sw_filtered"])[window]
        governed = np.asarray(res["sbw_reference.tau_sw_governed"])[window]
        # what the reference steers on: the sensor path's estimate less what the governor kept back
        row["bias"] = float(np.mean(seen) - torque) if seen.size else math.nan
        row["governed"] = float(np.max(np.abs(governed))) if seen.size else math.nan
    faults = fault_columns(list(res.names))
    row["faults"] = ", ".join(f"{n}={np.max(np.asarray(res[n])):g}" for n in faults
                              if np.max(np.abs(np.asarray(res[n]))) > 0) or ("0" if faults else "-")
    return row


def _run(args: tuple) -> dict[str, Any]:
    return run(*args)


HEADER = ("| system | case | stepping | law | claims | e_1 | e_2 | peak demand T_1 / T_2 | command | applied "
          "| est. growth | torque bias | faults |")


def format_row(row: dict[str, Any]) -> str:
    head = f"| {row['system']} | {row['case']} | {row['algorithm']} | {row['law']} |"
    if "error" in row:
        return head + f" error: {row['error']} | | | | | | | | |"
    bias = f"{row['bias']:+.3f}" if "bias" in row else ""
    claims = row["claims"] + (f" ({', '.join(row['failed'])})" if row.get("failed") else "")
    return (head + f" {claims} | {row['e1']:.1f} | {row['e2']:.1f} | "
            f"{row['demand_1']:.2f} / {row['demand_2']:.1f} | "
            f"{row['command_1']:.2f} / {row['command_2']:.1f} | "
            f"{row['applied_1']:.2f} / {row['applied_2']:.1f} | "
            f"{row['growth']:.2f} | {bias} | {row['faults']} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reduced", action="store_true",
                        help="10 s runs, 8 Monte Carlo samples, steps of +-0.5, 1.75, 4.5 N.m")
    parser.add_argument("--stop", type=float, help="run length [s] (default 60; 10 with --reduced)")
    parser.add_argument("--samples", type=int, help="Monte Carlo samples (default 40; 8 with --reduced)")
    parser.add_argument("--only", help="only the cases whose name contains this")
    parser.add_argument("--algorithm", choices=ALGORITHMS, action="append", help="(default: both)")
    parser.add_argument("--law", choices=("MRAC", "Gamma=0"), action="append", help="(default: both)")
    parser.add_argument("--jobs", type=int, default=1, help="runs in parallel (processes)")
    args = parser.parse_args(argv)
    stop = args.stop or (10.0 if args.reduced else 60.0)
    samples = args.samples if args.samples is not None else (8 if args.reduced else 40)
    cases = [c for c in envelope(stop, samples, args.reduced) if not args.only or args.only in c.name]
    laws = args.law or ["MRAC", "Gamma=0"]
    jobs = [(s, c, a, law == "Gamma=0", stop) for c in cases for s in c.systems
            for a in (args.algorithm or ALGORITHMS) for law in laws]
    print(f"{len(jobs)} runs of {stop:g} s", file=sys.stderr, flush=True)
    print(HEADER)
    print("|" + "---|" * (HEADER.count("|") - 1))
    started = time.perf_counter()
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = pool.map(_run, jobs)
            for row in rows:
                print(format_row(row), flush=True)
    else:
        for job in jobs:
            print(format_row(run(*job)), flush=True)
    print(f"{len(jobs)} runs in {time.perf_counter() - started:.0f} s wall", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
