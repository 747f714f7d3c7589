"""``cosim plan``: tier-1 path planning (spec rehab.md section 3) -> path table CSV + PNG.

Plans the contour the therapy robot will follow: the filter of eq. (2.11)
steers the therapist's nominal contour around the obstacle, the singularity and
the joint limits.  Writes the path table (``PathTable.to_csv``; the controller
can load it through its ``path_table`` parameter, although it plans the same
table itself from its parameters) and a figure: the workspace with the nominal
contour dashed, the planned contour, the obstacles and the arm at a few
points; and psi1, psi2, psi3 along s for both contours.

``--min-turn-radius R`` (issue 14, the safe systems' tier 1): the filter plans with the
obstacle grown by ``--obstacle-margin`` and the joint limits tightened by
``--joint-margin``, then the path is smoothed until it turns no sharper than R
(``fmus.rehab_common.path_smoothing``); the table written is the smoothed one
(parametrised by arc length), the figure shows it with the raw planned path.  Every run
prints the path's maximum curvature and its margins (obstacle clearance of every link end
point, distance of the joints to their limits).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, SimulationError
from .output_paths import writable_file


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "plan",
        help="plan the therapy robot's path (tier 1): path table CSV and a figure",
        description="Integrate the tier-1 filter (spec rehab.md section 3) for the 2-link or 3-link arm "
                    "and write the planned path table and a PNG (workspace view and measures).",
    )
    p.add_argument("--arm", choices=("2link", "3link"), default="2link", help="which arm (default 2link)")
    p.add_argument("--contour", metavar="TEXT",
                   help="nominal contour: 'expr; expr[; expr]' in s, 'points: x,y; x,y; ...' or "
                        "'file: path.csv' (default: the spec's circle of the arm)")
    p.add_argument("--x0", metavar="X,Y[,Z]",
                   help="start of the planned contour (default: the spec's x_d(0), or the contour at s=0)")
    p.add_argument("--obstacle", action="append", metavar="X,Y[,Z],R",
                   help="obstacle centre and radius (repeatable; replaces the spec's obstacle)")
    p.add_argument("--no-obstacles", action="store_true", help="plan without obstacles")
    p.add_argument("--gamma", metavar="G1,G2,G3,G4", help="Psi = g1 exp(-g2 psi); filter gains g3, g4")
    p.add_argument("--laps", type=int, default=2, help="laps to plan (default 2; the table repeats the last)")
    p.add_argument("--ds", type=float, default=2.5e-4, help="planner step in s (RK4; default 2.5e-4)")
    p.add_argument("--min-turn-radius", type=float, default=0.0, metavar="R",
                   help="curvature-bounded path: smallest turning radius [m] after the filter (default 0: "
                        "the thesis's path)")
    p.add_argument("--obstacle-margin", type=float, default=0.05, metavar="M",
                   help="with --min-turn-radius: clearance [m] kept from the obstacle (default 0.05)")
    p.add_argument("--joint-margin", type=float, default=0.005, metavar="RAD",
                   help="with --min-turn-radius: margin [rad] kept from the joint limits (default 0.005)")
    p.add_argument("-o", "--output", metavar="TABLE.csv", help="path table (default results/plan_<arm>.csv)")
    p.add_argument("--png", metavar="FIG.png", help="figure (default: the table's name with .png)")
    p.add_argument("--no-png", action="store_true", help="write no figure")
    p.add_argument("--every", type=int, default=1, help="write every k-th node to the CSV (default 1)")
    p.set_defaults(func=run)


#: the largest table ``cosim plan`` computes (nodes = laps * period / ds)
MAX_NODES = 1e7


def _floats(text: str, what: str, sizes: tuple[int, ...]) -> tuple[float, ...]:
    import math

    try:
        values = tuple(float(v) for v in text.replace(";", ",").split(","))
    except ValueError:
        raise InputError(f"{what} {text!r}: expected comma-separated numbers") from None
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"{what} {text!r}: every number must be finite")
    if len(values) not in sizes:
        expected = " or ".join(map(str, sizes))
        raise InputError(f"{what} {text!r}: expected {expected} numbers, got {len(values)}")
    return values


def build_scenario(args: argparse.Namespace) -> tuple[Any, Any]:
    """(arm, scenario) from the command line."""
    from fmus.rehab_common.arms import make_arm
    from fmus.rehab_common.scenarios import ContourError, Obstacle, parse_contour, scenario

    arm = make_arm(args.arm)
    sc = scenario(args.arm)
    dim = arm.dim
    if args.contour:
        try:
            contour = parse_contour(args.contour)
        except ContourError as exc:
            raise InputError(f"--contour: {exc}") from None
        if contour.dim != dim:
            raise InputError(f"--contour is {contour.dim}-D, the {args.arm} arm works in {dim}-D")
        sc = sc.with_changes(contour=contour, x_d0=tuple(float(v) for v in contour.point(0.0)))
    if args.x0:
        sc = sc.with_changes(x_d0=_floats(args.x0, "--x0", (dim,)))
    if args.no_obstacles:
        sc = sc.with_changes(obstacles=())
    elif args.obstacle:
        obstacles = []
        for text in args.obstacle:
            values = _floats(text, "--obstacle", (dim + 1,))
            if values[-1] <= 0:
                raise InputError(f"--obstacle {text!r}: the radius must be > 0")
            obstacles.append(Obstacle(values[:-1], values[-1]))
        sc = sc.with_changes(obstacles=tuple(obstacles))
    if args.gamma:
        sc = sc.with_changes(gamma=_floats(args.gamma, "--gamma", (4,)))
    if not arm.reachable(sc.x_d0):
        raise InputError(f"start point {sc.x_d0} is outside the {args.arm} arm's workspace")
    return arm, sc


def run(args: argparse.Namespace) -> int:
    from fmus.rehab_common.planner import PlanningError, clearance, nominal_measures, plan

    if not 1 <= args.laps <= MAX_NODES:  # (an integer of 400 digits is no float: the node count below)
        text = str(args.laps)
        laps = text if len(text) <= 15 else f"{text[:15]}... ({len(text)} digits)"
        raise InputError(f"--laps {laps}: at least 1, at most {MAX_NODES:g}")
    if not (0 < args.ds <= 0.01):
        raise InputError(f"--ds {args.ds}: expected 0 < ds <= 0.01")
    if args.every < 1:
        raise InputError(f"--every {args.every}: at least 1")
    if args.min_turn_radius < 0 or args.obstacle_margin < 0 or args.joint_margin < 0:
        raise InputError("--min-turn-radius, --obstacle-margin and --joint-margin must be >= 0")
    arm, sc = build_scenario(args)
    period = sc.contour.period
    nodes = args.laps * period / args.ds
    if not nodes <= MAX_NODES:
        raise InputError(f"--laps {args.laps} --ds {args.ds:g}: {nodes:.3g} planner nodes, more than the "
                         f"bound of {MAX_NODES:g} (fewer laps or a larger ds)")
    out = writable_file(Path(args.output) if args.output else Path("results") / f"plan_{args.arm}.csv",
                        "the path table")
    png = None if args.no_png else writable_file(Path(args.png) if args.png else out.with_suffix(".png"),
                                                 "the figure")
    started = time.perf_counter()
    raw = None
    try:
        if args.min_turn_radius > 0:
            from fmus.rehab_common.path_smoothing import safe_table

            laps = max(2, args.laps)
            table, raw, _ = safe_table(arm, sc, laps, args.min_turn_radius, args.obstacle_margin,
                                       args.joint_margin, ds=args.ds, use_cache=False)
        else:
            table = plan(arm, sc, s_end=args.laps * period, ds=args.ds)
    except PlanningError as exc:
        raise SimulationError(f"planning failed: {exc}") from None
    except ValueError as exc:
        raise InputError(str(exc)) from None
    seconds = time.perf_counter() - started
    table.to_csv(out, every=args.every)

    frames = table.frames()
    s_nom = np.linspace(0.0, period, 2001)
    nominal = nominal_measures(arm, sc, s_nom)
    step = max(1, len(table.s) // 4000)
    clear_planned = min(clearance(arm, sc, arm.ik_t(table.r[i])) for i in range(0, len(table.s), step))
    clear_nominal = min(clearance(arm, sc, arm.ik_t(sc.contour.point(s))) for s in s_nom)
    i_kappa = int(np.argmax(np.abs(frames["kappa"])))
    i_speed = int(np.argmin(frames["speed"]))
    print(f"planned {args.laps} lap(s) of the {args.arm} contour in {seconds:.2f} s "
          f"({len(table.s)} nodes, ds = {table.ds:g}); table: {out}")
    names = ("psi1", "psi2", "psi3")
    for label, rows in (("planned", table.psi), ("nominal", nominal)):
        minima = ", ".join(f"{n} {v:.4g}" for n, v in zip(names, rows[:, :3].min(axis=0), strict=True))
        print(f"  min {minima}  ({label})")
    if sc.obstacles:
        print(f"  obstacle clearance of the link end points: planned {clear_planned:.4f} m, "
              f"nominal {clear_nominal:.4f} m")
    print(f"  max |kappa| {abs(frames['kappa'][i_kappa]):.4g} 1/m at s = {table.s[i_kappa]:.4f}; "
          f"min |r'| {frames['speed'][i_speed]:.4g} at s = {table.s[i_speed]:.4f}; "
          f"lap seam mismatch {table.periodic_mismatch:.2e} m")
    from fmus.rehab_common.path_smoothing import path_margins

    for label, which in (("planned", table), ("raw (inflated constraints)", raw)):
        if which is None:
            continue
        margins = path_margins(arm, sc, which, every=max(1, len(which.s) // 4000))
        print(f"  margins of the {label} path: " + "; ".join(margins.lines()))
    if args.min_turn_radius > 0:
        print(f"  curvature-bounded: turning radius >= {args.min_turn_radius:g} m, obstacle margin "
              f"{args.obstacle_margin:g} m, joint margin {args.joint_margin:g} rad; s is arc length "
              f"(lap length {table.period:.4f} m)")
    if png is not None:
        draw_plan(arm, sc, table, png, raw=raw)
        print(f"  figure: {png}")
    return 0


def draw_plan(arm: Any, sc: Any, table: Any, path: Path, arm_poses: int = 8, raw: Any = None) -> Path:
    """Workspace view + psi1..3 along s of the planned and the nominal contour (and, for a
    curvature-bounded path, the raw planned one it was smoothed from, and |kappa| of both)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fmus.rehab_common.planner import nominal_measures

    period = sc.contour.period
    s_nominal = np.linspace(0.0, table.s_end, 4001)
    nominal = nominal_measures(arm, sc, s_nominal)
    rbar = np.array([sc.contour.point(s) for s in s_nominal if s <= period + 1e-3])
    fig = plt.figure(figsize=(13, 7.5 if raw is None else 9.0))
    grid = fig.add_gridspec(3 if raw is None else 4, 2, width_ratios=(1.2, 1.0))
    three_d = arm.dim == 3
    ax = fig.add_subplot(grid[:, 0], projection="3d" if three_d else None)
    coords = (rbar[:, 0], rbar[:, 1], rbar[:, 2]) if three_d else (rbar[:, 0], rbar[:, 1])
    ax.plot(*coords, "k--", lw=1, label="nominal contour")
    r = table.r
    if raw is not None:
        ax.plot(*(raw.r[:, k] for k in range(arm.dim)), color="C1", lw=1.0,
                label="raw planned (inflated constraints)")
    ax.plot(*(r[:, k] for k in range(arm.dim)), "C0", lw=1.6,
            label="smoothed, curvature-bounded" if raw is not None else "planned contour")
    ax.plot(*(np.array(sc.x_d0)[k] for k in range(arm.dim)), "C0o", ms=5, label="x_d(0)")
    for k, obstacle in enumerate(sc.obstacles):
        c, R = np.array(obstacle.center), obstacle.radius
        label = "obstacle" if k == 0 else None
        if three_d:
            u, v = np.meshgrid(np.linspace(0, 2 * math.pi, 25), np.linspace(0, math.pi, 13))
            ax.plot_wireframe(c[0] + R * np.cos(u) * np.sin(v), c[1] + R * np.sin(u) * np.sin(v),
                              c[2] + R * np.cos(v), color="C3", lw=0.4, label=label)
        else:
            ax.add_patch(plt.Circle(tuple(c), R, color="C3", alpha=0.25, label=label))
    # the arm at a few points of the last lap
    last = np.flatnonzero(table.s >= table.lap_start)
    for j, i in enumerate(last[:: max(1, len(last) // arm_poses)][:arm_poses]):
        q = arm.ik_t(r[i])
        pts = [np.zeros(arm.dim)] + [np.array(p) for p in arm.link_points_t(q)]
        pts = np.array(pts)
        ax.plot(*(pts[:, k] for k in range(arm.dim)), "-o", color="0.45", lw=1.2, ms=3,
                label="arm (IK of the planned contour)" if j == 0 else None)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if three_d:
        ax.set_zlabel("z [m]")
        # zoom < 1 keeps the z label inside the 3-D panel (at 1 it ran into the psi2 panel)
        ax.set_box_aspect((np.ptp(rbar[:, 0]), np.ptp(rbar[:, 1]), max(np.ptp(rbar[:, 2]), 0.5)), zoom=0.85)
    else:
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
    ax.set_title(f"{arm.name} arm: planned vs nominal contour")
    handles, names = ax.get_legend_handles_labels()
    # measures: planned (first lap and beyond) and nominal, along s; a curvature-bounded path
    # (s = arc length) against the raw planned one on the same arc-length axis, plus |kappa|
    labels = ("psi1 = det(J J^T) [1]", "psi2 (joint limits) [1]", "psi3 (obstacles) [1]")
    if raw is not None:
        raw_arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(raw.r, axis=0), axis=1))))
        keep = raw_arc <= table.s_end
        raw_kappa = np.abs(raw.frames()["kappa"])
    first = None
    for k in range(3):
        axk = fig.add_subplot(grid[k, 1], sharex=first)
        first = first or axk
        if raw is not None:
            axk.plot(raw_arc[keep], raw.psi[keep, k], "C1", lw=1.0, label="raw planned")
            axk.plot(table.s, table.psi[:, k], "C0", lw=1.2, label="smoothed")
        else:
            axk.plot(table.s, table.psi[:, k], "C0", lw=1.2, label="planned")
            axk.plot(s_nominal, nominal[:, k], "k--", lw=1, label="nominal")
        axk.axhline(0.0, color="C3", lw=0.8)
        if k > 0:  # show the sign changes near zero
            axk.set_yscale("symlog", linthresh=1e-2)
        axk.set_ylabel(labels[k], fontsize=9)
        axk.grid(True, alpha=0.3)
        if k == 0:
            axk.legend(loc="lower right", bbox_to_anchor=(1.0, 1.02), ncol=2, fontsize=8, borderaxespad=0.0)
            axk.set_title("measures along the path", loc="left", fontsize=10)
    axk.set_xlabel("arc length along the path [m]" if raw is not None else "path parameter s [rad]")
    if raw is not None:
        ax.set_title(f"{arm.name} arm: curvature-bounded vs raw planned path")
        axk = fig.add_subplot(grid[3, 1], sharex=first)
        axk.semilogy(raw_arc[keep], np.maximum(raw_kappa[keep], 1e-3), "C1", lw=1.0, label="raw planned")
        axk.semilogy(table.s, np.maximum(np.abs(table.frames()["kappa"]), 1e-3), "C0", lw=1.2,
                     label="smoothed")
        axk.axhline(1.0 / table.meta["min_radius"], color="C3", lw=0.8, ls="--", label="1 / R_min")
        axk.set_ylabel("|kappa| [1/m]", fontsize=9)
        axk.set_xlabel("arc length along the path [m]")
        axk.grid(True, alpha=0.3)
        axk.legend(loc="lower right", bbox_to_anchor=(1.0, 1.02), ncol=3, fontsize=8, borderaxespad=0.0)
    # the workspace legend below the figure's left half: in the axes it covered lines, and
    # tight_layout does not make room for one hanging off a 3-D axes
    fig.legend(handles, names, loc="lower left", bbox_to_anchor=(0.02, 0.0), ncol=3, fontsize=8)
    fig.tight_layout(rect=(0.0, 0.06, 1.0, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
