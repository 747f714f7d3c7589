"""``benchmarks/plain_loop.py`` in CPU time: the plain-model loop and the run's stepping, both timed
with ``time.process_time`` instead of the wall clock, so that other jobs on a shared machine do not
enter the figures (the computation measured is the same; only the clock differs).

    python benchmarks/plain_loop_cpu.py [SYSTEM ...] [--stop-time 10] [--tree PATH]

``--tree`` runs another checkout's ``cosim`` and ``benchmarks/plain_loop.py`` (an A/B: alternate
the trees, several times, each in a fresh process).
"""

from __future__ import annotations

import argparse
import sys
import time
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("systems", nargs="*", default=["sbw_circle.ssp", "rehab_2link.ssp"])
    parser.add_argument("--stop-time", type=float, default=10.0)
    parser.add_argument("--tree", type=Path, default=ROOT, help="the checkout to measure (default: this one)")
    args = parser.parse_args(argv)
    tree = args.tree.resolve()
    sys.path[:0] = [str(tree), str(tree / "benchmarks")]
    import plain_loop

    import cosim.simulation as simulation
    try:
        from cosim.export.systems import resolve_system
    except ImportError:  # a tree from before cosim/ was grouped into engine/, units/, export/
        from cosim.systems import resolve_system  # type: ignore[no-redef]

    if not Path(simulation.__file__).resolve().is_relative_to(tree):
        raise SystemExit(f"{simulation.__file__} is not in {tree}")

    cpu_clock = types.SimpleNamespace(**{k: getattr(time, k) for k in dir(time) if not k.startswith("_")})
    cpu_clock.perf_counter = time.process_time
    plain_loop.time = cpu_clock  # type: ignore[assignment]
    simulation.time = cpu_clock  # type: ignore[assignment]  # the run's stepping clock only
    print(f"{'system':<16} {'plain CPU [s]':>13} {'inside CPU [s]':>14} {'ratio':>6}")
    for name in args.systems:
        plain, inside, _ = plain_loop.plain_loop(resolve_system(name), args.stop_time)
        print(f"{Path(name).stem:<16} {plain:>13.3f} {inside:>14.3f} {inside / plain:>5.2f}x", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
