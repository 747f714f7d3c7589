"""Metrics of a steer-by-wire run: the thesis's claims (chapter 5, issue 3) as numbers.

For a run of a system with the instances ``sbw_reference``, ``mrac`` and
``sbw_plant`` (and usually ``driver``):

* ``e1_max_after_1s``, ``e2_max_after_1s``: max |mrac.e_1|, |mrac.e_2| over
  [start + 1 s, end], against 2 % of the run's peak |sbw_reference.theta_sw|
  (``e_limit``);
* ``estimate_drift_max``: for every estimate (``mrac.phi1_hat[1..5]``,
  ``mrac.phi2_hat[1..10]``) its movement (max - min) over the last 2 s divided
  by its total swing over the run; the largest of these against 5 %
  (judged only when the run is at least 4 s long; NaN otherwise); an estimate
  that never moves counts as settled (movement 0), and ``estimates_constant``
  says how many did not move;
* ``T1_peak``, ``T2_peak``: max |mrac.T_1|, |mrac.T_2| against the proposed
  motors' 5 N.m and 70 N.m (tables 5.2, 5.3).

On a rig (a ``cosim run --rig`` run: the results carry ``sbw_plant.safety_fault``; or a system
with an ``sbw_sensors`` instance, the ``*_rig`` systems) the error limit is
``max(2 % of peak |theta_sw|, RIG_COUNTS encoder counts)`` and the errors are printed in counts
too: the measured angles are whole counts, so a limit below a few counts judges the encoder, not
the controller.  ``counts_per_turn`` comes from the system's ``sbw_sensors`` parameter (default
72,000, the rig's encoders).

On a rig the safety layer's faults are a claim too (``safety_fault``, the first fault's code, 0 when
none): the columns ``sbw_bus.fault`` / ``sbw_bus.faults`` of a ``*_rig`` system (the simulated
safety layer) or ``sbw_plant.safety_fault`` / ``sbw_plant.safety_faults`` of a ``--rig`` run; the
line names each latched fault and when the first latched (:mod:`hil.safety`; a ``SHUTDOWN`` at
the end of a rig run is no fault).

``compute`` returns ``.values`` (keys above plus ``theta_sw_peak``,
``e_limit``, ``e1_rms_after_1s``, ``e2_rms_after_1s``), ``.lines`` (one line
per claim with PASS/FAIL, printed at the end of ``cosim run``) and
``.violations`` (one message per failed claim).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import Metrics, missing_columns

#: the thesis's claims, as limits
ERROR_FRACTION = 0.02  # of the peak |theta_sw|
SETTLE_AFTER = 1.0  # s after start
DRIFT_WINDOW = 2.0  # s before the end
DRIFT_FRACTION = 0.05  # of each estimate's total swing
T1_LIMIT = 5.0  # N.m, NSK Megatorque feedback motor
T2_LIMIT = 70.0  # N.m, EPS drive motor
#: on a rig the error limit is at least this many encoder counts
RIG_COUNTS = 3
COUNTS_PER_TURN = 72_000
#: instances that make a system an SBW system
INSTANCES = ("sbw_reference", "mrac", "sbw_plant")
ESTIMATES = tuple(f"mrac.phi1_hat[{i}]" for i in range(1, 6)) + tuple(
    f"mrac.phi2_hat[{i}]" for i in range(1, 11)
)


def _instances(system: Any) -> set[str]:
    components = getattr(system, "components", None)
    if components is None:
        return set()
    return set(components)


def applies(system: Any) -> bool:
    """True for a system with the SBW instances (sbw_reference, mrac, sbw_plant)."""
    return set(INSTANCES) <= _instances(system)


def _column(results: Any, name: str) -> np.ndarray | None:
    try:
        return np.asarray(results[name], dtype=float)
    except KeyError:
        return None


def estimate_drift(time: np.ndarray, values: np.ndarray, window: float = DRIFT_WINDOW) -> float:
    """Movement of ``values`` over the last ``window`` seconds over its total swing (0 if constant)."""
    swing = float(np.max(values) - np.min(values))
    last = values[time >= time[-1] - window - 1e-9]
    moved = float(np.max(last) - np.min(last))
    if swing == 0.0:
        return 0.0
    return moved / swing


def rig_counts_per_turn(results: Any, system: Any) -> int | None:
    """Encoder counts per turn if the run is on a rig (real, emulated or simulated), else None."""
    if system is not None and "sbw_sensors" in _instances(system):
        counts_column = _column(results, "sbw_sensors.counts_1")
        if counts_column is not None and not np.any(counts_column):
            return None  # ideal encoders (counts_per_turn = 0, e.g. the ideal_sensors set)
        try:
            value = system.parameter_values().get(("sbw_sensors", "counts_per_turn"))
        except Exception:  # noqa: BLE001 - the default when the system cannot say
            value = None
        counts = int(value) if value is not None else COUNTS_PER_TURN
        return counts if counts > 0 else None
    if _column(results, "sbw_plant.safety_fault") is not None:
        return COUNTS_PER_TURN
    return None


def _verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def compute(results: Any, system: Any = None) -> Metrics:
    """The claims' figures of one run (see the module docstring)."""
    out = Metrics()
    values: dict[str, float] = out.values
    lines: list[str] = out.lines
    time = np.asarray(results.time, dtype=float)
    if time.size < 2:
        lines.append("sbw metrics: fewer than two samples recorded")
        return out
    start, end = float(time[0]), float(time[-1])
    theta_sw = _column(results, "sbw_reference.theta_sw")
    peak = float(np.max(np.abs(theta_sw))) if theta_sw is not None else math.nan
    e_limit = ERROR_FRACTION * peak
    counts = rig_counts_per_turn(results, system)
    q = 2.0 * math.pi / counts if counts else 0.0
    limit_text = "2 % of peak |theta_sw|"
    if counts:
        e_limit = max(e_limit, RIG_COUNTS * q)
        limit_text = f"max(2 % of peak |theta_sw|, {RIG_COUNTS} counts)"
        values["rad_per_count"] = q
    if theta_sw is not None:
        values["theta_sw_peak"] = peak
        values["e_limit"] = e_limit
    after = time >= start + SETTLE_AFTER - 1e-9
    headline = f"SBW claims (thesis ch. 5), run {start:g} s .. {end:g} s"
    lines.append(headline + (f", peak |theta_sw| = {peak:.6g} rad" if theta_sw is not None else ""))
    for key, column, label in (("e1", "mrac.e_1", "driver experience error e_1"),
                               ("e2", "mrac.e_2", "locked error e_2")):
        missing = missing_columns(results, [column, "sbw_reference.theta_sw"])
        if missing:
            values[f"{key}_max_after_1s"] = math.nan  # a sweep's column stays, the line is skipped
            out.skip(f"max |{column}| after {SETTLE_AFTER:g} s", missing)
            continue
        data = _column(results, column)
        assert data is not None
        if not after.any():
            values[f"{key}_max_after_1s"] = math.nan
            lines.append(f"  [not judged] {label} (run shorter than {SETTLE_AFTER:g} s)")
            continue
        worst = float(np.max(np.abs(data[after])))
        values[f"{key}_max_after_1s"] = worst
        values[f"{key}_rms_after_1s"] = float(np.sqrt(np.mean(data[after] ** 2)))
        ok = worst <= e_limit
        where = float(time[after][int(np.argmax(np.abs(data[after])))])
        in_counts = f" ({worst / q:.1f} counts)" if q else ""
        limit_counts = f" ({e_limit / q:.1f} counts)" if q else ""
        lines.append(f"  [{_verdict(ok)}] max |{column}| after {SETTLE_AFTER:g} s = {worst:.3e} "
                     f"rad{in_counts} (at t = {where:.3f} s) vs {limit_text} = {e_limit:.3e} "
                     f"rad{limit_counts}")
        if not ok:
            out.violations.append(f"{column}: max |e| after {SETTLE_AFTER:g} s = {worst:.3e} rad "
                                  f"> {e_limit:.3e} rad at t = {where:.3f} s")
    drifts = {}
    moved: dict[str, bool] = {}
    missing = missing_columns(results, list(ESTIMATES))
    if len(missing) == len(ESTIMATES):
        values["estimate_drift_max"] = math.nan
        out.skip("estimates settle", missing)
    elif end - start >= 2 * DRIFT_WINDOW - 1e-9:
        for name in ESTIMATES:
            data = _column(results, name)
            if data is not None:
                drifts[name] = estimate_drift(time, data)
                moved[name] = bool(np.ptp(data) > 0.0)
    if drifts:
        # among equal movements name one that did move (a constant estimate has movement 0 too)
        worst_name = max(drifts, key=lambda name: (drifts[name], moved[name]))
        worst = drifts[worst_name]
        values["estimate_drift_max"] = worst
        constant = sum(not m for m in moved.values())
        values["estimates_constant"] = float(constant)
        ok = worst < DRIFT_FRACTION
        note = f"; {constant} of {len(drifts)} never moved" if constant else ""
        lines.append(f"  [{_verdict(ok)}] estimates settle: largest movement over the last "
                     f"{DRIFT_WINDOW:g} s = {100 * worst:.2f} % of its swing ({worst_name}{note}) vs "
                     f"{100 * DRIFT_FRACTION:g} %")
        if not ok:
            out.violations.append(f"{worst_name} moved {100 * worst:.2f} % of its swing over the last "
                                  f"{DRIFT_WINDOW:g} s (limit {100 * DRIFT_FRACTION:g} %)")
    elif len(missing) < len(ESTIMATES):
        values["estimate_drift_max"] = math.nan
        lines.append(f"  [not judged] estimates settle (needs a run of at least {2 * DRIFT_WINDOW:g} s)")
    _safety_claim(results, time, out)
    for key, column, limit, motor in (("T1_peak", "mrac.T_1", T1_LIMIT, "feedback motor"),
                                      ("T2_peak", "mrac.T_2", T2_LIMIT, "drive motor")):
        data = _column(results, column)
        if data is None:
            values[key] = math.nan
            out.skip(f"peak |{column}|", [column])
            continue
        peak_t = float(np.max(np.abs(data)))
        values[key] = peak_t
        ok = peak_t <= limit
        where = float(time[int(np.argmax(np.abs(data)))])
        lines.append(f"  [{_verdict(ok)}] peak |{column}| = {peak_t:.3f} N.m (at t = {where:.3f} s) vs "
                     f"{motor} limit {limit:g} N.m")
        if not ok:
            out.violations.append(f"{column}: peak {peak_t:.3f} N.m exceeds the {motor}'s {limit:g} N.m "
                                  f"at t = {where:.3f} s")
    return out


#: (first fault code, bitmask of every fault) columns of the safety layer: simulated, then the rig's
SAFETY_COLUMNS = (("sbw_bus.fault", "sbw_bus.faults"), ("sbw_plant.safety_fault", "sbw_plant.safety_faults"))


def _safety_claim(results: Any, time: np.ndarray, out: Metrics) -> None:
    """The rig safety layer's line: no fault (PASS), or the faults it latched and when (FAIL)."""
    from fmus.sbw_common.safety import Fault, fault_bit, fault_names

    for code_column, mask_column in SAFETY_COLUMNS:
        codes = _column(results, code_column)
        if codes is None:
            continue
        codes = np.where(codes == int(Fault.SHUTDOWN), 0.0, codes)  # the end of a rig run
        masks = _column(results, mask_column)
        mask = int(np.max(masks)) if masks is not None and masks.size else 0
        mask &= ~fault_bit(Fault.SHUTDOWN)
        latched = np.flatnonzero(codes != 0)
        if latched.size == 0 and not mask:
            out.values["safety_fault"] = 0.0
            out.lines.append(f"  [PASS] rig safety ({code_column}): no fault")
            return
        first = int(latched[0]) if latched.size else 0
        code = int(codes[first]) if latched.size else 0
        out.values["safety_fault"] = float(code)
        try:
            name = Fault(code).name
        except ValueError:
            name = f"code {code}"
        others = [n for n in fault_names(mask) if n != name]
        also = f" (then also {', '.join(others)})" if others else ""
        out.lines.append(f"  [FAIL] rig safety ({code_column}): {name} latched at "
                         f"t = {float(time[first]):.3f} s{also}; the rig went to its safe state")
        out.violations.append(f"{code_column}: safety fault {name} latched at t = {float(time[first]):.3f} s")
        return
