"""``cosim plot RESULTS.csv -y PATTERN ... [-o FILE.png]``: time plots of a results file.

Every ``-y`` pattern is one signal group; a group whose columns have different
units is split, so each panel has one unit on its y axis.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..errors import InputError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("plot", help="plot columns of a results CSV over time",
                              description="Time plots of a results CSV: one panel per -y pattern (and unit).")
    # nargs="?": 'cosim plot -y mrac.e_1 r.csv' hands the file to -y; plot_command takes it back
    p.add_argument("results", nargs="?", help="results CSV written by cosim run")
    p.add_argument("-y", action="extend", nargs="+", required=True, metavar="PATTERN",
                   help="columns to plot (fnmatch on instance.variable): one panel per pattern and unit")
    p.add_argument("-o", "--output", metavar="FILE.png", help="image file (default: <results stem>.png)")
    p.add_argument("--title", help="figure title (default: the results file name)")
    p.set_defaults(func=plot_command)


def panels(results: Any, patterns: list[str]) -> list[tuple[str, list[str]]]:
    """(unit, columns) per panel, in the order of the patterns."""
    out: list[tuple[str, list[str]]] = []
    for pattern in patterns:
        names = results.select(pattern)
        if not names:
            from ..spelling import did_you_mean

            more = " ..." if len(results.names) > 12 else ""
            raise InputError(f"{results.csv_path}: -y {pattern!r} matches no column"
                             f"{did_you_mean(pattern, results.names)} "
                             f"(columns: {', '.join(results.names[:12])}{more})")
        by_unit: dict[str, list[str]] = {}
        for n in names:
            by_unit.setdefault(results.units.get(n) or "", []).append(n)  # "": unknown, not "1"
        out.extend(by_unit.items())
    return out


def plot_command(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..simulation import Results

    if args.results is None:
        if len(args.y) > 1 and (args.y[-1].lower().endswith(".csv") or Path(args.y[-1]).is_file()):
            args.results = args.y.pop()
        else:
            raise InputError("the following arguments are required: results")
    output = Path(args.output) if args.output else Path(args.results).with_suffix(".png")
    supported = {f".{e}" for e in plt.gcf().canvas.get_supported_filetypes()}
    plt.close("all")
    if output.suffix.lower() not in supported:
        raise InputError(f"-o {output}: unsupported figure format {output.suffix or '(none)'!r} "
                         f"(use one of {', '.join(sorted(supported))})")
    from ..engine.results_csv import same_file

    if same_file(output, Path(args.results)):
        raise InputError(f"-o {output}: the figure would overwrite the results file (refused)")
    results = Results.from_csv(args.results)
    groups = panels(results, args.y)
    if any(not unit for unit, _ in groups):
        from ..engine.observers import units_path

        sidecar = units_path(args.results)
        print(f"cosim plot: warning: {sidecar} has no unit for some columns (or is missing): "
              "their axes say 'unit unknown'", file=sys.stderr)
    fig, axes = plt.subplots(len(groups), 1, sharex=True, figsize=(8, 2.4 * len(groups) + 0.6), squeeze=False)
    for ax, (unit, names) in zip(axes[:, 0], groups, strict=True):
        for k, n in enumerate(names):
            # the first curve solid, each later one dashed over it (its own dash), so curves that
            # coincide (mrac.T_1 and its demand where the clamp is idle) all stay visible
            style = "-" if k == 0 else (0, (5.0, 1.5 + 1.5 * k))
            ax.plot(results.time, results[n], label=n, linestyle=style, lw=1.6 if k == 0 else 1.2)
        ax.set_ylabel(f"[{unit}]" if unit else "[unit unknown]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", borderaxespad=0.0)  # beside
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(args.title or Path(args.results).name)  # which run a figure shows, when it travels alone
    fig.tight_layout()
    output.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(output, dpi=120)
    except OSError as exc:
        raise InputError(f"{output}: cannot write the figure ({exc.strerror or exc})") from None
    finally:
        plt.close(fig)
    print(f"wrote {output}")
    return 0
