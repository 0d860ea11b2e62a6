#!/usr/bin/env python3
"""Benchmark of morphorod sweeps on Dask: 2 worker processes against 1 on this machine.

Prints, all measured in this run (the 1-worker run is the baseline of the same run):
  1. a 16-point nonlinear sweep (graviceptive, length x proprioception.sensitivity): wall time
     on 1 and 2 workers, speedup, CPU time per task, and the CPU-bound ideal speedup;
  2. the 24 x 24 stability map (paper_constant, length x growth_rate, the CLI's default): the same;
  3. the scheduler's overhead per task: wall time of 2000 empty tasks, and what the sweep runs
     spend outside the tasks;
  4. the CPU time of one point at a scenario's full resolution, and from it and the overhead
     what 100 workers would do with 10 000 points (docs/sweeps.md);
  5. `uptime` before and after (the machine may be shared: a load above the core count depresses
     the speedup, and the CPU-time figures say what an idle machine would do).
Target (issue 9): speedup >= 1.7 on 2 cores for both. docs/sweeps.md extrapolates to a cluster.

    ./dev py scripts/benchmark_sweep.py            # about 3-5 minutes on an idle 2-core machine
    ./dev py scripts/benchmark_sweep.py --quick    # fewer hours per point, a 12 x 12 map
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from morphorod_core.analysis import sweep as sw  # noqa: E402
from morphorod_core.scenarios import run_scenario, scenario_params  # noqa: E402
from morphorod_core.analysis.sweep import MAP_MIN_CHUNK, map_chunk  # noqa: E402


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "load average: %.2f, %.2f, %.2f" % os.getloadavg()


def _warm(client) -> None:
    """Import morphorod and run a tiny simulation and spectrum on every worker (numba caches,
    lru caches, imports), so that the timed runs measure steady work."""
    client.run(_warm_worker)


def _warm_worker() -> None:
    from morphorod_core.analysis import stability
    from morphorod_core.scenarios import run_scenario

    run_scenario("graviceptive", hours=1.0, n_elements=8)
    stability.growth_rate(scenario_params("paper_constant"))


def _noop(x):
    return x


def overhead_per_task(client, n: int = 2000) -> float:
    """Wall seconds per empty task, submitted and gathered like the sweep's tasks."""
    from distributed import wait

    futures = client.map(_noop, range(10), pure=False)  # warm the path
    wait(futures)
    del futures
    t0 = time.perf_counter()
    futures = client.map(_noop, range(n), pure=False)
    client.gather(futures)
    return (time.perf_counter() - t0) / n


def run_sweep(client, hours: float, n_elements: int):
    grid = {"length": [0.062, 0.065, 0.068, 0.071],
            "proprioception.sensitivity": [0.0, 0.25, 0.5, 0.75]}
    t0 = time.perf_counter()
    table = sw.sweep("graviceptive", grid, hours, client=client, n_elements=n_elements)
    wall = time.perf_counter() - t0
    bad = (table["status"] != "ok").sum()
    if bad:
        print(f"  warning: {bad} points not ok: {table['error'][table['status'] != 'ok'].tolist()}")
    return wall, table["cpu_s"].to_numpy(), table["wall_s"].to_numpy()


def run_map(client, n: int):
    p = scenario_params("paper_constant")
    xs, ys = np.linspace(0.02, 0.078, n), np.linspace(2e-6, 2e-4, n)
    cpu: list = []
    t0 = time.perf_counter()
    sw.stability_map(p, "length", xs, "growth_rate", ys, client=client, cpu_seconds=cpu)
    return time.perf_counter() - t0, np.array(cpu)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short points and a 12 x 12 map")
    ap.add_argument("--repeat", type=int, default=2, help="alternate 1 and 2 workers this many "
                    "times and keep each one's fastest run (default 2: load spikes on a shared "
                    "machine hit one run, rarely both)")
    args = ap.parse_args(argv)
    hours, n_el, n_map = (6.0, 16, 12) if args.quick else (24.0, 48, 24)
    print(f"before: {_uptime()}  ({os.cpu_count()} cores)")
    results: dict = {}
    overhead: dict = {}
    for _ in range(max(1, args.repeat)):
        for workers in (1, 2):
            with sw.engine(workers=workers) as client:
                _warm(client)
                run = {"sweep": run_sweep(client, hours, n_el), "map": run_map(client, n_map)}
                o = overhead_per_task(client)
            for kind, r in run.items():
                if (kind, workers) not in results or r[0] < results[(kind, workers)][0]:
                    results[(kind, workers)] = r
            overhead[workers] = min(o, overhead.get(workers, math.inf))
            print(f"{workers} worker(s): 16-point sweep {run['sweep'][0]:7.2f} s, {n_map}x{n_map} "
                  f"map {run['map'][0]:7.2f} s, empty task {o * 1e3:.2f} ms   [{_uptime()}]")
    print("(the fastest run of each kind below)")

    print()
    print(f"16-point sweep (graviceptive, {hours:g} h, {n_el} elements per point):")
    _report(results[("sweep", 1)][:2], results[("sweep", 2)][:2], 16, overhead[2])
    s1 = results[("sweep", 1)]
    outside = (s1[0] - s1[2].sum()) / 16
    print(f"  1 worker: wall outside the tasks {outside * 1e3:.1f} ms per point "
          "(submission, scheduling, result transfer, table)")
    print(f"{n_map}x{n_map} stability map (paper_constant, length x growth_rate):")
    n_points = n_map * n_map
    print(f"  ({n_points} points in tasks of {map_chunk(n_points, 1)} points on 1 worker, "
          f"{map_chunk(n_points, 2)} on 2)")
    _report(results[("map", 1)], results[("map", 2)], n_points, overhead[2],
            tasks=(math.ceil(n_points / map_chunk(n_points, 1)),
                   math.ceil(n_points / map_chunk(n_points, 2))))
    print(f"scheduler overhead per task (2000 empty tasks): {overhead[1] * 1e3:.2f} ms with 1 "
          f"worker, {overhead[2] * 1e3:.2f} ms with 2")
    # one point at a scenario's own resolution, and what a cluster would do with 10000 of them
    cpu0 = time.process_time()
    run_scenario("graviceptive")
    t_point = time.process_time() - cpu0
    o = overhead[2]
    map_task = MAP_MIN_CHUNK * float(np.mean(results[("map", 2)][1]))
    print(f"one point at full resolution (graviceptive, 48 h, 96 elements): {t_point:.2f} s CPU")
    print(f"extrapolation, 10000 such points on 100 single-threaded workers: "
          f"{10000 * t_point / 100:.0f} s of work per worker, {10000 * o:.0f} s of scheduler "
          f"time in total (overlapped); wall ≈ {10000 * max(t_point / 100, o) + t_point:.0f} s; "
          f"the scheduler saturates at W ≈ t/o = {t_point / o:.0f} workers")
    print(f"  stability map: a chunk of {MAP_MIN_CHUNK} points is {map_task * 1e3:.0f} ms of CPU: "
          f"the scheduler saturates at W ≈ {map_task / o:.0f} workers")
    print(f"after: {_uptime()}")
    return 0


def _makespan(cpu: np.ndarray, workers: int) -> float:
    """Finish time of tasks of these CPU times, in submission order, each to the first free
    worker (what the scheduler does on idle cores)."""
    free = np.zeros(workers)
    for c in cpu:
        free[np.argmin(free)] += c
    return float(free.max())


def _report(one, two, n_tasks: int, overhead: float, tasks: tuple | None = None) -> None:
    """Wall times, speedup, CPU per task (per point) and the idle-core projection; ``tasks`` the
    number of Dask tasks on 1 and 2 workers when points are chunked."""
    (w1, cpu1), (w2, cpu2) = one, two
    print(f"  wall: 1 worker {w1:.2f} s, 2 workers {w2:.2f} s; speedup {w1 / w2:.2f}x "
          "(target >= 1.7x)")
    print(f"  CPU per task {cpu1.mean() * 1e3:.1f} ms (1 worker), {cpu2.mean() * 1e3:.1f} ms "
          f"(2 workers); CPU busy per wall second {cpu1.sum() / w1:.2f} of 1, "
          f"{cpu2.sum() / w2:.2f} of 2")
    cpu = 0.5 * (cpu1 + cpu2) if len(cpu1) == len(cpu2) else cpu1
    t1, t2 = tasks or (n_tasks, n_tasks)
    if tasks:  # replay whole chunks, not points
        cpu2 = np.array([c.sum() for c in np.array_split(cpu, t2)])
    else:
        cpu2 = cpu
    ideal1 = cpu.sum() + t1 * overhead
    ideal2 = _makespan(cpu2, 2) + t2 * overhead / 2
    print(f"  on idle cores (measured CPU per task + scheduler overhead): 1 worker {ideal1:.2f} s, "
          f"2 workers {ideal2:.2f} s, speedup {ideal1 / ideal2:.2f}x")


if __name__ == "__main__":
    sys.exit(main())
