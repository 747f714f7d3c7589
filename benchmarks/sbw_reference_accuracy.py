"""Accuracy and work of ``sbw_reference``'s integrator against a tight scipy Radau solution.

The plain model (:class:`fmus.sbw_reference.model.SbwReference`, defaults but ``input_hold =
interpolate``, as in the bundled systems) is stepped at 1 ms with the driver torque sampled at
each step's end (``cosim run``'s Gauss-Seidel order).  The reference is scipy's Radau (rtol 1e-10,
atol 1e-13, the analytic Jacobian, ``max_step`` 1 ms) of the same equations driven by the *same*
held input (the line between consecutive samples; the first step holds its sample), so the
difference is the integration error alone, not the input hold's.  Printed per case: the largest
and the rms error of theta_sw (in encoder counts of 2*pi/72000 rad), dtheta_sw, y_rack and
theta_rw; the sub-steps, rejected steps, kink splits, the trial steps that located the kinks
and the ROS2 calls (every trial counted) per 10 s; the plain model's CPU time per macro step (median, p90).

Both integrations are measured in one run: the default (exact steps on the tables' linear
pieces, ROS2 sub-steps across kinks) and ``exact_linear_steps = false`` (ROS2 sub-steps only,
the integration before issue 16's exact steps); ``--integrations exact`` or ``ros2`` picks one.

``--model-root`` imports the model from another checkout (e.g. a worktree of main), for an A/B
of two versions of the integrator (run the script once per root; the Radau solutions are the
same).

    python benchmarks/sbw_reference_accuracy.py [--cases slalom,circle] [--stop 10]
                                                [--integrations exact,ros2]
                                                [--model-root /path/to/other/checkout]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
ENCODER_COUNT = 2.0 * math.pi / 72000.0
DT = 1e-3
REPORTED = (("theta_sw", 0, ENCODER_COUNT, "counts"), ("dtheta_sw", 1, 1.0, "rad/s"),
            ("y_rack", 3, 1.0, "m"), ("theta_rw", 5, 1.0, "rad"))


def samples(case: str, n: int) -> np.ndarray:
    """The held input's corner values at t = 0, dt, ..., n*dt (Gauss-Seidel: end-of-step samples)."""
    from fmus.driver.model import Driver

    driver = Driver({"profile": case})
    tau = np.array([driver.value(k * DT)[0] for k in range(n + 1)])
    tau[0] = tau[1]  # the first step holds its (end-of-step) sample constant
    return tau


def run_model(tau: np.ndarray, params: dict[str, object] | None = None
              ) -> tuple[np.ndarray, dict[str, float], list[int]]:
    from fmus.sbw_reference.model import DEFAULTS, SbwReference

    params = {k: v for k, v in (params or {}).items() if k in DEFAULTS}  # an older model: its default
    m = SbwReference({"input_hold": "interpolate", **params})
    calls = [0]
    ros2 = m._ros2_substep

    def counted(*args):  # type: ignore[no-untyped-def]
        calls[0] += 1
        return ros2(*args)

    m._ros2_substep = counted  # type: ignore[method-assign]
    n = len(tau) - 1
    states = np.empty((n + 1, 7))
    states[0] = m.x
    cpu = []
    for k in range(n):
        c0 = time.process_time_ns()
        m.step(k * DT, DT, {"tau_sw": float(tau[k + 1])})
        cpu.append(time.process_time_ns() - c0)
        states[k + 1] = m.x
    counts = {"exact_steps": getattr(m, "exact_steps", "-"),
              "substeps": m.substeps_taken, "rejected": m.rejected_steps, "kink_splits": m.kink_splits,
              "kink_trials": getattr(m, "kink_trials", "-"), "ros2_calls": calls[0]}
    return states, counts, cpu


def radau(tau: np.ndarray) -> np.ndarray:
    from scipy.integrate import solve_ivp

    from fmus.sbw_reference.model import SbwReference

    m = SbwReference()
    grid = np.arange(len(tau)) * DT

    def u(t: float) -> float:
        return float(np.interp(t, grid, tau))

    sol = solve_ivp(lambda t, x: m.derivatives(x, u(t)), (0.0, grid[-1]), [0.0] * 7, method="Radau",
                    rtol=1e-10, atol=1e-13, t_eval=grid, jac=lambda t, x: m.jacobian(x, u(t)),
                    max_step=DT)
    if not sol.success:
        raise SystemExit(f"Radau failed: {sol.message}")
    return sol.y.T


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="slalom,circle")
    parser.add_argument("--stop", type=float, default=10.0)
    parser.add_argument("--integrations", default="exact,ros2",
                        help="exact (the default model), ros2 (exact_linear_steps = false), or both")
    parser.add_argument("--model-root", type=Path, default=ROOT)
    args = parser.parse_args(argv)
    sys.path.insert(0, str(args.model_root.resolve()))
    n = int(round(args.stop / DT))
    print(f"sbw_reference from {args.model_root.resolve()}, 1 ms macro steps, {args.stop:g} s, "
          "error against Radau (rtol 1e-10) on the same held input")
    integrations = {"exact": {}, "ros2": {"exact_linear_steps": False}}
    chosen = [name.strip() for name in args.integrations.split(",")]
    unknown = sorted(set(chosen) - set(integrations))
    if unknown:
        parser.error(f"--integrations: unknown {unknown} (one of {', '.join(integrations)})")
    for case in args.cases.split(","):
        tau = samples(case, n)
        ref = radau(tau)
        for integration in chosen:
            states, counts, cpu = run_model(tau, integrations[integration])
            cpu.sort()
            print(f"{case}, {integration}: " + ", ".join(f"{k} {v}" for k, v in counts.items())
                  + f"; cpu per step median {statistics.median(cpu) / 1e3:.1f} us, "
                  f"p90 {cpu[int(0.9 * (len(cpu) - 1))] / 1e3:.1f} us, total {sum(cpu) / 1e9:.3f} s")
            for name, i, scale, unit in REPORTED:
                err = (states[:, i] - ref[:, i]) / scale
                rms = math.sqrt(float(np.mean(err ** 2)))
                print(f"  {name:<10} max {np.max(np.abs(err)):.4e}  rms {rms:.4e} "
                      f"{unit}  (peak |state| {np.max(np.abs(ref[:, i])) / scale:.4g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
