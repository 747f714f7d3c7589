"""Sweep speed-up with 2 dask workers against 1, and the per-run overhead of the sweep machinery.

    python benchmarks/sweep_speedup.py [--runs 16] [--stop-time 5] [--system sbw_slalom.ssp]

Measures, for the same Monte Carlo design (``sbw_plant.I1=±30%``):

* direct: ``simulate()`` + metrics in this process, system loaded once (no sweep code),
  paired with the sweep's worker function on the same runs (its own overhead);
* serial sweep: ``run_sweep(serial=True)`` (design, worker function, CSV rows, progress);
* LocalCluster with 1 and with 2 worker processes (cluster start-up reported apart).

Speed-up = run phase with 1 worker / run phase with 2 (start-up excluded; also shown
with it).  Per-run overhead = time outside the runs' own wall time / runs.  The load
average is printed, and the speed-up of a pure-Python CPU task on the same kind of
cluster as a reference: on a machine shared with other jobs the speed-up is bounded
by the free cores, not by the sweep; "workers busy" (the runs' own wall time over
workers x run phase) tells the two apart: near 100 % means the sweep machinery
keeps every worker fed and any missing speed-up is CPU contention.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from cosim.simulation import simulate
from cosim.sweep import prepare
from cosim.sweep.execute import execute_run, load_system, system_metrics
from cosim.sweep.runner import run_sweep


def _spin(n: int) -> float:
    """A pure-Python CPU task (no FMU, no I/O): what the machine's free cores give right now."""
    x = 0.0
    for i in range(n):
        x += (i % 7) * 0.5
    return x


def _reference_speedup(tasks: int, n: int) -> tuple[float, float]:
    """Wall time of ``tasks`` spin tasks on a LocalCluster of 1 and of 2 worker processes."""
    import logging

    from distributed import Client, LocalCluster

    times = []
    for workers in (1, 2):
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                          silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
            client.gather(client.map(_spin, [1000] * workers, pure=False))  # workers warm
            t0 = time.perf_counter()
            client.gather(client.map(_spin, [n] * tasks, pure=False))
            times.append(time.perf_counter() - t0)
    return times[0], times[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=16)
    parser.add_argument("--stop-time", type=float, default=5.0)
    parser.add_argument("--system", default="sbw_slalom.ssp")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()

    design, settings = prepare(args.system, {"sbw_plant.I1": "±30%"}, samples=args.runs, seed=args.seed,
                               stop_time=args.stop_time)
    print(f"{args.runs} runs of {settings.system.name}, {args.stop_time:g} s simulated each; "
          f"cores {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}")

    system = load_system(settings.system)
    simulate(system, stop_time=0.01)  # warm-up: FMUs extracted, modules imported
    # paired, alternating measurements (the machine's load drifts): a plain simulate() + metrics
    # against the sweep's worker function doing the same run
    direct_times, worker_times = [], []
    for run in design.runs[: max(4, args.runs // 2)]:
        t0 = time.perf_counter()
        res = simulate(system, stop_time=args.stop_time, set_values=run.parameters)
        system_metrics(system, res)
        direct_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        execute_run(settings, run.index, run.parameters)
        worker_times.append(time.perf_counter() - t0)
    direct_run = sum(direct_times) / len(direct_times)
    machinery = (sum(worker_times) - sum(direct_times)) / len(direct_times)
    print(f"direct simulate+metrics : {direct_run:.3f} s per run; the sweep's worker function "
          f"adds {1e3 * machinery:+.1f} ms per run (paired, {len(direct_times)} pairs)")

    timings = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, kw in (("serial", {"serial": True}), ("1 worker", {"workers": 1}),
                          ("2 workers", {"workers": 2})):
            out = Path(tmp) / f"{label.replace(' ', '_')}.csv"
            summary = run_sweep(design, settings, out, fresh=True, progress=False, **kw)
            assert summary.ok == args.runs, summary.lines()
            phase = summary.wall_time - summary.cluster_time
            lanes = kw.get("workers", 1)
            timings[label] = (summary.wall_time, summary.cluster_time, phase, summary.run_time / lanes)
            busy = summary.run_time / (lanes * phase)  # time the workers spent inside runs
            print(f"{label:<24s}: {summary.wall_time:7.2f} s  (cluster start {summary.cluster_time:5.2f} s, "
                  f"runs {phase:6.2f} s, {phase / args.runs:.3f} s per run, workers busy {100 * busy:.0f} %)")
            print(f"{'':<24s}  load average now {os.getloadavg()[0]:.2f}")

    ref1, ref2 = _reference_speedup(16, 3_000_000)
    print(f"reference CPU task      : 1 worker {ref1:.2f} s, 2 workers {ref2:.2f} s: {ref1 / ref2:.2f}x "
          f"(what the free cores allow now; load average {os.getloadavg()[0]:.2f})")
    one, two = timings["1 worker"], timings["2 workers"]
    print(f"speed-up 2 workers vs 1 : {one[2] / two[2]:.2f}x run phase (goal >= 1.7x), "
          f"{one[0] / two[0]:.2f}x including cluster start")
    serial_overhead = (timings["serial"][2] - timings["serial"][3]) / args.runs
    dask_overhead = (one[2] - one[3]) / args.runs
    print(f"per-run overhead        : {1e3 * serial_overhead:6.1f} ms outside the runs in a serial sweep "
          f"(results file, progress), {1e3 * dask_overhead:6.1f} ms with a 1-worker LocalCluster "
          f"(scheduling, transfer, the worker's first system load), against {1e3 * direct_run:.0f} ms "
          f"per run; cluster start-up {one[1]:.1f} s once")


if __name__ == "__main__":
    main()
