"""CPU time of one replay of ``cosim identify`` (the cost function's unit of work) per friction model.

Makes the mismatch example's data once (``rig_sbw_plant_mismatch``'s bench run: 20 s, both motors
driven by chirps, a plant with stiction and motor lags), then replays it into the plain
``sbw_plant`` model (:class:`cosim.identification.model_replay.ModelReplay`) at the true parameters
with ``friction = "sign"`` (the fixed grid: 10 TR-BDF2 sub-steps per 1 ms step and axis, the
kept structure's 77 replays) and ``"tanh"`` (error-controlled sub-steps, the other two structures'
78 replays), ``--repeat`` times each, and prints the CPU time per replay (median; the CPU time, not
the wall time: the machine is often shared).

Measured (issue 27, a shared 2-core machine at load 3-4, so +-20 %): sign 0.38-0.46 CPU-s per replay,
tanh 0.25-0.28.  Before the fused sub-step loop (``CoulombAxis.advance_repeated``) a sign replay took
0.54 s at a similar load; the plant's sign-friction step alone, the old and the new model alternating
in one process, went from 0.73-0.77 s to 0.53-0.56 s per 20,000 steps (1.4x).

    python benchmarks/identify_replay.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="replays per friction model")
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from cosim.identification.model_replay import ModelReplay
    from cosim.identification.workflow import _arrays, rig_run_log
    from cosim.validation.case import load_case
    from cosim.validation.data import load_case_data
    from cosim.validation.runner import open_unit

    case = load_case("rig_sbw_plant_mismatch")
    with tempfile.TemporaryDirectory() as tmp:
        log, truth = rig_run_log(case, Path(tmp))
        data = load_case_data(case, log)
        unit, base = open_unit(case)
        try:
            t, inputs, outputs, _ = _arrays(case, data, unit)
        finally:
            unit.close()
    parameters = {**base, **case.parameters}
    print(f"data: {t.size} samples, true plant {truth}")
    for friction in ("sign", "tanh"):
        replay = ModelReplay(case, t, inputs, list(outputs), {**parameters, "friction": friction})
        times = []
        for _ in range(args.repeat):
            start = time.process_time()
            replay.simulate(truth)
            times.append(time.process_time() - start)
        print(f"friction {friction}: {statistics.median(times):.3f} CPU-s per replay "
              f"(min {min(times):.3f}, {args.repeat} replays)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
