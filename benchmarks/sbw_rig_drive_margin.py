"""The rig's drive loop linearised: gain and phase margins over the drive's inertia (issue 22).

    python benchmarks/sbw_rig_drive_margin.py                           # as the rig systems carry it (~3 min)
    python benchmarks/sbw_rig_drive_margin.py --stepping jacobi --factors 0.55,1 --set "observer_hz=[11,10.5]"
    python benchmarks/sbw_rig_drive_margin.py --stepping jacobi --factors 1 --set inertia_2=0.176
    python benchmarks/sbw_rig_drive_margin.py --stepping jacobi --scheduled   # the model at the drive's I2

The drive assembly alone (I2*ddtheta_2 + B2*dtheta_2 + K2*theta_2 = T_2 held over each 1 ms cycle,
stepped exactly; the friction and the road torque left out) and the MRAC of ``systems/sbw_slalom_rig.toml``
with every Gamma = 0 (the failing Monte Carlo rows fail for Gamma = 0 alike: the loop, not the
adaptation) and its delay predictor (``fmus/mrac/delay_predictor.py``; its nominal friction set to 0, so
the controller is linear), the feedback assembly and the reference at rest. The loop is broken at the
drive's input: the MRAC's response C to a sinusoidal drive angle it reads (no quantisation), the drive's
exact-hold response P, and the command back ``delay`` cycles later: L = -z^-delay * C * P (delay 0:
Gauss-Seidel; 3: Jacobi, where the sensors, the MRAC and the bus each add a cycle, the MRAC then with
the system's ``jacobi`` parameter set). Printed: the gain margin (how much more loop gain, at the -180 deg
crossings with |L| < 1), the phase margin at |L| = 1 (negative: the closed loop is unstable), both with
their frequencies, 8-250 Hz. Above 20 Hz P is about 1/(I2 s^2), so the margin at
nominal I2 says how light a drive the loop holds: 20*log10(1/factor) dB less at ``factor`` times I2.
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fmus.mrac.model import DEFAULT_GAINS, Mrac  # noqa: E402

H = 1e-3
GRID_POINTS = 60
NOMINAL_2 = {"I2": 0.235, "B2": 0.6, "K2": 1.0}
FACTORS = (0.5, 0.55, 0.6, 0.7, 0.8, 0.9, 1.0, 1.2, 1.5)
#: stepping: (cycles from the reading to the command's action, the rig system's parameter set)
STEPPINGS = {"gauss-seidel": (0, None), "jacobi": (3, "jacobi")}


def rig_gains(system: str = "sbw_slalom_rig", extra: dict[str, Any] | None = None,
              parameter_set: str | None = None) -> dict[str, Any]:
    """The MRAC parameters of a rig system (and of its ``parameter_set``: the ``jacobi`` one tells the
    cycles that stepping adds), every Gamma = 0, the predictor's friction 0, then ``extra``."""
    table = tomllib.loads((ROOT / "systems" / f"{system}.toml").read_text())
    gains = dict(table["components"]["mrac"]["parameters"])
    gains.update({"Gamma_1": [0.0] * 5, "Gamma_2": [0.0] * 10, "nominal_1": [0.19, 0.0, 0.0],
                  "nominal_2": [0.6, 1.0, 0.0]})
    chosen = table.get("parameter_sets", {}).get(parameter_set, {}) if parameter_set else {}
    for key, value in chosen.items():
        unit, _, name = key.partition(".")
        if unit != "mrac":
            continue
        if name.endswith("]"):  # one element of an array parameter, 1-based
            name, index = name[:-1].split("[")
            array = list(gains.get(name, DEFAULT_GAINS[name]))
            array[int(index) - 1] = value
            gains[name] = array
        else:
            gains[name] = value
    # the linearised loop has a fixed model: the inertia schedule (the rig systems' inertia_gate_2) off; where
    # it has converged, the predictor's drive is at the drive's inertia (--scheduled: inertia_2 = I2)
    gains["inertia_gate_2"] = 0.0
    gains.update(extra or {})
    return gains


def drive_hold(i2: float, b2: float, k2: float, h: float = H) -> tuple[np.ndarray, np.ndarray]:
    """(A, b): x_{k+1} = A x_k + b u_k for x = (theta, omega) with u held over h (exact)."""
    from scipy.linalg import expm

    m = np.zeros((3, 3))
    m[0, 1] = 1.0
    m[1, :] = (-k2 / i2, -b2 / i2, 1.0 / i2)
    e = expm(m * h)
    return e[:2, :2], e[:2, 2]


def controller_response(gains: dict[str, Any], hz: float) -> complex:
    """C at ``hz``: the MRAC's command per radian of a sinusoidal drive angle it reads."""
    mrac = Mrac(gains)
    period = 1.0 / (hz * H)
    warm = 400 + int(2 * period)
    n = int(round(max(6.0, math.ceil(400 / period)) * period))
    w = 2.0 * math.pi * hz * H
    out = []
    for k in range(warm + n):
        theta, omega = 1e-3 * math.sin(w * k), 1e-3 * w / H * math.cos(w * k)
        mrac.step(k * H, H, {"theta_sw": 0.0, "dtheta_sw": 0.0, "ddtheta_sw": 0.0, "theta_1": 0.0,
                             "dtheta_1": 0.0, "theta_2": theta, "dtheta_2": omega, "tau_sw_meas": 0.0,
                             "tau_road_meas": 0.0})
        if k >= warm:
            out.append(mrac.T_sent[1])
    k = np.arange(warm, warm + n)
    basis = np.exp(-1j * w * k)
    return complex(np.dot(out, basis) / np.dot(1e-3 * np.sin(w * k), basis))


def plant_response(factor: float, hz: float) -> complex:
    """P at ``hz``: the drive's angle at the cycle's start per N.m held over the cycles (the exact hold)."""
    a, b = drive_hold(NOMINAL_2["I2"] * factor, NOMINAL_2["B2"], NOMINAL_2["K2"])
    z = np.exp(2j * math.pi * hz * H)
    return complex(np.linalg.solve(z * np.eye(2) - a, b)[0])


def loop_gain(gains: dict[str, Any], factor: float, delay: int, hz: float) -> complex:
    """L at ``hz``: the loop broken at the drive's input (the command back ``delay`` cycles later)."""
    z = np.exp(2j * math.pi * hz * H)
    return -z ** (-delay) * controller_response(gains, hz) * plant_response(factor, hz)


def margins(gains: dict[str, Any], factor: float, delay: int) -> dict[str, float]:
    """Gain margin [dB] (how much more loop gain, at the phase crossovers where |L| < 1), phase margin
    [deg] (at the gain crossovers) and their frequencies [Hz] of the broken loop, 8-250 Hz."""
    freqs = np.geomspace(8.0, 250.0, GRID_POINTS)
    z = np.exp(2j * math.pi * freqs * H)
    values = np.array([-z[i] ** (-delay) * controller_response(gains, f) * plant_response(factor, f)
                       for i, f in enumerate(freqs)])
    mag, phase = np.abs(values), np.angle(values)  # phase in (-pi, pi]: -180 deg is the wrap
    out = {"gm_db": math.inf, "gm_hz": math.nan, "pm_deg": math.inf, "pc_hz": math.nan}
    for i in range(len(freqs) - 1):
        if phase[i] < -math.pi / 2 and phase[i + 1] > math.pi / 2:  # through -180 deg, downwards
            p0, p1 = phase[i], phase[i + 1] - 2 * math.pi
            s = (-math.pi - p0) / (p1 - p0)
            m = mag[i] * (mag[i + 1] / mag[i]) ** s
            f = freqs[i] * (freqs[i + 1] / freqs[i]) ** s
            if m < 1.0 and -20 * math.log10(m) < out["gm_db"]:
                out["gm_db"], out["gm_hz"] = -20 * math.log10(m), f
        if (mag[i] - 1.0) * (mag[i + 1] - 1.0) <= 0 and mag[i] != mag[i + 1]:
            s = math.log(mag[i]) / math.log(mag[i] / mag[i + 1])
            dp = (phase[i + 1] - phase[i] + math.pi) % (2 * math.pi) - math.pi
            pm = math.degrees(phase[i] + s * dp) % 360.0 - 180.0
            if abs(pm) < abs(out["pm_deg"]):
                out["pm_deg"], out["pc_hz"] = pm, freqs[i] * (freqs[i + 1] / freqs[i]) ** s
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", action="append", default=[], help="an MRAC parameter NAME=VALUE")
    parser.add_argument("--stepping", choices=tuple(STEPPINGS), action="append")
    parser.add_argument("--factors", help="I2 factors, comma-separated (default 0.5 .. 1.5)")
    parser.add_argument("--scheduled", action="store_true",
                        help="the predictor's drive at the drive's inertia (the inertia schedule converged)")
    args = parser.parse_args(argv)
    extra: dict[str, Any] = {}
    for item in args.set:
        name, value = item.split("=", 1)
        extra[name] = tomllib.loads(f"v = {value}")["v"]
    factors = [float(x) for x in args.factors.split(",")] if args.factors else FACTORS
    print("| stepping | I2 factor | gain margin [dB] (at Hz) | phase margin [deg] (at Hz) |")
    print("|---|---|---|---|")
    for stepping in args.stepping or tuple(STEPPINGS):
        delay, parameter_set = STEPPINGS[stepping]
        gains = rig_gains(extra=extra, parameter_set=parameter_set)
        for factor in factors:
            if args.scheduled:
                gains = {**gains, "inertia_2": NOMINAL_2["I2"] * factor}
            m = margins(gains, factor, delay)
            print(f"| {stepping} | {factor:g} | {m['gm_db']:.1f} ({m['gm_hz']:.0f}) | "
                  f"{m['pm_deg']:.0f} ({m['pc_hz']:.0f}) |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
