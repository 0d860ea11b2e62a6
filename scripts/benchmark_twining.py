#!/usr/bin/env python3
"""The ``twining`` scenario (docs/model.md §13) with touch on, and the same shoot with touch off.

Prints every plant hour the winding angle of the tip about the pole axis (along the stem,
``analysis/twining.winding_angle``), the tip height and the contact count of each run, then per
run: the winding at the end and its largest value, the hours it passed 360°, the smallest gap
of every step in units of the radius (the guarantee of §12: ≥ −1 %), steps and wall time.

    ./dev py scripts/benchmark_twining.py                 # 10 h, touch on and off (~1 min)
    ./dev py scripts/benchmark_twining.py --hours 16 --only on -p touch.sensitivity=3
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from morphorod_core import Shoot  # noqa: E402
from morphorod_core.analysis.twining import winding_angle  # noqa: E402
from morphorod_core.errors import MorphorodError  # noqa: E402
from morphorod_core.parameters import HOUR  # noqa: E402
from morphorod_core.scenarios import scenario  # noqa: E402


def run(label: str, params, n_elements: int, hours: float) -> dict:
    pole = params["contact.capsules"][:7]
    shoot = Shoot(params, n_elements)
    r = params["radius"]
    wind, min_gap, first_turn, stopped = [], math.inf, None, None
    wall = time.perf_counter()
    while shoot.t < hours * HOUR - 1e-6:
        try:
            shoot.step(min(params["time_step"], hours * HOUR - shoot.t))
        except MorphorodError as exc:
            stopped = f"stopped at {shoot.t / HOUR:.2f} h: {exc}"
            break
        w = math.degrees(float(winding_angle(shoot.positions, pole)[0]))
        wind.append(w)
        min_gap = min(min_gap, shoot.last_solve.min_gap)
        if first_turn is None and abs(w) >= 360.0:
            first_turn = shoot.t / HOUR
        if shoot.steps % round(HOUR / params["time_step"]) == 0:
            print(f"  {label:>3} t = {shoot.t / HOUR:5.1f} h  winding {w:7.1f}°  tip z "
                  f"{shoot.tip[2] * 100:5.2f} cm  contacts {shoot.last_solve.contacts:3d}  "
                  f"length {shoot.length * 100:.2f} cm", flush=True)
    return dict(label=label, end=wind[-1] if wind else 0.0,
                peak=max(wind, key=abs) if wind else 0.0, first_turn=first_turn,
                min_gap_r=min_gap / r, steps=shoot.steps, wall=time.perf_counter() - wall,
                t=shoot.t / HOUR, stopped=stopped)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=None)
    ap.add_argument("--n", type=int, default=None, help="elements (default the scenario's)")
    ap.add_argument("--only", choices=("on", "off"), default=None)
    ap.add_argument("-p", action="append", default=[], metavar="NAME=VALUE",
                    help="a parameter override (numbers only)")
    args = ap.parse_args()
    sc = scenario("twining")
    hours = sc.hours if args.hours is None else args.hours
    n = sc.n_elements if args.n is None else args.n
    extra = {k: float(v) for k, v in (item.split("=", 1) for item in args.p)}
    rows = []
    for label, touch in (("on", None), ("off", 0.0)):
        if args.only not in (None, label):
            continue
        over = dict(extra) if touch is None else {**extra, "touch.sensitivity": touch}
        rows.append(run(label, sc.params(**over), n, hours))
    for row in rows:
        turn = "never" if row["first_turn"] is None else f"at {row['first_turn']:.2f} h"
        print(f"touch {row['label']}: {row['t']:.2f} h, winding at the end {row['end']:.0f}° "
              f"(largest {row['peak']:.0f}°), |winding| ≥ 360° {turn}; smallest gap "
              f"{row['min_gap_r']:.4f} r; {row['steps']} steps in {row['wall']:.1f} s"
              + (f"; {row['stopped']}" if row["stopped"] else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
