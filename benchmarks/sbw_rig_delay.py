"""The rig loop under CAN delay and Jacobi stepping (issue 22, section 2): tables for docs/sbw_rig.md.

    python benchmarks/sbw_rig_delay.py                 # every table (about 90 runs, 5-10 min on one core)
    python benchmarks/sbw_rig_delay.py --only told     # told delays 0-3 and Jacobi, both predictors
    python benchmarks/sbw_rig_delay.py --only untold   # one cycle more than told (both paths; commands only)
    python benchmarks/sbw_rig_delay.py --only margin   # the untold command delay at which the loop rings
    python benchmarks/sbw_rig_delay.py --only why      # what the error is made of (offline, from one run)

Columns: claims (``cosim run``'s SBW claims passed / judged), the plant's true e_1 = theta_sw - theta_1
and e_2 = theta_1 - theta_2 after 1 s in counts (what the claims' measured errors, also printed, come
within a count of), and the ringing of e_2: the largest deviation from its 25 ms moving mean after 2 s,
in counts, and its dominant frequency above 15 Hz (a limit cycle rings at 20-45 Hz with tens to
hundreds of counts; the nominal loop's quantisation noise is 1-2 counts).

A delay of ``d`` cycles is ``d`` on the commands (``sbw_bus.command_delay``) and ``d`` on the readings
(``sbw_sensors.measurement_delay``); "told" sets the MRAC's ``mrac.command_delay`` and
``mrac.measurement_delay`` to the same.  Jacobi runs use the rig systems' ``jacobi`` parameter set
(the MRAC told 2 command / 1 measurement cycles: what that stepping adds).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

import numpy as np
from sbw_rig_envelope import GAMMA_ZERO, Q, judged_claims, simulate_rig

SYSTEMS = ("slalom", "circle")
PREDICTORS = ("model", "lowpass")


def delay(told: int, commands: int, readings: int | None = None) -> dict[str, Any]:
    """``commands`` cycles on the commands and ``readings`` (default: the same) on the readings, told ``told``
    on both."""
    return {"sbw_bus.command_delay": commands,
            "sbw_sensors.measurement_delay": commands if readings is None else readings,
            "mrac.command_delay": told, "mrac.measurement_delay": told}


def ringing(t: np.ndarray, e: np.ndarray) -> tuple[float, float]:
    """(largest deviation of ``e`` from its 25 ms moving mean after 2 s, dominant frequency above 15 Hz)."""
    x = e[t > 2.0]
    if x.size < 200:
        return math.nan, math.nan
    hf = (x - np.convolve(x, np.ones(25) / 25, mode="same"))[50:-50]
    f = np.fft.rfftfreq(hf.size, float(t[1] - t[0]))
    spectrum = np.abs(np.fft.rfft(hf))
    spectrum[f < 15.0] = 0.0
    return float(np.max(np.abs(hf))), float(f[int(np.argmax(spectrum))])


def run(system: str, sets: dict[str, Any], stop: float, algorithm: str = "gauss-seidel",
        parameter_set: str | None = None) -> dict[str, Any]:
    started = time.perf_counter()
    try:
        res, m = simulate_rig(system, sets, stop, algorithm, parameter_set)
    except Exception as exc:  # noqa: BLE001 - a failed run is a row of the table
        return {"error": str(exc).splitlines()[0][:100]}
    t = np.asarray(res.time)
    after = t >= 1.0 - 1e-9
    th_sw, th_1, th_2 = (np.asarray(res[n]) for n in ("sbw_reference.theta_sw", "sbw_plant.theta_1",
                                                       "sbw_plant.theta_2"))
    judged = judged_claims(m)
    e2 = (th_1 - th_2) / Q
    ring, freq = ringing(t, e2)
    return {"e1": float(np.max(np.abs(th_sw - th_1)[after])) / Q, "e2": float(np.max(np.abs(e2[after]))),
            "me1": float(np.max(np.abs(np.asarray(res["mrac.e_1"])[after]))) / Q,
            "me2": float(np.max(np.abs(np.asarray(res["mrac.e_2"])[after]))) / Q,
            "claim": m.values.get("e_limit", math.nan) / Q,
            "claims": f"{sum('[PASS]' in line for line in judged)}/{len(judged)}",
            "failed": [line.split("]")[1].split("=")[0].replace("|", "").strip()[:28]
                       for line in judged if "[FAIL]" in line],
            "ring": ring, "freq": freq, "wall": time.perf_counter() - started}


HEADER = ("| system | case | predictor | law | claims | e_1 / e_2 true | e_1 / e_2 measured | claim "
          "| ringing of e_2 |")


def row(system: str, case: str, predictor: str, law: str, r: dict[str, Any]) -> str:
    head = f"| {system} | {case} | {predictor} | {law} |"
    if "error" in r:
        return head + f" error: {r['error']} | | | | |"
    failed = f" ({', '.join(r['failed'])})" if r["failed"] else ""
    return (head + f" {r['claims']}{failed} | {r['e1']:.1f} / {r['e2']:.1f} | "
            f"{r['me1']:.1f} / {r['me2']:.1f} | {r['claim']:.1f} | {r['ring']:.1f} at {r['freq']:.0f} Hz |")


def told_table(stop: float) -> None:
    print(HEADER)
    print("|" + "---|" * (HEADER.count("|") - 1))
    for predictor in PREDICTORS:
        for system in SYSTEMS:
            for d in range(4):
                r = run(system, {**delay(d, d), "mrac.predictor": predictor}, stop)
                print(row(system, f"delay {d} told", predictor, "MRAC", r), flush=True)
            r = run(system, {"mrac.predictor": predictor}, stop, "jacobi", "jacobi")
            print(row(system, "Jacobi (set jacobi)", predictor, "MRAC", r), flush=True)
            for d in range(1, 4):  # a CAN delay on top of Jacobi's own cycles, told
                told = {"mrac.command_delay": 2 + d, "mrac.measurement_delay": 1 + d}
                r = run(system, {**delay(0, d), **told, "mrac.predictor": predictor}, stop, "jacobi")
                print(row(system, f"Jacobi + delay {d} told", predictor, "MRAC", r), flush=True)


def untold_table(stop: float) -> None:
    print(HEADER)
    print("|" + "---|" * (HEADER.count("|") - 1))
    for predictor in PREDICTORS:
        for system in SYSTEMS:
            for d in range(4):
                r = run(system, {**delay(d, d + 1), "mrac.predictor": predictor}, stop)
                print(row(system, f"delay {d + 1} on both, told {d}", predictor, "MRAC", r), flush=True)
                r = run(system, {**delay(d, d + 1, d), "mrac.predictor": predictor}, stop)
                case = f"delay {d + 1} on the commands, told {d}"
                print(row(system, case, predictor, "MRAC", r), flush=True)


def margin_table(stop: float, largest: int) -> None:
    """Untold command delay (nothing else), MRAC and Gamma = 0: true e_2 and the ringing per cycle count."""
    header = "| system | predictor | law | " + " | ".join(f"d = {d}" for d in range(1, largest + 1)) + " |"
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    for predictor in PREDICTORS:
        for system in SYSTEMS:
            for law, extra in (("MRAC", {}), ("Gamma=0", GAMMA_ZERO)):
                cells = []
                for d in range(1, largest + 1):
                    r = run(system, {"sbw_bus.command_delay": d, "mrac.predictor": predictor, **extra}, stop)
                    cells.append("error" if "error" in r else
                                 f"{r['e2']:.0f} ({r['ring']:.0f} at {r['freq']:.0f} Hz)")
                print(f"| {system} | {predictor} | {law} | " + " | ".join(cells) + " |", flush=True)


def why_table() -> None:
    """What the told-delay error is made of, offline on one run per delay (slalom, low-pass predictor, the
    state it acted on): the reference's extrapolation over c cycles against its true future, and each
    predictor's error of theta_1 - theta_2 at the time the command arrives (replayed on the recorded readings
    and commands: the low-pass predictor, the model predictor with a constant and with a ramp load)."""
    from fmus.mrac.delay_predictor import NominalAxis, StatePredictor

    h = 1e-3
    print("| d | reference extrapolated d cycles: max error | e_2 predicted: low-pass | model, constant load "
          "| model, ramp load (rms / max, counts) |")
    print("|---|---|---|---|---|")
    for d in (1, 2, 3):
        from cosim.simulation import simulate
        res = simulate("sbw_slalom_rig.ssp", stop_time=6.0, quiet=True,
                       set_values={**delay(d, d), "mrac.predictor": "lowpass"})
        g = {n: np.asarray(res[n]) for n in res.names}
        n = len(g["mrac.T_1"])
        a, b = slice(1000, n - d - 1), slice(1000 + d, n - 1)
        ahead = d * h
        ext = g["sbw_reference.theta_sw"] + ahead * g["sbw_reference.dtheta_sw"] + 0.5 * ahead ** 2 * g[
            "sbw_reference.ddtheta_sw"]
        ref_err = float(np.max(np.abs(ext[a] - g["sbw_reference.theta_sw"][b]))) / Q
        true_e2 = (g["sbw_plant.theta_1"] - g["sbw_plant.theta_2"])[b]
        T = np.column_stack([g["mrac.T_1"], g["mrac.T_2"]])
        cells = []
        # the low-pass predictor as the MRAC runs it (its T_mean: the commands' 5 Hz low-pass)
        alpha = 1.0 - math.exp(-2.0 * math.pi * 5.0 * h)
        mean = np.zeros(2)
        pred = np.zeros(n)
        for k in range(n):
            if k >= 1:
                mean += alpha * (T[k - 1] - mean)
            th = [g[f"sbw_sensors.theta_{i}_meas"][k] for i in (1, 2)]
            om = [g[f"sbw_sensors.dtheta_{i}_meas"][k] for i in (1, 2)]
            for j in range(k - 2 * d, k):
                u = T[j] if j >= 0 else np.zeros(2)
                for i, inertia in enumerate((1.16e-2, 0.235)):
                    acc = (u[i] - mean[i]) / inertia
                    th[i] += h * om[i] + 0.5 * h * h * acc
                    om[i] += h * acc
            pred[k] = th[0] - th[1]
        err = (pred[a] - true_e2) / Q
        cells.append(f"{np.sqrt(np.mean(err ** 2)):.2f} / {np.max(np.abs(err)):.2f}")
        for order in (1, 2):
            sp = StatePredictor((NominalAxis(1.16e-2, 0.19, 0.0, 0.1), NominalAxis(0.235, 0.6, 1.0, 0.5)),
                                (11.0, 12.0), d, 2 * d, order)
            for k in range(n):
                if k >= 2 * d + 1:
                    sp.advance(tuple(T[k - 2 * d - 1]), h)
                readings = [(g[f"sbw_sensors.theta_{i}_meas"][k], g[f"sbw_sensors.dtheta_{i}_meas"][k])
                            for i in (1, 2)]
                flight = [tuple(T[j]) if j >= 0 else (0.0, 0.0) for j in range(k - 2 * d, k)]
                p = sp.predict(readings, flight, h)
                pred[k] = p[0][0] - p[1][0]
                sp.commit(readings, h)
            err = (pred[a] - true_e2) / Q
            cells.append(f"{np.sqrt(np.mean(err ** 2)):.2f} / {np.max(np.abs(err)):.2f}")
        print(f"| {d} | {ref_err:.2f} | " + " | ".join(cells) + " |", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("told", "untold", "margin", "why"), action="append")
    parser.add_argument("--stop", type=float, default=10.0, help="run length [s] of the told/untold tables")
    parser.add_argument("--margin-stop", type=float, default=4.0, help="run length [s] of the margin table")
    parser.add_argument("--largest", type=int, default=7, help="largest untold command delay of the margin")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    tables = args.only or ["why", "told", "untold", "margin"]
    for name in tables:
        print(f"\n## {name}\n")
        if name == "told":
            told_table(args.stop)
        elif name == "untold":
            untold_table(args.stop)
        elif name == "margin":
            margin_table(args.margin_stop, args.largest)
        else:
            why_table()
    print(f"{time.perf_counter() - started:.0f} s wall", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
