"""Metrics of a therapy-robot run: the thesis's chapter 3 claims (issue 4) as numbers.

For a system with the instances ``patient``, ``rehab_controller`` and
``arm_plant`` (``rehab_2link``, ``rehab_3link``), from the result columns:

* per lap of the planned contour (``rehab_controller.lap``): max |e_1|, max |e_2|,
  peak |tau_q| (``e1_max_lap<k>``, ``e2_max_lap<k>``, ``tau_peak_lap<k>``, k = 1, 2, ...);
  ``e1_final``; the claim "the tracking error shrinks after the initial transient":
  max |e_1| of the last complete lap at most 5 % above that of the first lap (or of 5 cm:
  a start on the path has no transient, its laps repeat);
* ``tau_peak`` and where it happens (time, s, joint);
* the measures of the ACTUAL arm along the run (``rehab_controller.psi1..3``, computed by
  the controller from the measured q): minima, and every interval where one is negative
  (singularity crossed, joint limit passed, link end point inside the obstacle) with its
  times: each is a violation;
* ``clearance_min``: the smallest distance of any link end point to the obstacle surface,
  with every interval inside the obstacle as a violation;
* the planned contour's measures at the desired point (``psi*_d``) stay positive;
* passivity: ``W_min`` against the constant bound of (2.45, 2.46)
  ``c_2 = V_d(t0) + sup|F| int |de_1|_1 dt`` (``W_bound`` = -c_2), de_1 = e_2 - e_1;
* the generator's energy balance (2.21): ``energy_residual_max`` (max |W_d - dV_d - D_d|)
  against 1e-4 of the energy turned over (``D_d + V_d``).

* the safety measures of issue 14 (every rehab run prints them; a ``*_safe`` system is held to
  the issue's goals, :data:`SAFE_GOALS`, and each miss is a violation): time the actual arm spent
  below a joint limit, clearance, peak commanded and applied joint torque, max |e_1| after the
  first lap, min W, and the lap times (``lap_time_lap<k>``, ``lap_time``: the last complete lap).

``.values`` keys (for sweeps): ``clearance_min``, ``tau_peak``, ``W_min``, ``W_bound``,
``e1_final``, ``e1_max_last_lap``, ``psi1_min``, ``psi2_min``, ``psi3_min``,
``energy_residual_max`` and the per-lap keys above.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import Metrics, missing_columns

#: instances that make a system a rehab system
INSTANCES = ("patient", "rehab_controller", "arm_plant")
C = "rehab_controller."
#: the energy balance must hold to this fraction of the energy turned over
ENERGY_TOLERANCE = 1e-4
#: "the error shrinks": last complete lap's max |e_1| below the first lap's, or below this
E1_SMALL = 0.05  # m
#: laps that repeat (a start on the path has no transient) may differ by this factor
LAP_REPEAT = 1.05
#: at most this many violation intervals listed per measure (the count is always given)
MAX_LISTED = 12

#: issue 14's goals for the safe systems, per arm dimension: peak |tau| [N.m], max |e_1| after the
#: first lap [m]; and for both: clearance [m], min W [J], time below a joint limit [s]
SAFE_GOALS = {2: {"tau": 100.0, "e1": 0.02}, 3: {"tau": 30.0, "e1": 0.01}}
SAFE_CLEARANCE = 0.02
SAFE_W_MIN = -0.01

#: violations the thesis's own systems show with the thesis's controller (docs/systems/rehab.md, "What
#: the runs show"): (system, measure) -> what happens.  The claim line and its violations say so, and
#: the verdict counts them apart from new failures.
THESIS_KNOWN = {
    ("rehab_2link", "psi2"): "q_1 dips below its joint limit at the planned path's sharp turns",
    ("rehab_2link", "psi3"): "the thesis's q(0) (set thesis_q0) puts the elbow through the obstacle",
    ("rehab_2link", "clearance"): "the thesis's q(0) (set thesis_q0) puts the elbow through the obstacle",
}
KNOWN = "known: the thesis's own result"


def _known(system: Any, measure: str) -> str:
    """`` (known: the thesis's own result: ...)`` for a violation the thesis shows, else ``""``."""
    why = THESIS_KNOWN.get((str(getattr(system, "name", "") or ""), measure))
    return f" ({KNOWN}: {why})" if why else ""


MEASURES = (
    ("psi1", "psi1 < 0 (kinematic singularity crossed)"),
    ("psi2", "psi2 < 0 (joint limit passed)"),
    ("psi3", "psi3 < 0 (a link end point inside the obstacle)"),
)


def applies(system: Any) -> bool:
    components = getattr(system, "components", None) or {}
    return all(name in components for name in INSTANCES)


def _has(results: Any, name: str) -> bool:
    return name in results


def _vector(results: Any, base: str, dim: int) -> np.ndarray:
    return np.column_stack([np.asarray(results[f"{base}[{i}]"], float) for i in range(1, dim + 1)])


def _dimension(results: Any) -> int:
    name = f"{C}x_d[3]"
    if _has(results, name) and np.any(np.abs(np.asarray(results[name])) > 0.0):
        return 3
    if _has(results, "arm_plant.q[3]") and np.any(np.abs(np.asarray(results["arm_plant.q[3]"])) > 0.0):
        return 3
    return 2


def negative_intervals(time: np.ndarray, values: np.ndarray) -> list[tuple[float, float, float, float]]:
    """Contiguous runs where ``values < 0``: (t_start, t_end, minimum, time of the minimum)."""
    mask = values < 0.0
    out = []
    if not mask.any():
        return out
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        k = start + int(np.argmin(values[start:stop]))
        out.append((float(time[start]), float(time[stop - 1]), float(values[k]), float(time[k])))
    return out


def _laps(results: Any, time: np.ndarray) -> np.ndarray:
    if _has(results, f"{C}lap"):
        return np.asarray(results[f"{C}lap"], float).astype(int)
    s = np.asarray(results[f"{C}s"], float)
    return np.floor(s / (2.0 * math.pi)).astype(int)


def compute(results: Any, system: Any = None) -> Metrics:
    m = Metrics()
    time = np.asarray(results.time, float)
    if len(time) < 2:
        m.lines.append("rehab metrics: fewer than two samples, nothing to evaluate")
        return m
    dim = _dimension(results)
    n_joints = 3 if dim == 3 else 2
    lines = m.lines
    errors = [f"{C}{base}[{i}]" for base in ("e_1", "e_2") for i in range(1, dim + 1)]
    core = errors + [f"{C}tau_q[{i}]" for i in range(1, n_joints + 1)] + [f"{C}s"]
    missing = missing_columns(results, core)
    s = np.asarray(results[f"{C}s"], float) if _has(results, f"{C}s") else None
    if s is None:
        lines.append(f"rehab claims (thesis ch. 3), {dim}-D arm, {time[-1] - time[0]:.3g} s")
    else:
        laps = _laps(results, time)
        lines.append(f"rehab claims (thesis ch. 3), {dim}-D arm, {time[-1] - time[0]:.3g} s, "
                     f"s from {s[0]:.4g} to {s[-1]:.4g} ({laps.max() - laps.min() + 1} lap(s) begun)")
    if missing:
        m.skip("tracking error and torques per lap", missing)
    else:
        _tracking(results, time, dim, n_joints, m)
    _measures(results, time, s, m, system)
    if missing or not _has(results, f"{C}W"):
        m.skip("safety measures", missing or [f"{C}W"])
    else:
        e1 = np.linalg.norm(_vector(results, f"{C}e_1", dim), axis=1)
        tau = _vector(results, f"{C}tau_q", n_joints)
        _safety(m, results, system, time, _laps(results, time), e1, tau, dim)
    _passivity(results, time, dim, m)
    return m


def _tracking(results: Any, time: np.ndarray, dim: int, n_joints: int, m: Metrics) -> None:
    """Per lap max |e_1|, |e_2|, peak |tau_q|; the shrinking error; the torque peak; kappa."""
    v, lines = m.values, m.lines
    e1 = np.linalg.norm(_vector(results, f"{C}e_1", dim), axis=1)
    e2 = np.linalg.norm(_vector(results, f"{C}e_2", dim), axis=1)
    tau = _vector(results, f"{C}tau_q", n_joints)
    s = np.asarray(results[f"{C}s"], float)
    laps = _laps(results, time)

    # -- tracking error and torques per lap ----------------------------------------------
    complete = []
    for lap in range(int(laps.min()), int(laps.max()) + 1):
        sel = laps == lap
        if not sel.any():
            continue
        k = lap + 1
        t0, t1 = time[sel][0], time[sel][-1]
        v[f"e1_max_lap{k}"] = float(e1[sel].max())
        v[f"e2_max_lap{k}"] = float(e2[sel].max())
        v[f"tau_peak_lap{k}"] = float(np.abs(tau[sel]).max())
        is_complete = lap < laps.max()
        if is_complete:
            complete.append(k)
        lines.append(f"  lap {k}{'' if is_complete else ' (partial)'} t = {t0:.3f}..{t1:.3f} s: "
                     f"max |e_1| = {v[f'e1_max_lap{k}']:.4g} m, max |e_2| = {v[f'e2_max_lap{k}']:.4g} m/s, "
                     f"peak |tau_q| = {v[f'tau_peak_lap{k}']:.4g} N.m")
    v["e1_final"] = float(e1[-1])
    v["e1_max"] = float(e1.max())
    lines.append(f"  |e_1| at the end: {v['e1_final']:.4g} m")
    if len(complete) >= 2:
        first, last = complete[0], complete[-1]
        v["e1_max_last_lap"] = v[f"e1_max_lap{last}"]
        shrinks = v[f"e1_max_lap{last}"] <= LAP_REPEAT * max(v[f"e1_max_lap{first}"], E1_SMALL)
        lines.append(f"  [{'PASS' if shrinks else 'FAIL'}] tracking error after the transient: max |e_1| "
                     f"lap {last} {v[f'e1_max_lap{last}']:.4g} m vs lap {first} "
                     f"{v[f'e1_max_lap{first}']:.4g} m (+5 %, or < {E1_SMALL} m)")
        if not shrinks:
            m.violations.append(f"tracking error grew: max |e_1| lap {last} {v[f'e1_max_lap{last}']:.4g} m "
                                f"> lap {first} {v[f'e1_max_lap{first}']:.4g} m")
    k_peak = np.unravel_index(int(np.argmax(np.abs(tau))), tau.shape)
    v["tau_peak"] = float(abs(tau[k_peak]))
    v["tau_peak_time"] = float(time[k_peak[0]])
    v["tau_peak_s"] = float(s[k_peak[0]])
    lines.append(f"  peak |tau_q| = {v['tau_peak']:.4g} N.m (joint {k_peak[1] + 1}) at t = "
                 f"{v['tau_peak_time']:.4f} s, s = {v['tau_peak_s']:.4f} (lap {int(laps[k_peak[0]]) + 1})")
    if _has(results, f"{C}kappa"):
        kappa = np.abs(np.asarray(results[f"{C}kappa"], float))
        v["kappa_max"] = float(kappa.max())
        lines.append(f"  largest |kappa| of the planned contour passed: {v['kappa_max']:.4g} 1/m at "
                     f"t = {time[int(np.argmax(kappa))]:.4f} s")


def _measures(results: Any, time: np.ndarray, s: np.ndarray | None, m: Metrics,
              system: Any = None) -> None:
    """The actual arm's psi1..3 and obstacle clearance; the planned point's psi*_d."""
    v, lines = m.values, m.lines
    absent: list[str] = []  # one skip entry for all the measures
    for name, meaning in MEASURES:
        col = f"{C}{name}"
        if not _has(results, col):
            absent.append(col)
        else:
            values = np.asarray(results[col], float)
            k = int(np.argmin(values))
            v[f"{name}_min"] = float(values[k])
            intervals = negative_intervals(time, values)
            status = "PASS" if not intervals else f"FAIL ({len(intervals)} interval(s))"
            known = _known(system, name) if intervals else ""
            lines.append(f"  [{status}] actual arm {name} min = {values[k]:.4g} at t = {time[k]:.4f} s"
                         f"{known}")
            for t_a, t_b, low, t_low in intervals[:MAX_LISTED]:
                where = f", s = {s[np.searchsorted(time, t_low)]:.4f}" if s is not None else ""
                text = f"{meaning}: t = {t_a:.4f}..{t_b:.4f} s (min {low:.4g} at t = {t_low:.4f} s{where})"
                m.violations.append(text + (f" ({KNOWN})" if known else ""))
                lines.append(f"      {text}")
            if len(intervals) > MAX_LISTED:
                lines.append(f"      ... {len(intervals) - MAX_LISTED} more")
        planned = f"{C}{name}_d"
        if not _has(results, planned):
            absent.append(planned)
            continue
        pd = np.asarray(results[planned], float)
        v[f"{name}_d_min"] = float(pd.min())
        ok = pd.min() > 0.0
        lines.append(f"  [{'PASS' if ok else 'FAIL'}] planned contour {name} min = {pd.min():.4g} "
                     f"along the run")
        if not ok:
            m.violations.append(f"planned contour {name} < 0 at t = {time[int(np.argmin(pd))]:.4f} s")
    if not _has(results, f"{C}clearance"):
        absent.append(f"{C}clearance")
    if absent:
        m.skip("arm and planned-path measures", absent)
    if not _has(results, f"{C}clearance"):
        return
    clear = np.asarray(results[f"{C}clearance"], float)
    k = int(np.argmin(clear))
    v["clearance_min"] = float(clear[k])
    intervals = negative_intervals(time, clear)
    status = "PASS" if not intervals else f"FAIL ({len(intervals)} interval(s))"
    known = _known(system, "clearance") if intervals else ""
    lines.append(f"  [{status}] obstacle clearance of the link end points: min {clear[k]:.4g} m at "
                 f"t = {time[k]:.4f} s{known}")
    for t_a, t_b, low, t_low in intervals[:MAX_LISTED]:
        text = (f"link end point inside the obstacle: t = {t_a:.4f}..{t_b:.4f} s "
                f"(deepest {-low:.4g} m at t = {t_low:.4f} s)")
        m.violations.append(text + (f" ({KNOWN})" if known else ""))
        lines.append(f"      {text}")


def _passivity(results: Any, time: np.ndarray, dim: int, m: Metrics) -> None:
    """The passivity bound (2.45, 2.46) and the generator's energy balance (2.21, 2.22)."""
    v, lines = m.values, m.lines
    force_base = "arm_plant.F_meas" if _has(results, "arm_plant.F_meas[1]") else "patient.F"
    needs = [f"{C}W"] + [f"{C}{base}[{i}]" for base in ("e_1", "e_2") for i in range(1, dim + 1)]
    needs += [f"{force_base}[{i}]" for i in range(1, dim + 1)]
    missing = missing_columns(results, needs)
    v0 = float(np.asarray(results[f"{C}V_d"], float)[0]) if _has(results, f"{C}V_d") else 0.0
    if missing:
        m.skip("passivity bound", missing)
    else:
        work = np.asarray(results[f"{C}W"], float)
        force = np.linalg.norm(_vector(results, force_base, dim), axis=1)
        de1 = np.abs(_vector(results, f"{C}e_2", dim) - _vector(results, f"{C}e_1", dim)).sum(axis=1)
        integral = float(np.sum(0.5 * (de1[1:] + de1[:-1]) * np.diff(time)))
        bound = -(v0 + float(force.max()) * integral)
        k = int(np.argmin(work))
        v["W_min"] = float(work[k])
        v["W_bound"] = bound
        v["W_final"] = float(work[-1])
        ok = work[k] >= bound
        lines.append(f"  [{'PASS' if ok else 'FAIL'}] passivity: W min = {work[k]:.4g} J at t = "
                     f"{time[k]:.4f} s >= -c_2 = {bound:.4g} J (c_2 = V_d(0) + sup|F| int |de_1|_1 dt); "
                     f"W(end) = {work[-1]:.4g} J")
        if not ok:
            m.violations.append(f"passivity bound broken: W = {work[k]:.4g} J < {bound:.4g} J "
                                f"at t = {time[k]:.4f} s")
    missing = missing_columns(results, [f"{C}{name}" for name in ("W_d", "V_d", "D_d")])
    if missing:
        m.skip("generator energy balance", missing)
        return
    kinetic = np.asarray(results[f"{C}V_d"], float)
    w_d = np.asarray(results[f"{C}W_d"], float)
    dissipated = np.asarray(results[f"{C}D_d"], float)
    residual = np.abs(w_d - (kinetic - kinetic[0]) - dissipated)
    turnover = float(dissipated[-1]) + float(kinetic.max())
    v["energy_residual_max"] = float(residual.max())
    limit = ENERGY_TOLERANCE * max(turnover, 1e-12)
    ok = residual.max() <= limit
    lines.append(f"  [{'PASS' if ok else 'FAIL'}] generator energy balance (2.21): "
                 f"max |W_d - dV_d - D_d| = {residual.max():.3g} J (limit {limit:.3g} J; W_d(end) = "
                 f"{float(w_d[-1]):.4g} J)")
    if not ok:
        m.violations.append(f"energy balance (2.21) off by {residual.max():.3g} J > {limit:.3g} J")
    v["W_d_min"] = float(w_d.min())
    ok = w_d.min() >= -v0 - limit
    lines.append(f"  [{'PASS' if ok else 'FAIL'}] generator passivity (2.22): min W_d = "
                 f"{w_d.min():.4g} J >= -V_d(0) = {-v0:.4g} J")
    if not ok:
        m.violations.append(f"generator passivity (2.22) broken: W_d = {w_d.min():.4g} J < {-v0:.4g} J")


def _safety(m: Metrics, results: Any, system: Any, time: np.ndarray, laps: np.ndarray, e1: np.ndarray,
            tau: np.ndarray, dim: int) -> None:
    """The safety measures; their goals (:data:`SAFE_GOALS`) enforced for ``*_safe`` systems."""
    v = m.values
    starts = [float(time[k + 1]) for k in np.flatnonzero(np.diff(laps) > 0)]
    for k, (a, b) in enumerate(zip([float(time[0]), *starts], starts, strict=False), start=1):
        v[f"lap_time_lap{k}"] = b - a
    if len(starts) >= 2:
        v["lap_time"] = starts[-1] - starts[-2]
    dt = np.diff(time, append=time[-1])
    below = 0.0
    if _has(results, f"{C}psi2"):
        below = float(np.sum(dt[np.asarray(results[f"{C}psi2"], float) < 0.0]))
    v["time_below_joint_limit"] = below
    after = laps > laps.min()
    v["e1_max_after_first_lap"] = float(e1[after].max()) if after.any() else math.nan
    after_text = (f"{v['e1_max_after_first_lap']:.4g} m" if after.any()
                  else "n/a (the run ends in its first lap)")
    v["tau_peak_applied"] = v["tau_peak"]
    if _has(results, "arm_plant.tau_applied[1]"):
        applied = _vector(results, "arm_plant.tau_applied", tau.shape[1])
        v["tau_peak_applied"] = float(np.abs(applied).max())
    work_min = float(np.asarray(results[f"{C}W"], float).min())
    clear = v.get("clearance_min", math.inf)
    lap_text = f"{v['lap_time']:.3f} s" if "lap_time" in v else "n/a (fewer than 2 laps completed)"
    m.lines.append(
        f"  safety measures: below a joint limit {below:.3f} s; clearance {clear:.4g} m; "
        f"peak |tau| commanded {v['tau_peak']:.4g} N.m, applied {v['tau_peak_applied']:.4g} N.m; "
        f"max |e_1| after lap 1 {after_text}; min W {work_min:.4g} J; "
        f"lap time {lap_text}")
    name = str(getattr(system, "name", "") or "")
    if not name.endswith("_safe"):
        return
    goals = SAFE_GOALS[3 if dim == 3 else 2]
    checks = [
        (below == 0.0, f"actual arm below a joint limit for {below:.3f} s (goal: never)"),
        (clear >= SAFE_CLEARANCE, f"clearance {clear:.4g} m < {SAFE_CLEARANCE} m"),
        (v["tau_peak"] <= goals["tau"], f"peak |tau_q| {v['tau_peak']:.4g} N.m > {goals['tau']} N.m"),
        (not after.any() or v["e1_max_after_first_lap"] <= goals["e1"],
         f"max |e_1| after the first lap {v['e1_max_after_first_lap']:.4g} m > {goals['e1']} m"),
        (work_min >= SAFE_W_MIN, f"min W {work_min:.4g} J < {SAFE_W_MIN} J"),
    ]
    failed = [text for ok, text in checks if not ok]
    m.lines.append(f"  [{'PASS' if not failed else 'FAIL'}] safe-system goals: never below a "
                   f"joint limit, clearance >= {SAFE_CLEARANCE} m, |tau| <= {goals['tau']} N.m, "
                   f"|e_1| <= {goals['e1']} m after lap 1, W >= {SAFE_W_MIN} J")
    m.violations.extend(f"safe-system goal missed: {text}" for text in failed)
