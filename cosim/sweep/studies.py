"""The two README studies, reproducible: ``python -m cosim.sweep.studies [mrac|feel|all]``.

* **MRAC robustness** (``mrac``): ``sbw_slalom`` with every physical plant
  parameter drawn uniformly within ±30 % of table 5.1 (I1, B1, Tsc1, alpha1,
  I2, B2, K2, Tsc2), 200 Monte Carlo runs of the full 10 s, seed 1.  The
  controller's gains stay as tuned for the nominal plant.  Figure: the claims'
  figures per run against their limits.
* **Steering-feel map** (``feel``): ``sbw_circle`` (0.9 N.m driver torque) on a
  5 x 5 grid of boost scale x column stiffness ``Ksc``; the metric is the
  steering-wheel angle at the end of the run (10 s), in degrees, plus e_1 to
  show the plant still follows the chosen feel.

Each study writes ``<out>/<study>.csv`` (resumable: run the command again after
an interruption) and PNG figures next to it.  Equivalent command lines are in
:data:`COMMANDS` (printed with ``--print-commands``).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from . import prepare
from .output import parse_value, read_results
from .plot import plot_sweep
from .runner import run_sweep

PLANT_PARAMETERS = ("I1", "B1", "Tsc1", "alpha1", "I2", "B2", "K2", "Tsc2")
MRAC_VARY = {f"sbw_plant.{p}": "±30%" for p in PLANT_PARAMETERS}
FEEL_VARY = {"sbw_reference.boost_scale": "0.5:1.5:5", "sbw_reference.Ksc": "20:60:5"}
FEEL_METRICS = {"theta_sw_final_deg": "last(sbw_reference.theta_sw) * 180 / pi",
                "theta_rw_final_deg": "last(sbw_reference.theta_rw) * 180 / pi"}

COMMANDS = {
    "mrac": "cosim sweep sbw_slalom.ssp " + " ".join(f"--vary {k}=±30%" for k in MRAC_VARY)
            + " --samples 200 --seed 1 --workers 2 -o build/studies/mrac_robustness.csv",
    "feel": "cosim sweep sbw_circle.ssp --vary sbw_reference.boost_scale=0.5:1.5:5 "
            "--vary sbw_reference.Ksc=20:60:5 "
            "--metric 'theta_sw_final_deg=last(sbw_reference.theta_sw) * 180 / pi' "
            "--workers 2 -o build/studies/steering_feel.csv && "
            "cosim sweep plot build/studies/steering_feel.csv --x sbw_reference.boost_scale "
            "--y sbw_reference.Ksc --metric theta_sw_final_deg",
}


def _column(rows: list[dict[str, str]], name: str) -> np.ndarray:
    return np.array([float(parse_value(r[name])) if r[name] != "" else math.nan for r in rows])


def mrac_robustness(out_dir: Path, samples: int = 200, seed: int = 1, workers: int = 2,
                    stop_time: float | None = None, progress: bool = True, fresh: bool = False) -> list[str]:
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "mrac_robustness.csv"
    design, settings = prepare("sbw_slalom.ssp", MRAC_VARY, samples=samples, seed=seed, stop_time=stop_time)
    summary = run_sweep(design, settings, csv_path, workers=workers, progress=progress, fresh=fresh)
    lines = summary.lines()
    rows = read_results(csv_path).rows
    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        return lines + ["no successful run"]
    e1, e2 = _column(ok, "sbw.e1_max_after_1s"), _column(ok, "sbw.e2_max_after_1s")
    limit = _column(ok, "sbw.e_limit")
    t1, t2 = _column(ok, "sbw.T1_peak"), _column(ok, "sbw.T2_peak")
    drift = _column(ok, "sbw.estimate_drift_max")
    lines += [
        f"MRAC robustness: {len(ok)} of {len(rows)} runs ok",
        f"  e_1 within 2 % of peak theta_sw after 1 s: {np.sum(e1 <= limit)} of {len(ok)} runs "
        f"(worst e_1/limit {np.nanmax(e1 / limit):.3f})",
        f"  e_2 within 2 % of peak theta_sw after 1 s: {np.sum(e2 <= limit)} of {len(ok)} runs "
        f"(worst e_2/limit {np.nanmax(e2 / limit):.3f})",
        f"  peak |T_1| max {np.nanmax(t1):.3f} N.m (limit 5), "
        f"peak |T_2| max {np.nanmax(t2):.2f} N.m (limit 70)",
    ]
    if np.any(np.isfinite(drift)):
        lines.append(f"  estimate drift (last 2 s, fraction of swing) max {np.nanmax(drift):.4f} "
                     "(claim < 0.05)")
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        lines.append(f"  {len(failed)} run(s) failed; their parameters relative to the nominal values "
                     "(min .. max over the failed runs; all runs span 0.70 .. 1.30):")
        for factor in design.factors:  # uniform over the ±30 % band: its centre is the nominal value
            name = factor.name
            rel = _column(failed, name) / ((factor.a + factor.b) / 2.0)
            lines.append(f"    {name:<18s} {np.min(rel):.2f} .. {np.max(rel):.2f}")
        first = failed[0]["status"]
        lines.append(f"  first failure: {first[:160]}")
    _mrac_figure(ok, out_dir / "mrac_robustness.png", len(rows))
    for name in ("I1", "I2"):
        plot_sweep(csv_path, f"sbw_plant.{name}", "sbw.e1_max_after_1s",
                   out=out_dir / f"mrac_robustness_e1_vs_{name}.png")
    return lines


def _mrac_figure(rows: list[dict[str, str]], path: Path, total: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    limit = _column(rows, "sbw.e_limit")
    panels = [
        ("sbw.e1_max_after_1s", "max |e_1| after 1 s / limit", limit),
        ("sbw.e2_max_after_1s", "max |e_2| after 1 s / limit", limit),
        ("sbw.T1_peak", "peak |T_1| [N.m] (limit 5)", None),
        ("sbw.T2_peak", "peak |T_2| [N.m] (limit 70)", None),
    ]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for ax, (key, label, scale) in zip(axes.flat, panels, strict=True):
        values = _column(rows, key)
        if scale is not None:
            values = values / scale
        ax.hist(values[np.isfinite(values)], bins=30, color="C0", alpha=0.8)
        bound = 1.0 if scale is not None else (5.0 if "T1" in key else 70.0)
        if bound <= 1.5 * np.nanmax(values):
            ax.axvline(bound, color="C3", lw=1.5, label="limit")
            ax.legend()
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"MRAC robustness: sbw_slalom, plant parameters ±30 % ({len(rows)} of {total} Monte Carlo "
                 "runs completed)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def steering_feel(out_dir: Path, workers: int = 2, stop_time: float | None = None,
                  progress: bool = True, fresh: bool = False) -> list[str]:
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "steering_feel.csv"
    design, settings = prepare("sbw_circle.ssp", FEEL_VARY, metrics=FEEL_METRICS, stop_time=stop_time)
    summary = run_sweep(design, settings, csv_path, workers=workers, progress=progress, fresh=fresh)
    lines = summary.lines()
    for metric in ("theta_sw_final_deg", "sbw.e1_max_after_1s"):
        plot_sweep(csv_path, "sbw_reference.boost_scale", metric, y="sbw_reference.Ksc",
                   out=out_dir / f"steering_feel_{metric.replace('sbw.', '')}.png",
                   title=f"sbw_circle steering feel: {metric}")
    rows = [r for r in read_results(csv_path).rows if r["status"] == "ok"]
    if rows:
        theta = _column(rows, "theta_sw_final_deg")
        lines.append(f"steering-feel map: final theta_sw from {np.nanmin(theta):.1f} to "
                     f"{np.nanmax(theta):.1f} deg over {len(rows)} grid points")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cosim.sweep.studies",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("study", nargs="?", choices=("mrac", "feel", "all"), default="all")
    parser.add_argument("--out", type=Path, default=Path("build") / "studies")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--stop-time", type=float, default=None, help="shorter runs for a quick look")
    parser.add_argument("--fresh", action="store_true", help="start over instead of resuming")
    parser.add_argument("--print-commands", action="store_true")
    args = parser.parse_args(argv)
    if args.print_commands:
        for name, command in COMMANDS.items():
            print(f"{name}: {command}")
        return 0
    lines: list[str] = []
    if args.study in ("feel", "all"):
        lines += steering_feel(args.out, args.workers, args.stop_time, progress=sys.stderr.isatty(),
                               fresh=args.fresh)
    if args.study in ("mrac", "all"):
        lines += mrac_robustness(args.out, args.samples, workers=args.workers, stop_time=args.stop_time,
                                 progress=sys.stderr.isatty(), fresh=args.fresh)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
