#!/usr/bin/env python3
"""Benchmark of `morphorod fit`: a 3-parameter fit of a 24-hour track on the local Dask cluster.

The track is the model's own (paper_constant: the paper's reduced shoot, Table 1, its small
perturbation loads), sampled every 5 min with 0.2 mm of noise (seed 0); β, η and ℓ are hidden
and fitted (a 16-point Sobol design, then one least-squares polish). Prints, measured in this
run: the wall time of the fit, the simulations it took (global design and local polish), the
CPU seconds of one simulation and the ideal wall time on the workers (simulations x CPU / workers),
the recovered parameters against the truth, and `uptime` before and after (the machine may be
shared: a load above the core count lengthens the wall time, the CPU figures say what an idle
machine would do). Target (issue 19): under 2 minutes on 2 cores.

    ./dev py scripts/benchmark_fit.py              # about 1-2 minutes on an idle 2-core machine
    ./dev py scripts/benchmark_fit.py --compare    # and without the speculative Jacobian
    ./dev py scripts/benchmark_fit.py --workers 4 --hours 12
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from morphorod_core.analysis import fit as F  # noqa: E402
from morphorod_core.analysis import sweep as sw  # noqa: E402
from morphorod_core.parameters import HOUR, MINUTE  # noqa: E402
from morphorod_core.scenarios import scenario_params, simulate  # noqa: E402

TRUTH = {"gravitropism.sensitivity": 0.8, "proprioception.sensitivity": 20.0, "length": 0.068}
FREE = {"gravitropism.sensitivity": (0.5, 1.2), "proprioception.sensitivity": (10.0, 40.0),
        "length": (0.066, 0.070)}
FIXED = {"time_step": 180.0}
N_ELEMENTS = 8


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "load average: %.2f, %.2f, %.2f" % os.getloadavg()


def _warm_worker() -> None:
    from morphorod_core.scenarios import run_scenario

    run_scenario("paper_constant", hours=1.0, n_elements=N_ELEMENTS)


def _report(result, wall: float, workers: int, cpu_sim: float, speculative: bool) -> None:
    glob = sum(1 for r in result.points if r["stage"] == "global" and r["computed"])
    print(f"fit ({'speculative' if speculative else 'plain'} Jacobian): {wall:.1f} s wall on "
          f"{workers} workers, {result.n_simulations} simulations ({glob} global design, "
          f"{result.n_simulations - glob} local polish); ideal "
          f"{result.n_simulations * cpu_sim / workers:.1f} s (simulations x CPU s / workers); "
          "target < 120 s")
    for line in result.summary():
        print("  " + line)
    for name, value in TRUTH.items():
        best, s = result.best[name], result.uncertainty[name]
        dev = (best - value) / s if s else float("nan")
        print(f"  truth {name} = {value:g}: error {100 * (best - value) / value:+.2f} % "
              f"({dev:+.2f} sigma)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=24.0, help="track length (default 24 h)")
    ap.add_argument("--workers", type=int, default=2, help="local workers (default 2)")
    ap.add_argument("--global", dest="n_global", type=int, default=16)
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--compare", action="store_true", help="also fit without the speculative "
                    "Jacobian (each trial point alone, then its Jacobian points), same cluster")
    args = ap.parse_args()

    print(f"before: {_uptime()}")
    params = scenario_params("paper_constant", **FIXED, **TRUTH)
    _warm_worker()  # this process too: the CPU time below is one steady simulation
    cpu = time.process_time()
    rec = simulate(params, args.hours * HOUR, N_ELEMENTS, FIXED["time_step"], args.hours * HOUR)
    cpu_sim = time.process_time() - cpu
    rec.scenario = "paper_constant"
    track = F.track_from_record(rec, 5 * MINUTE, noise=2e-4, seed=0)
    print(f"track: paper_constant, {args.hours:g} h, {track.t.size} samples every 5 min, "
          f"0.2 mm noise; one simulation {cpu_sim:.2f} CPU s ({N_ELEMENTS} elements, "
          f"time step {FIXED['time_step']:g} s)")
    with sw.engine(workers=args.workers) as client:
        client.run(_warm_worker)  # imports and numba caches, outside the timed fit
        for speculative in (True, False) if args.compare else (True,):
            start = time.perf_counter()
            result = F.fit(track, "paper_constant", FREE, fixed=FIXED, n_elements=N_ELEMENTS,
                           n_global=args.n_global, n_starts=args.starts, client=client,
                           speculative=speculative)
            _report(result, time.perf_counter() - start, args.workers, cpu_sim, speculative)
    print(f"after: {_uptime()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
