"""Coverage of ``cosim identify``'s 95 % intervals over bench runs with random true plants.

For each run ``i`` (``--runs``, default 20): a true plant drawn within +-30 % of the nominal
table 5.1 values (uniform, seed ``i``), a 20 s bench run on the rig emulator (latency seed
``i``), the identification of the bundled case (the estimation alone: ``--no-validate``),
and for every parameter whether the truth lies inside the white-noise interval and inside the
HAC (robust) interval.  Two model classes:

* ``right``: the bench plant is ``sbw_plant`` itself (``rig_sbw_plant``);
* ``mismatch``: the bench plant has stiction and motor lags (``rig_sbw_plant_mismatch``:
  ``friction = "sign"``, ``T_1_lag = 0.002``, ``T_2_lag = 0.005``), the fitted structure as
  today (tanh friction, ideal motors: ``keep_structure`` = the case's first structure; the
  other candidates only widen the robust intervals, no structure is chosen).

Prints per run the parameters outside each interval and the residual verdict, then the
coverage per class (goal: HAC >= 90 % when the class is right, >= 80 % on the mismatch).

    python benchmarks/identify_coverage.py [--runs 20] [--classes right,mismatch] [--duration 20]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
NOMINAL = {"I1": 1.16e-2, "B1": 0.19, "Tsc1": 0.1, "I2": 0.235, "B2": 0.6, "K2": 1.0, "Tsc2": 0.5}
CASES = {"right": "rig_sbw_plant", "mismatch": "rig_sbw_plant_mismatch"}
GOALS = {"right": 0.90, "mismatch": 0.80}
SPREAD = 0.30


def true_plant(seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    return {n: v * float(rng.uniform(1.0 - SPREAD, 1.0 + SPREAD)) for n, v in NOMINAL.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=20, help="bench runs per model class")
    parser.add_argument("--classes", default="right,mismatch", help="comma-separated: right, mismatch")
    parser.add_argument("--duration", type=float, default=20.0, help="s of 1 kHz data per run")
    parser.add_argument("--first-seed", type=int, default=0)
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from cosim.identification.workflow import identify
    from cosim.validation.case import load_case
    from hil.bench import bench_run

    classes = [c.strip() for c in args.classes.split(",") if c.strip()]
    bad = sorted(set(classes) - set(CASES))
    if bad:
        parser.error(f"unknown class(es) {', '.join(bad)} (right, mismatch)")
    summary = []
    for cls in classes:
        case = load_case(CASES[cls])
        if case.identify.get("structures"):
            # the structure held as today (the first candidate): no choice, the others only widen
            # the robust intervals (structure sensitivity)
            case.identify = {**case.identify, "keep_structure": case.identify["structures"][0]["name"]}
        extra = dict(case.rig_run.get("plant", {})) if case.rig_run else {}
        white = robust = total = adequate = 0
        t_start = time.perf_counter()
        for i in range(args.first_seed, args.first_seed + args.runs):
            plant = {**true_plant(i), **extra}
            with tempfile.TemporaryDirectory() as tmp:
                log = Path(tmp) / "bench.blf"
                bench_run("rig_sbw_plant", log, duration=args.duration, seed=i, plant=plant)
                result = identify(case, Path(tmp) / "out", log, validate_fmu=False, echo=lambda *a: None)
            out_white = [n for n in NOMINAL if not result.ci[n][0] <= plant[n] <= result.ci[n][1]]
            out_robust = [n for n in NOMINAL
                          if not result.ci_robust[n][0] <= plant[n] <= result.ci_robust[n][1]]
            total += len(NOMINAL)
            white += len(NOMINAL) - len(out_white)
            robust += len(NOMINAL) - len(out_robust)
            ok = result.analysis is not None and result.analysis.adequate
            adequate += ok
            worst = max(abs(result.estimates[n] / plant[n] - 1.0) for n in NOMINAL)
            assert result.oe is not None
            print(f"{cls} run {i}: largest error {100 * worst:.2f} %, HAC lags {result.oe.hac_lags}, "
                  f"outside white: {', '.join(out_white) or 'none'}; outside robust: "
                  f"{', '.join(out_robust) or 'none'}; model adequate: {'yes' if ok else 'no'}", flush=True)
        line = (f"{cls} ({CASES[cls]}, {args.runs} runs, {total} parameter-runs): coverage white "
                f"{100 * white / total:.1f} %, robust {100 * robust / total:.1f} % (goal >= "
                f"{100 * GOALS[cls]:g} %: {'met' if robust >= GOALS[cls] * total else 'NOT met'}); "
                f"model adequate in {adequate} of {args.runs} runs; {time.perf_counter() - t_start:.0f} s")
        print(line, flush=True)
        summary.append(line)
    print("\n".join(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
