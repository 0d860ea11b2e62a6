#!/usr/bin/env python3
"""The 30-day ``upright`` run (secondary growth on, docs/model.md §11) against ``paper_growing``.

Prints, per plant day, the tip height and the element count of each run (``upright`` and, as the
baseline measured in the same run, the same shoot without thickening), then the element count
and ms/step over the day's first hour at day 1 and at the last day, and their ratio (issue 18:
within 2× for the shoot that stays up).

    ./dev py scripts/benchmark_upright.py              # 30 days, both runs (a few minutes each)
    ./dev py scripts/benchmark_upright.py --days 10 --only upright
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from morphorod_core import Shoot  # noqa: E402
from morphorod_core.errors import MorphorodError  # noqa: E402
from morphorod_core.parameters import DAY, HOUR  # noqa: E402
from morphorod_core.scenarios import scenario  # noqa: E402


def timed_hour(shoot: Shoot) -> tuple[int, float]:
    """Element count at the end of one plant hour, ms per step over it."""
    steps = shoot.steps
    start = time.perf_counter()
    shoot.advance(HOUR)
    return shoot.n_elements, 1e3 * (time.perf_counter() - start) / max(shoot.steps - steps, 1)


def run(name: str, params, n_elements: int, days: int) -> dict:
    shoot = Shoot(params, n_elements)
    heights, counts, cost = [float(shoot.tip[2])], [shoot.n_elements], {}
    wall = time.perf_counter()
    stopped = None
    try:
        for day in range(1, days + 1):
            if day in (1, days):
                shoot.advance(DAY - HOUR)
                cost[day] = timed_hour(shoot)
            else:
                shoot.advance(DAY)
            heights.append(float(shoot.tip[2]))
            counts.append(shoot.n_elements)
            print(f"  {name} day {day}: z = {heights[-1]:.4f} m, {counts[-1]} elements, "
                  f"{time.perf_counter() - wall:.0f} s", file=sys.stderr, flush=True)
    except MorphorodError as exc:  # keep what was computed
        stopped = f"stopped at day {shoot.t / DAY:.2f}: {exc}"
    return dict(name=name, heights=heights, counts=counts, cost=cost, stopped=stopped,
                wall=time.perf_counter() - wall, length=shoot.length)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=int, default=30)
    ap.add_argument("--only", choices=("upright", "paper_growing"))
    args = ap.parse_args()
    sc = scenario("upright")
    cases = {"upright": sc.params(),
             "paper_growing": sc.params(**{"thickening.final_radius": 0.0})}
    names = [args.only] if args.only else list(cases)
    print(f"upright: thickening.final_radius = {cases['upright']['thickening.final_radius']:g} m, "
          f"thickening.time = {cases['upright']['thickening.time'] / DAY:g} d; "
          f"{args.days} days, {sc.n_elements} initial elements; load average "
          f"{os.getloadavg()[0]:.2f}")
    results = [run(n, cases[n], sc.n_elements, args.days) for n in names]
    print("day  " + "  ".join(f"{r['name']:>14} z (m)  N" for r in results))
    for d in range(args.days + 1):
        row = []
        for r in results:
            if d < len(r["heights"]):
                row.append(f"{r['heights'][d]:>20.4f} {r['counts'][d]:>4d}")
            else:
                row.append(f"{'-':>20} {'-':>4}")
        print(f"{d:>3}  " + "  ".join(row))
    for r in results:
        print(f"{r['name']}: final length {r['length']:.3f} m, wall {r['wall']:.1f} s"
              + (f"; {r['stopped']}" if r["stopped"] else ""))
        if 1 in r["cost"] and args.days in r["cost"]:
            (n1, ms1), (n30, ms30) = r["cost"][1], r["cost"][args.days]
            print(f"  day 1: {n1} elements, {ms1:.2f} ms/step; day {args.days}: {n30} elements, "
                  f"{ms30:.2f} ms/step; ratios {n30 / n1:.2f} (elements), {ms30 / ms1:.2f} "
                  "(ms/step)")


if __name__ == "__main__":
    main()
