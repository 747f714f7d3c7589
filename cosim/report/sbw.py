"""Report figures of a steer-by-wire run (thesis figures 5.5-5.13, E.1-E.20).

``driver_torque.png`` (tau_sw), ``tracking.png`` (theta_sw, theta_1, theta_2), ``e1.png`` and
``e2.png`` (with the 2 % band of the claim after 1 s), ``T1.png`` and ``T2.png`` (with the
proposed motors' limits), ``phi1_hat.png`` and ``phi2_hat.png`` (the 15 estimates, one panel
each, with the last-2-s window of the settling claim shaded).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..metrics import sbw as claims

applies = claims.applies

_PHI1 = ("B1", "K1", "Tsc1", "alpha1", "I1")
_PHI2 = ("(I2/I1) B1", "(I2/I1) K1", "(I2/I1) Tsc1", "(I2/I1) alpha1", "I2/I1",
         "B2", "K2", "Tsc2", "alpha2", "I2")


def _get(results: Any, name: str) -> np.ndarray | None:
    try:
        return np.asarray(results[name], dtype=float)
    except KeyError:
        return None


def _unit(results: Any, name: str, default: str) -> str:
    units = getattr(results, "units", {}) or {}
    return units.get(name) or default


def _legend_outside(ax: Any) -> None:
    """The legend right of the axes: it can cover no data line and no limit line."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)


def make_figures(results: Any, system: Any, out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(results.time, dtype=float)
    name = getattr(system, "name", None) or "SBW"
    written: list[Path] = []

    def save(fig: Any, file: str) -> None:
        path = out_dir / file
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    tau = _get(results, "driver.tau_sw")
    if tau is None:
        tau = _get(results, "sbw_plant.tau_sw_meas")
    if tau is not None:
        fig, ax = plt.subplots(figsize=(7, 3.2))
        ax.plot(t, tau, color="k")
        ax.set(xlabel="time [s]", ylabel="tau_sw [N.m]", title=f"{name}: driver torque profile")
        ax.grid(alpha=0.3)
        save(fig, "driver_torque.png")

    angle_names = ("sbw_reference.theta_sw", "sbw_plant.theta_1", "sbw_plant.theta_2")
    angles = [(n, _get(results, n)) for n in angle_names]
    if any(a is not None for _, a in angles):
        # the three angles coincide to a fraction of a line width: each its own style (a wide pale
        # band, a dashed and a dotted line on it), and their differences in a panel of their own
        fig, (ax, diff_ax) = plt.subplots(2, 1, figsize=(7, 5.2), sharex=True,
                                          gridspec_kw={"height_ratios": [3, 2]})
        styles = {"sbw_reference.theta_sw": {"color": "0.6", "lw": 4.0, "alpha": 0.6},
                  "sbw_plant.theta_1": {"color": "C0", "lw": 1.5, "ls": "--"},
                  "sbw_plant.theta_2": {"color": "C3", "lw": 1.2, "ls": ":"}}
        for label, data in angles:
            if data is not None:
                ax.plot(t, data, label=label, **styles[label])
        ax.set(ylabel="angle [rad]", title=f"{name}: target and plant angles")
        _legend_outside(ax)
        ax.grid(alpha=0.3)
        values = dict(angles)
        for (a, b), color in ((angle_names[:2], "C0"), (angle_names[1:], "C3")):
            if values[a] is not None and values[b] is not None:
                diff_ax.plot(t, 1e3 * (values[a] - values[b]), color=color, lw=1.0,
                             label=f"{a.split('.')[1]} - {b.split('.')[1]}")
        diff_ax.axhline(0.0, color="k", lw=0.5)
        diff_ax.set(xlabel="time [s]", ylabel="difference [mrad]")
        if diff_ax.lines[:-1]:
            _legend_outside(diff_ax)
        diff_ax.grid(alpha=0.3)
        save(fig, "tracking.png")

    theta_sw = _get(results, "sbw_reference.theta_sw")
    band = claims.ERROR_FRACTION * float(np.max(np.abs(theta_sw))) if theta_sw is not None else None
    for column, file, label in (("mrac.e_1", "e1.png", "e_1 = theta_sw - theta_1 (driver experience error)"),
                                ("mrac.e_2", "e2.png", "e_2 = theta_1 - theta_2 (locked error)")):
        data = _get(results, column)
        if data is None:
            continue
        fig, ax = plt.subplots(figsize=(7, 3.2))
        ax.plot(t, data, color="C0")
        if band is not None:
            after = t >= t[0] + claims.SETTLE_AFTER
            ax.fill_between(t[after], -band, band, color="C2", alpha=0.15, label="2 % of peak |theta_sw|")
            _legend_outside(ax)
            scale = max(band * 3.0, float(np.max(np.abs(data[after]))) * 1.2) if after.any() else None
            if scale:
                ax.set_ylim(-scale, scale)
        ax.set(xlabel="time [s]", ylabel=f"{column.split('.')[1]} [{_unit(results, column, 'rad')}]",
               title=f"{name}: {label}")
        ax.grid(alpha=0.3)
        save(fig, file)

    for column, file, limit, motor in (("mrac.T_1", "T1.png", claims.T1_LIMIT, "feedback motor"),
                                       ("mrac.T_2", "T2.png", claims.T2_LIMIT, "drive motor")):
        data = _get(results, column)
        if data is None:
            continue
        fig, ax = plt.subplots(figsize=(7, 3.2))
        ax.plot(t, data, color="C1", label=column)
        for sign in (1, -1):
            ax.axhline(sign * limit, color="r", ls="--", lw=1, label=f"{motor} limit" if sign > 0 else None)
        ax.set(xlabel="time [s]", ylabel=f"{column.split('.')[1]} [{_unit(results, column, 'N.m')}]",
               title=f"{name}: {column} (peak {np.max(np.abs(data)):.3g} N.m of {limit:g})")
        if np.max(np.abs(data)) <= limit:  # both limit lines inside the frame, with a margin
            ax.set_ylim(-1.15 * limit, 1.15 * limit)
        _legend_outside(ax)
        ax.grid(alpha=0.3)
        save(fig, file)

    for prefix, labels, file in (("mrac.phi1_hat", _PHI1, "phi1_hat.png"),
                                 ("mrac.phi2_hat", _PHI2, "phi2_hat.png")):
        series = [(i, _get(results, f"{prefix}[{i}]")) for i in range(1, len(labels) + 1)]
        series = [(i, s) for i, s in series if s is not None]
        if not series:
            continue
        cols = 5
        rows = (len(labels) + cols - 1) // cols
        fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.6 * rows + 0.9), squeeze=False,
                                 sharex=True)
        never = 0
        for ax in axes.flat:
            ax.set_visible(False)
        for i, data in series:
            ax = axes.flat[i - 1]
            ax.set_visible(True)
            ax.plot(t, data, lw=1)
            ax.axvspan(t[-1] - claims.DRIFT_WINDOW, t[-1], color="0.85")
            drift = claims.estimate_drift(t, data)
            if np.ptp(data) == 0.0:  # a flat panel says so: not a plotting fault
                never += 1
                note = f"never moved (constant {data[0]:.3g})"
            else:
                note = f"last 2 s: {100 * drift:.1f} % of swing"
            ax.set_title(f"{prefix.split('.')[1]}[{i}] ~ {labels[i - 1]}\n{note}", fontsize=8)
            unit = _unit(results, f"{prefix}[{i}]", "")
            if unit:  # each estimate has the unit of its plant parameter
                ax.set_ylabel(f"[{unit}]", fontsize=8)
            if i > len(labels) - cols:
                ax.set_xlabel("time [s]", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
        moved = f"; {never} of {len(series)} never moved in this run" if never else ""
        fig.suptitle(f"{name}: estimates {prefix.split('.')[1]} (start 0{moved})")
        save(fig, file)
    return written
