"""Sweep throughput: the per-sample overhead of the sweep machinery, 2 dask workers against 1, the MRAC study.

    python benchmarks/sweep_speedup.py [--runs 8] [--stop-time 10] [--system sbw_slalom.ssp] [--study]

The design is the MRAC robustness study's (``python -m cosim.sweep.studies mrac``:
the 8 plant parameters of ``sbw_slalom`` uniform within ±30 %, seed 1), its first
``--runs`` samples, each ``--stop-time`` s long (default: the study's 10 s).  Measures:

* paired, alternating runs of the same samples (the machine's load drifts): a plain
  ``simulate()`` + metrics on new units per run (no sweep code), and the sweep's worker
  function on the units it keeps (:mod:`cosim.units.unit_pool`);
* serial sweeps (``run_sweep(serial=True)``: design, worker function, CSV rows, progress),
  with the units kept and reset between samples and with new units per sample, on the direct
  (``--unit-loader auto``) and on the binary path: where a
  sample's wall time goes (the simulation's step loop, the units' setup and initialization,
  the rest of ``simulate()``: units made or reset, master built; the metrics; outside the
  worker function: results file, progress);
* LocalCluster with 1 and with 2 worker processes (cluster start-up reported apart), and
  60 samples of 0.05 s on one worker: the engine's own cost per sample (scheduling, transfer,
  results file), its fixed costs spread over many samples.

**Per-sample overhead of the sweep machinery** = a sample's share of the sweep's run phase
(workers x run-phase wall time / samples) minus the simulation's own step loop: everything
a sample costs besides simulating (goal < 20 ms).  Shown with and without the metrics (the
system's end-of-run figures, which a study asks for).

Speed-up = run phase with 1 worker / run phase with 2 (start-up excluded; also shown with
it).  The load average is printed, and the speed-up of a pure-Python CPU task on the same
kind of cluster as a reference: on a machine shared with other jobs the speed-up is bounded
by the free cores, not by the sweep; "workers busy" (the runs' own wall time over workers x
run phase) tells the two apart.

``--study`` also runs the whole 200-run study as its command does
(``python -m cosim.sweep.studies mrac --fresh``, 2 workers, in a fresh process) and prints its
wall time next to the projection from the serial per-sample time (goal: at most 4 minutes).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from cosim.simulation import simulate
from cosim.sweep import prepare
from cosim.sweep.execute import close_pools, execute_run, load_system, system_metrics
from cosim.sweep.runner import run_sweep
from cosim.sweep.studies import MRAC_VARY

ROOT = Path(__file__).resolve().parent.parent
STUDY_SAMPLES = 200
STUDY_WORKERS = 2
#: many short samples on one worker: the engine's own per-sample cost, its fixed costs amortized
SHORT_SAMPLES, SHORT_STOP = 60, 0.05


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


def _mean(outcomes: list, key: str) -> float:
    return statistics.fmean(o.split.get(key, 0.0) for o in outcomes)


def _split_line(label: str, summary, lanes: int) -> tuple[float, float, float]:
    """Print where a sample's time went; returns (per-sample share, stepping, overhead) [s]."""
    outcomes = summary.outcomes
    runs = len(outcomes)
    phase = summary.wall_time - summary.cluster_time
    share = lanes * phase / runs  # a sample's share of the run phase
    stepping = _mean(outcomes, "stepping")
    init = _mean(outcomes, "initialization")
    simulate_rest = _mean(outcomes, "simulate") - stepping - init
    metrics = _mean(outcomes, "metrics")
    worker = statistics.fmean(o.wall_time for o in outcomes)
    outside = share - worker
    overhead = share - stepping
    print(f"{label:<26s}: {share:6.3f} s per sample = stepping {stepping:6.3f} s + overhead "
          f"{1e3 * overhead:6.1f} ms (units' setup+init {1e3 * init:5.1f}, units made/reset + master "
          f"{1e3 * simulate_rest:5.1f}, metrics {1e3 * metrics:5.1f}, outside the worker function "
          f"{1e3 * outside:5.1f} ms)")
    return share, stepping, overhead


def _study(out: Path) -> tuple[float, list[str]]:
    """Wall time and output of the 200-run MRAC study, as its command runs it (a fresh process)."""
    command = [sys.executable, "-m", "cosim.sweep.studies", "mrac", "--fresh", "--out", str(out),
               "--samples", str(STUDY_SAMPLES), "--workers", str(STUDY_WORKERS)]
    t0 = time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"the study failed: {proc.stderr.strip()[-400:]}")
    return wall, proc.stdout.strip().splitlines()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--stop-time", type=float, default=10.0)
    parser.add_argument("--system", default="sbw_slalom.ssp")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--study", action="store_true",
                        help=f"also run the {STUDY_SAMPLES}-run MRAC study with {STUDY_WORKERS} workers "
                             "(minutes)")
    args = parser.parse_args()

    vary = MRAC_VARY if args.system == "sbw_slalom.ssp" else {"sbw_plant.I1": "±30%"}
    design, settings = prepare(args.system, vary, samples=args.runs, seed=args.seed, stop_time=args.stop_time)
    print(f"{args.runs} samples of {settings.system.name} ({len(vary)} parameters varied), "
          f"{args.stop_time:g} s simulated each; cores {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.2f}")

    system = load_system(settings.system)
    simulate(system, stop_time=0.01)  # warm-up: FMUs extracted, modules imported
    execute_run(replace(settings, stop_time=0.01), 0, design.runs[0].parameters)
    # paired, alternating measurements: a plain simulate() + metrics on new units, against the sweep's
    # worker function on its kept units doing the same run
    direct_times, worker_times = [], []
    for run in design.runs[: max(2, args.runs // 2)]:
        t0 = time.perf_counter()
        res = simulate(system, stop_time=args.stop_time, set_values=run.parameters)
        system_metrics(system, res)
        direct_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        execute_run(settings, run.index, run.parameters)
        worker_times.append(time.perf_counter() - t0)
    close_pools()
    direct_run = statistics.fmean(direct_times)
    machinery = (sum(worker_times) - sum(direct_times)) / len(direct_times)
    print(f"simulate+metrics, new units  : {direct_run:.3f} s per sample; the sweep's worker function on "
          f"kept units: {1e3 * machinery:+.1f} ms per sample against it (paired, {len(direct_times)} pairs)")

    print("\nwhere a sample's time goes (per-sample overhead = a sample's share of the run phase minus "
          "the simulation's step loop; goal < 20 ms)")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        binary = replace(settings, unit_loader="binary")
        for label, kw, run_settings in (
                ("serial, units kept", {"serial": True}, settings),
                ("serial, new units per run", {"serial": True}, replace(settings, reuse_units=False)),
                ("binary, units kept", {"serial": True}, binary),
                ("binary, new units per run", {"serial": True}, replace(binary, reuse_units=False)),
                ("1 worker, units kept", {"workers": 1}, settings),
                ("2 workers, units kept", {"workers": 2}, settings)):
            out = Path(tmp) / f"{label.replace(' ', '_').replace(',', '')}.csv"
            summary = run_sweep(design, run_settings, out, fresh=True, progress=False, **kw)
            assert summary.ok == args.runs, summary.lines()
            lanes = kw.get("workers", 1)
            results[label] = (summary, lanes, _split_line(label, summary, lanes))
        serial_summary, _, (serial_share, serial_stepping, serial_overhead) = results["serial, units kept"]
        metrics = _mean(serial_summary.outcomes, "metrics")
        _, _, (_, _, new_overhead) = results["serial, new units per run"]
        _, _, (_, _, binary_overhead) = results["binary, units kept"]
        _, _, (_, _, binary_new_overhead) = results["binary, new units per run"]
        _, _, (_, _, dask_overhead) = results["1 worker, units kept"]
        print(f"per-sample overhead of the sweep machinery: {1e3 * serial_overhead:.1f} ms serial "
              f"({1e3 * (serial_overhead - metrics):.1f} ms without the metrics; new units per sample: "
              f"{1e3 * new_overhead:.1f} ms; binary path {1e3 * binary_overhead:.1f} ms, new units "
              f"{1e3 * binary_new_overhead:.1f} ms), {1e3 * dask_overhead:.1f} ms with a 1-worker "
              f"LocalCluster (goal < 20 ms); against {serial_stepping:.3f} s of simulation per sample")

    # the engine's own cost per task: many short samples on one worker (fixed costs amortized)
    short_design, short_settings = prepare(args.system, vary, samples=SHORT_SAMPLES, seed=args.seed,
                                           stop_time=SHORT_STOP)
    with tempfile.TemporaryDirectory() as tmp:
        short = run_sweep(short_design, short_settings, Path(tmp) / "short.csv", fresh=True, progress=False,
                          workers=1)
    short_phase = short.wall_time - short.cluster_time
    per_task = (short_phase - short.run_time) / SHORT_SAMPLES
    short_steps = _mean(short.outcomes, "stepping")
    short_overhead = short_phase / SHORT_SAMPLES - short_steps
    print(f"1 worker, {SHORT_SAMPLES} samples of {SHORT_STOP:g} s: "
          f"{1e3 * short_phase / SHORT_SAMPLES:.1f} ms per sample = stepping {1e3 * short_steps:.1f} ms + "
          f"overhead {1e3 * short_overhead:.1f} ms, of which "
          f"{1e3 * per_task:.1f} ms outside the worker function (dask: scheduling, transfer, results file)")

    print()
    for label in ("1 worker, units kept", "2 workers, units kept"):
        summary, lanes, _ = results[label]
        phase = summary.wall_time - summary.cluster_time
        busy = summary.run_time / (lanes * phase)
        print(f"{label:<26s}: {summary.wall_time:7.2f} s  (cluster start {summary.cluster_time:5.2f} s, "
              f"runs {phase:6.2f} s, {phase / args.runs:.3f} s per sample, workers busy {100 * busy:.0f} %)")
    ref1, ref2 = _reference_speedup(16, 3_000_000)
    print(f"reference CPU task        : 1 worker {ref1:.2f} s, 2 workers {ref2:.2f} s: {ref1 / ref2:.2f}x "
          f"(what the free cores allow now; load average {os.getloadavg()[0]:.2f})")
    one, two = results["1 worker, units kept"][0], results["2 workers, units kept"][0]
    one_phase, two_phase = one.wall_time - one.cluster_time, two.wall_time - two.cluster_time
    print(f"speed-up 2 workers vs 1   : {one_phase / two_phase:.2f}x run phase (goal >= 1.7x), "
          f"{one.wall_time / two.wall_time:.2f}x including cluster start")

    projected = two.cluster_time + STUDY_SAMPLES * serial_share / STUDY_WORKERS
    print(f"\nMRAC study ({STUDY_SAMPLES} samples, {STUDY_WORKERS} workers): serial per-sample time "
          f"{serial_share:.3f} s (stepping {serial_stepping:.3f} s + overhead {1e3 * serial_overhead:.1f} ms)"
          + (f", {args.stop_time:g} s runs" if args.stop_time != 10.0 else "")
          + f"; projected {projected:.0f} s = {projected / 60:.2f} min if each of the 2 workers runs as fast "
            "as the serial sweep did (two free cores; goal <= 4 min)")
    if args.study:
        with tempfile.TemporaryDirectory() as tmp:
            wall, lines = _study(Path(tmp))
        print(f"MRAC study measured       : {wall:.1f} s = {wall / 60:.2f} min wall time of "
              f"'python -m cosim.sweep.studies mrac' ({STUDY_WORKERS} workers, load average now "
              f"{os.getloadavg()[0]:.2f}; goal <= 4 min)")
        for line in lines[:3]:
            print(f"  {line}")


if __name__ == "__main__":
    main()
