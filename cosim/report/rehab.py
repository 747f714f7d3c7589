"""Report figures of a therapy-robot run (thesis chapter 3, figures 3.3-3.11 and 3.13-3.19).

* ``measures_along_s.png``: psi1, psi2, psi3 of the planned contour at the desired point against
  s (figures 3.3, 3.5, 3.7 / 3.13, 3.14, 3.16), zero line marked;
* ``measures_along_run.png``: the same measures of the ACTUAL arm (from its joint angles)
  against time, with every interval below zero shaded (violations);
* ``workspace.png``: the workspace (figures 3.4, 3.6, 3.8, 3.11 / 3.15, 3.19): obstacle, nominal
  contour dashed, x_d(t) thin, the actual tip path x(t) thick, the arm drawn at a few instants
  (at the sharp turns and the closest approach to the obstacle among them);
* ``e1.png``: the tracking error e_1(t) per component and its norm (figures 3.9 / 3.17), lap
  boundaries marked;
* ``torques.png``: joint torques tau_q(t) and the task-space control tau_bar(t) (figures 3.10 /
  3.18), the peak marked;
* ``passivity.png``: W(t) with its bound -c_2, and the energy balance terms of (2.21);
* ``comparison.png`` (a ``*_safe`` system, issue 14): the thesis system (the same name without
  ``_safe``, run here for the same time) overlaid on the safe one: the tip paths in the
  workspace, |e_1|, the peak joint torque, and W.

Geometry (arm lengths, obstacle, nominal contour) comes from the system's default parameter
set, else from the spec's scenario of the arm.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..metrics import rehab as claims

applies = claims.applies
C = claims.C


def _get(results: Any, name: str) -> np.ndarray | None:
    try:
        return np.asarray(results[name], dtype=float)
    except KeyError:
        return None


def _vector(results: Any, base: str, dim: int) -> np.ndarray | None:
    cols = [_get(results, f"{base}[{i}]") for i in range(1, dim + 1)]
    if any(c is None for c in cols):
        return None
    return np.column_stack(cols)


def _defaults(system: Any) -> dict[tuple[str, str], Any]:
    try:
        return system.parameter_values(None)
    except Exception:  # noqa: BLE001 - a system without parameter sets: the spec values
        return {}


def _assign(params: dict[str, Any], name: str, value: Any) -> None:
    """Set a parameter by FMI scalar name (``x_d0[2]`` sets element 2 of the vector)."""
    if "[" in name:
        base, index = name[:-1].split("[")
        if isinstance(params.get(base), list):
            params[base][int(index) - 1] = value
    elif name in params:
        params[name] = value


def geometry(system: Any, dim: int) -> tuple[Any, Any]:
    """The arm and the scenario (obstacles, nominal contour) the run used, as far as known:
    the controller's parameters of the system's default set over the spec's scenario."""
    from fmus.rehab_common.fmu_parameters import (
        ARM_VARS,
        PLANNER_VARS,
        arm_from_parameters,
        scenario_from_parameters,
        scenario_parameter_values,
    )
    from fmus.rehab_common.scenarios import scenario

    kind = "3link" if dim == 3 else "2link"
    params: dict[str, Any] = {}
    for var in (*ARM_VARS, *PLANNER_VARS):
        params[var.name] = list(var.start) if isinstance(var.start, (list, tuple)) else var.start
    params["arm"] = kind
    for name, value in scenario_parameter_values(scenario(kind)).items():
        _assign(params, name, value)
    for (inst, name), value in _defaults(system).items():
        if inst == "rehab_controller" and name != "arm":
            _assign(params, name, value)
    arm = arm_from_parameters(params)
    return arm, scenario_from_parameters(params, arm)


def _shade_negative(ax: Any, time: np.ndarray, values: np.ndarray) -> int:
    intervals = claims.negative_intervals(time, values)
    for t0, t1, _, _ in intervals:
        ax.axvspan(t0, t1, color="tab:red", alpha=0.2, lw=0)
    return len(intervals)


def _lap_lines(ax: Any, time: np.ndarray, laps: np.ndarray | None) -> None:
    if laps is None:
        return
    for k in np.flatnonzero(np.diff(laps) > 0):
        ax.axvline(time[k + 1], color="0.6", lw=0.7, ls=":")


def _legend_outside(ax: Any, below: bool = False) -> None:
    """A legend outside the axes (right, or below them): it hides no data line."""
    if below:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize=8)
    else:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)


def make_figures(results: Any, system: Any, out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    time = np.asarray(results.time, dtype=float)
    dim = claims._dimension(results)
    n = 3 if dim == 3 else 2
    laps = _get(results, C + "lap")
    written: list[Path] = []

    system_name = getattr(system, "name", None)

    def save(fig: Any, name: str) -> None:
        path = out_dir / name
        if system_name:  # which system (2-link or 3-link) a figure shows, as the SBW figures say
            ax = fig.axes[0]
            for loc in ("center", "left"):
                if ax.get_title(loc):
                    ax.set_title(f"{system_name}: {ax.get_title(loc)}", loc=loc)
                    break
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    # -- measures ----------------------------------------------------------------------------
    s = _get(results, C + "s")
    labels = {"psi1": "psi1 (singularity) [1]", "psi2": "psi2 (joint limits) [1]",
              "psi3": "psi3 (obstacle) [1]"}
    if s is not None and _get(results, C + "psi1_d") is not None:
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for ax, name in zip(axes, ("psi1", "psi2", "psi3"), strict=True):
            ax.plot(s, _get(results, f"{C}{name}_d"), lw=1.0)
            ax.axhline(0.0, color="k", lw=0.6)
            ax.set_ylabel(labels[name])
        axes[0].set_title("measures of the planned contour at the desired point")
        axes[-1].set_xlabel("path parameter s [rad]")
        save(fig, "measures_along_s.png")
    if _get(results, C + "psi1") is not None:
        fig, axes = plt.subplots(4, 1, figsize=(8, 8.5), sharex=True)
        for ax, name in zip(axes, ("psi1", "psi2", "psi3", "clearance"), strict=True):
            values = _get(results, C + name)
            if values is None:
                continue
            ax.plot(time, values, lw=1.0)
            ax.axhline(0.0, color="k", lw=0.6)
            count = _shade_negative(ax, time, values)
            ax.set_ylabel(labels.get(name, "clearance [m]"))
            if count:
                ax.set_title(f"{count} interval(s) below zero (shaded)", fontsize=9, loc="right")
            elif np.ptp(values) == 0.0:  # e.g. the clearance of a scenario without an obstacle
                ax.set_title(f"constant {values[0]:.3g} along the run", fontsize=9, loc="right")
            _lap_lines(ax, time, laps)
        axes[0].set_title("measures of the actual arm along the run", loc="left")
        axes[-1].set_xlabel("time [s]")
        save(fig, "measures_along_run.png")

    # -- workspace ------------------------------------------------------------------------------
    x_d = _vector(results, C + "x_d", dim)
    x = _vector(results, "arm_plant.x", dim)
    q = _vector(results, "arm_plant.q", n)
    if x_d is not None:
        arm, sc = geometry(system, dim)
        fig = plt.figure(figsize=(7.5, 7))
        ax = fig.add_subplot(111, projection="3d" if dim == 3 else None)
        grid = np.linspace(0.0, sc.contour.period, 400)
        nominal = np.array([sc.contour.point(float(v)) for v in grid])
        ax.plot(*nominal.T, "k--", lw=1.0, label="nominal contour")
        if x is not None:  # under x_d: where the tip tracks tightly (the safe systems) x_d shows on it
            ax.plot(*x.T, color="tab:orange", lw=2.5, alpha=0.8, label="x(t) (actual tip)")
        ax.plot(*x_d.T, color="tab:blue", lw=0.8, label="x_d(t) (planned, time-parameterized)")
        for obstacle in sc.obstacles:
            if dim == 2:
                ax.add_patch(plt.Circle(obstacle.center, obstacle.radius, color="0.3", alpha=0.6))
            else:
                u, v = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
                cx, cy, cz = obstacle.center
                r = obstacle.radius
                ax.plot_surface(cx + r * np.cos(u) * np.sin(v), cy + r * np.sin(u) * np.sin(v),
                                cz + r * np.cos(v), color="0.3", alpha=0.35, lw=0)
        if q is not None:
            kappa = _get(results, C + "kappa")
            picks = [0]
            if kappa is not None and len(kappa):
                picks.append(int(np.argmax(np.abs(kappa))))
            clearance = _get(results, C + "clearance")
            if clearance is not None and len(clearance):
                picks.append(int(np.argmin(clearance)))
            picks.append(len(time) - 1)
            base = (0.0,) * dim
            # each pose a shade of green, its time in the legend (labels beside the tips overlapped
            # each other and the arm)
            poses = list(dict.fromkeys(picks))
            for shade, k in zip(np.linspace(0.35, 0.9, len(poses)), poses, strict=True):
                points = np.array([base, *arm.link_points_t(tuple(q[k]))])
                ax.plot(*points.T, "-o", color=plt.cm.Greens(shade), lw=2.0, ms=4, alpha=0.9,
                        label=f"arm at t = {time[k]:.2f} s")
        if dim == 2:
            ax.set_aspect("equal")
        else:
            ax.set_zlabel("z [m]")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"workspace ({arm.name}): obstacle, contours, arm at a few instants")
        _legend_outside(ax, below=True)
        save(fig, "workspace.png")

    # -- tracking error ----------------------------------------------------------------------------
    e1 = _vector(results, C + "e_1", dim)
    if e1 is not None:
        fig, ax = plt.subplots(figsize=(8, 4))
        # |e_1| a wide pale band under the components: where one component is all of the error the
        # two coincide, and a thin black line drawn over it hid the component
        ax.plot(time, np.linalg.norm(e1, axis=1), color="0.55", lw=3.5, alpha=0.6, label="|e_1|")
        for i in range(dim):
            ax.plot(time, e1[:, i], lw=0.9, label=f"e_1[{i + 1}]")
        _lap_lines(ax, time, laps)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("e_1 = x_d - x [m]")
        ax.set_title("tracking error (dotted: laps of the planned contour)")
        _legend_outside(ax)
        save(fig, "e1.png")

    # -- torques -------------------------------------------------------------------------------------
    tau = _vector(results, C + "tau_q", n)
    tau_bar = _vector(results, C + "tau_bar", dim)
    if tau is not None:
        fig, axes = plt.subplots(2 if tau_bar is not None else 1, 1, figsize=(8, 6), sharex=True,
                                 squeeze=False)
        ax = axes[0][0]
        for i in range(n):
            ax.plot(time, tau[:, i], lw=0.8, label=f"tau_q[{i + 1}]")
        k, j = np.unravel_index(int(np.argmax(np.abs(tau))), tau.shape)
        # the peak marked, its note in the legend (beside the frame: it covers no line)
        ax.plot(time[k], tau[k, j], "rv", ls="none",
                label=f"peak |tau_q[{j + 1}]|:\n{abs(tau[k, j]):.0f} N.m at t = {time[k]:.3f} s")
        ax.set_ylabel("joint torque [N.m]")
        ax.set_title("joint torques tau_q and the task-space control tau_bar")
        _legend_outside(ax)
        if tau_bar is not None:
            ax = axes[1][0]
            for i in range(dim):
                ax.plot(time, tau_bar[:, i], lw=0.8, label=f"tau_bar[{i + 1}]")
            ax.set_ylabel("task-space control [N]")
            _legend_outside(ax)
        axes[-1][0].set_xlabel("time [s]")
        save(fig, "torques.png")

    # -- passivity --------------------------------------------------------------------------------------
    work = _get(results, C + "W")
    if work is not None:
        metrics = claims.compute(results, system)
        fig, ax = plt.subplots(figsize=(10, 4))
        ax.plot(time, work, lw=1.4, label="W = int F^T dx dt (user on robot)")
        for name, label in (("W_d", "W_d = int F^T dx_d dt"), ("V_d", "V_d = m_d/2 |v_d|^2"),
                            ("D_d", "D_d = int v_d^T B v_d dt")):
            values = _get(results, C + name)
            if values is not None:
                ax.plot(time, values, lw=0.9, label=label)
        bound = metrics.values.get("W_bound")
        if bound is not None and math.isfinite(bound):
            ax.axhline(bound, color="tab:red", ls="--", lw=0.9, label=f"-c_2 = {bound:.3g} J")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("energy [J]")
        ax.set_title("passivity observer and the generator's energy balance (2.21)")
        _legend_outside(ax)  # beside: below the axes it covered the time axis's label
        save(fig, "passivity.png")

    thesis_name = str(system_name or "")
    if thesis_name.endswith("_safe") and x is not None and e1 is not None and tau is not None:
        from ..simulation import simulate

        base = thesis_name[: -len("_safe")]
        thesis = simulate(f"{base}.ssp", stop_time=float(time[-1]), quiet=True)
        fig = comparison_figure(thesis, results, dim, base, thesis_name, geometry(system, dim))
        save(fig, "comparison.png")
    return written


def comparison_figure(thesis: Any, safe: Any, dim: int, thesis_name: str, safe_name: str,
                      arm_and_scenario: tuple[Any, Any]) -> Any:
    """Thesis vs safe system: tip paths, |e_1|, peak |tau_q| per sample, W (issue 14)."""
    import matplotlib.pyplot as plt

    n = 3 if dim == 3 else 2
    _, sc = arm_and_scenario
    fig = plt.figure(figsize=(13, 8))
    grid = fig.add_gridspec(3, 2, width_ratios=(1.0, 1.3))
    ax = fig.add_subplot(grid[:, 0], projection="3d" if dim == 3 else None)
    for res, name, color in ((thesis, thesis_name, "tab:red"), (safe, safe_name, "tab:blue")):
        x = _vector(res, "arm_plant.x", dim)
        ax.plot(*x.T, color=color, lw=1.2, label=f"{name}: actual tip x(t)")
    for obstacle in sc.obstacles:
        if dim == 2:
            ax.add_patch(plt.Circle(obstacle.center, obstacle.radius, color="0.3", alpha=0.4,
                                    label="obstacle"))
        else:
            u, v = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
            cx, cy, cz = obstacle.center
            r = obstacle.radius
            ax.plot_surface(cx + r * np.cos(u) * np.sin(v), cy + r * np.sin(u) * np.sin(v),
                            cz + r * np.cos(v), color="0.3", alpha=0.3, lw=0)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if dim == 2:
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
    else:
        ax.set_zlabel("z [m]")
    ax.set_title(f"tip paths, thesis ({thesis_name}) vs safe")
    ax.legend(loc="upper left", fontsize=8)
    panels = (("|e_1| [m]", lambda r: np.linalg.norm(_vector(r, C + "e_1", dim), axis=1), "log"),
              ("max_i |tau_q,i| [N.m]", lambda r: np.abs(_vector(r, C + "tau_q", n)).max(axis=1), "log"),
              ("W = int F^T dx dt [J]", lambda r: _get(r, C + "W"), "linear"))
    for k, (label, column, scale) in enumerate(panels):
        axk = fig.add_subplot(grid[k, 1])
        for res, name, color in ((thesis, thesis_name, "tab:red"), (safe, safe_name, "tab:blue")):
            values = column(res)
            text = f"max {np.max(values):.3g}" if k < 2 else f"min {np.min(values):.3g}"
            axk.plot(res.time, np.maximum(values, 1e-6) if scale == "log" else values, color=color, lw=0.9,
                     label=f"{name} ({text})")
        axk.set_yscale(scale)
        if scale == "log":  # room above the curves for the legend
            low, high = axk.get_ylim()
            axk.set_ylim(low, high * 30.0)
        axk.set_ylabel(label)
        axk.grid(True, alpha=0.3)
        axk.legend(fontsize=8, loc="upper center" if k < 2 else "upper left", ncol=2 if k < 2 else 1)
    axk.set_xlabel("time [s]")
    return fig
