"""Accuracy and work of ``sbw_plant``'s sub-step schemes against a scipy Radau reference.

For each case the two axes (tanh friction, table 5.1) are integrated with the torques held per
1 ms macro step: by scipy's Radau (rtol 1e-11, atol 1e-14, restarted at every macro step), by
the fixed grid (``tol_theta = 0``: 10 TR-BDF2 sub-steps of 0.1 ms) and by the default
(error-controlled sub-steps, exact steps where the friction saturates).  Printed per case and
state: the largest error divided by the largest |state|, the ratio default/fixed (<= 1: no
worse), the TR-BDF2 steps per axis and macro step and the plain-model CPU time per macro step.

Cases: ``sine`` (T_1 = 0.12 sin 4t, T_2 = 1.5 sin 3t, tau_sw = 0.05, 1.5 s: the convergence
test's), ``steps`` (torque steps across and below the Coulomb levels), ``stick_slip`` (a slow
triangle: stick, break-away, slide, stop), and, with ``--csv``, the plant inputs recorded in a
``cosim run`` result (columns ``mrac.T_1``, ``mrac.T_2``, ``driver.tau_sw``,
``sbw_reference.tau_road``; e.g. ``cosim run sbw_circle.ssp``'s CSV).

    python benchmarks/sbw_plant_accuracy.py [--csv results/sbw_circle.csv] [--cases sine,steps]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fmus.sbw_plant.model import PlantParameters, SbwPlant  # noqa: E402

H = 1e-3


def synthetic_cases() -> dict[str, list[tuple[float, float]]]:
    """Axis torques (u1, u2) per macro step."""
    p = PlantParameters()
    levels = ((0.15, 0.8), (0.05, 0.3), (-0.15, -1.2), (0.0, 0.0), (0.3, 2.0), (-0.08, -0.45))

    def triangle(t: float) -> float:
        return 2.0 * abs((t / 0.75) % 2.0 - 1.0) - 1.0

    return {
        "sine": [(p.alpha1 * 0.05 + 0.12 * math.sin(4 * k * H), 1.5 * math.sin(3 * k * H))
                 for k in range(1500)],
        "steps": [levels[int(k * H / 0.2) % len(levels)] for k in range(1600)],
        "stick_slip": [(0.13 * triangle(k * H), 0.65 * triangle(k * H) + 0.5 * math.sin(2 * k * H))
                       for k in range(3000)],
    }


def recorded_case(csv: Path) -> list[tuple[float, float]]:
    """The plant's axis torques from a cosim result (Gauss-Seidel: tau_sw, tau_road of step k+1)."""
    p = PlantParameters()
    head = csv.read_text().splitlines()[0].split(",")
    data = np.loadtxt(csv, delimiter=",", skiprows=1)

    def col(name: str) -> np.ndarray:
        return data[:, head.index(name)]

    t1, t2, tsw, troad = col("mrac.T_1"), col("mrac.T_2"), col("driver.tau_sw"), col("sbw_reference.tau_road")
    return [(p.alpha1 * tsw[k + 1] + t1[k], p.alpha2 * troad[k + 1] + t2[k]) for k in range(len(t1) - 1)]


def radau(torques: list[tuple[float, float]]) -> np.ndarray:
    from scipy.integrate import solve_ivp

    p = PlantParameters()
    out = []
    for I, B, K, Tsc, axis in ((p.I1, p.B1, p.K1, p.Tsc1, 0), (p.I2, p.B2, p.K2, p.Tsc2, 1)):
        def rhs(t: float, y: np.ndarray, u: float, I=I, B=B, K=K, Tsc=Tsc) -> list[float]:
            return [y[1], (u - B * y[1] - K * y[0] - Tsc * math.tanh(y[1] / p.v_eps)) / I]

        def jac(t: float, y: np.ndarray, u: float, I=I, B=B, K=K, Tsc=Tsc) -> list[list[float]]:
            return [[0.0, 1.0], [-K / I, -(B + Tsc / p.v_eps * (1.0 - math.tanh(y[1] / p.v_eps) ** 2)) / I]]

        y = np.zeros(2)
        rows = []
        for k, u in enumerate(torques):
            y = solve_ivp(rhs, (k * H, (k + 1) * H), y, method="Radau", rtol=1e-11, atol=1e-14, jac=jac,
                          args=(u[axis],)).y[:, -1]
            rows.append(y)
        out.append(np.array(rows))
    return np.hstack(out)


def plant_run(torques: list[tuple[float, float]],
              params: dict) -> tuple[np.ndarray, float, tuple[float, float]]:
    # u_i = T_i (alpha = 1, tau = 0), the motor limits off: the integrators alone, as Radau sees them
    plant = SbwPlant(dict(params, alpha1=1.0, alpha2=1.0, T_1_max=math.inf, T_2_max=math.inf))
    rows = np.empty((len(torques), 4))
    start = time.process_time()
    for k, (u1, u2) in enumerate(torques):
        plant.step(k * H, H, {"T_1": u1, "T_2": u2})
        rows[k] = (plant.feedback.theta, plant.feedback.omega, plant.drive.theta, plant.drive.omega)
    cpu = (time.process_time() - start) / len(torques)
    n = len(torques)
    return rows, cpu, (plant.feedback.tr_bdf2_steps / n, plant.drive.tr_bdf2_steps / n)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--csv", type=Path, default=None, help="a cosim result with the plant's inputs")
    parser.add_argument("--cases", default="sine,steps,stick_slip", help="comma-separated synthetic cases")
    args = parser.parse_args(argv)
    cases = {name: torques for name, torques in synthetic_cases().items() if name in args.cases.split(",")}
    if args.csv is not None:
        cases[args.csv.stem] = recorded_case(args.csv)
    print(f"{'case':<12}{'scheme':<9}{'theta_1':>10}{'dtheta_1':>10}{'theta_2':>10}{'dtheta_2':>10}"
          f"{'steps/axis':>13}{'cpu us':>8}")
    worst = 0.0
    for name, torques in cases.items():
        ref = radau(torques)
        scale = np.max(np.abs(ref), axis=0)
        errors = {}
        for scheme, params in (("fixed", dict(tol_theta=0.0)), ("default", {})):
            rows, cpu, steps = plant_run(torques, params)
            errors[scheme] = np.max(np.abs(rows - ref), axis=0) / scale
            print(f"{name:<12}{scheme:<9}" + "".join(f"{e:>10.2e}" for e in errors[scheme])
                  + f"{steps[0]:>7.2f}{steps[1]:>6.2f}{cpu * 1e6:>8.1f}")
        ratio = errors["default"] / errors["fixed"]
        worst = max(worst, float(np.max(ratio)))
        print(f"{name:<12}{'ratio':<9}" + "".join(f"{r:>10.2f}" for r in ratio))
    print(f"largest error ratio default/fixed: {worst:.2f} ({'no worse' if worst <= 1.0 else 'WORSE'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
