"""Soak run: a long growing shoot, one line per plant day (issue 7).

Prints per plant day: resident memory (RSS), the mean and the longest step wall time, the
element count, the largest one-step tip jump (``SolveInfo.tip_displacement``) and the number of
snap-throughs. Library run by default; ``--node`` also starts the ROS node at a high time scale
and samples its RSS (the node's own per-day figures are on its diagnostics).

    ./dev py scripts/soak.py --days 30
    ./dev py scripts/soak.py --days 3 --preset paper_growing --light 1,0,0
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time

from morphorod_core import MorphorodError, Shoot, ShootParams

DAY = 86400.0


def rss_mb(pid: int | None = None) -> float:
    """Current resident set size in MB (from /proc; ru_maxrss peak as a fallback)."""
    try:
        with open(f"/proc/{pid or 'self'}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=float, default=30.0, help="plant days to run (default 30)")
    ap.add_argument("--preset", default="paper_growing", choices=("paper_growing",
                                                                  "paper_constant"))
    ap.add_argument("--elements", type=int, default=128)
    ap.add_argument("--light", default=None, help="x,y,z toward a far light (default darkness)")
    ap.add_argument("--node", action="store_true",
                    help="also run the ROS node at --time-scale and sample its RSS")
    ap.add_argument("--time-scale", type=float, default=3600.0)
    args = ap.parse_args(argv)

    shoot = Shoot(getattr(ShootParams, args.preset)(), n_elements=args.elements)
    if args.light:
        shoot.set_light(tuple(float(c) for c in args.light.split(",")))
    node = None
    if args.node:
        node = subprocess.Popen(
            [sys.executable, "-m", "morphorod_ros.shoot_node", "--ros-args", "-p",
             f"time_scale:={args.time_scale}"], env=dict(os.environ),
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    print("day  rss_MB  node_rss_MB  step_ms_mean  step_ms_max  elements  max_tip_jump_m  snaps",
          flush=True)
    try:
        day = 0
        while day < args.days:
            day_end = min((day + 1) * DAY, args.days * DAY)
            walls, jump, snaps = [], 0.0, 0
            while shoot.t < day_end - 1e-6:
                dt = min(shoot.params["time_step"], day_end - shoot.t)
                start = time.perf_counter()
                try:
                    info = shoot.step(dt)
                except MorphorodError as exc:
                    print(f"day {day + 1}: step failed at t = {shoot.t:.0f} s: {exc}", flush=True)
                    return 1
                walls.append(time.perf_counter() - start)
                jump = max(jump, info.tip_displacement)
                snaps += info.snap_through
            day += 1
            node_rss = rss_mb(node.pid) if node is not None and node.poll() is None else float("nan")
            print(f"{day:3d}  {rss_mb():6.1f}  {node_rss:11.1f}  {1e3 * sum(walls) / len(walls):12.2f}"
                  f"  {1e3 * max(walls):11.1f}  {shoot.n_elements:8d}  {jump:14.5f}  {snaps:5d}",
                  flush=True)
    finally:
        if node is not None:
            node.terminate()
            node.wait(timeout=10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
