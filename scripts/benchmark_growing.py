#!/usr/bin/env python3
"""Benchmark of the graded mesh (issue 8 B): a growing shoot of any length at bounded cost.

Runs ``paper_growing`` at the default settings for ``--days`` plant days and prints, per plant
day: element count (end of day, and min–max over the day's hourly samples), growing elements,
CPU ms per step (mean over the day: process time, which the other loads of a busy machine
disturb far less than wall time; wall ms shown too), Newton iterations per step and RSS. Then runs the fully refined
mesh (``mesh.grading = 1``) over the first ``--compare-days`` days in the same process and
prints the tip distance between the two runs (hourly, relative to the shoot's length) and the
shape at the end of that window (largest distance between the centrelines at equal arc length).
The resolution of the graded mesh at the last day is checked by halving every mature element
three times (Shoot.subdivided) and comparing the energy minima. The targets and whether each
holds are printed last, with the cost per step and element and the RSS growth once glibc's
malloc_trim(0) has returned the heap's free pages; all figures come from this invocation.

    ./dev py scripts/benchmark_growing.py                 # 30 days (several minutes)
    ./dev py scripts/benchmark_growing.py --days 4 --compare-days 1
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from morphorod_core import MorphorodError, Shoot, ShootParams  # noqa: E402
from morphorod_core.parameters import DAY, HOUR  # noqa: E402


def rss_mb() -> float:
    """Resident set size of this process (MB), from /proc (0 where unavailable)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def trimmed_rss_mb() -> float:
    """RSS after glibc's malloc_trim(0) returns the allocator's free pages to the system (the
    process's live memory without the heap's retained high-water mark); RSS where unavailable."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
    return rss_mb()


def run(params: ShootParams, days: float, n_elements: int, compare_days: float, log=True,
        save_dir: str | None = None):
    """Advance hour by hour; per-day rows, hourly tips over the comparison window, final shape.
    A failed step ends the run (reported); ``save_dir`` gets a state file every plant day."""
    shoot = Shoot(params, n_elements=n_elements)
    rows, tips, shape = [], [], None
    hours_total = int(round(days * 24))
    day_counts, day_wall, day_cpu, day_steps, day_iters = [], 0.0, 0.0, 0, 0
    for hour in range(1, hours_total + 1):
        t0, c0 = time.perf_counter(), time.process_time()
        end = hour * HOUR
        try:
            while shoot.t < end - 1e-6:
                day_iters += shoot.step(min(params["time_step"], end - shoot.t)).iterations
                day_steps += 1
        except MorphorodError as exc:
            print(f"  run stopped at {shoot.t / DAY:.3f} days: {exc}", flush=True)
            if save_dir:
                shoot.save(os.path.join(save_dir, "failed.npz"))
            break
        day_wall += time.perf_counter() - t0
        day_cpu += time.process_time() - c0
        day_counts.append(shoot.n_elements)
        if hour <= compare_days * 24 + 1e-9:
            tips.append((shoot.t, shoot.length, shoot.tip))
            if abs(hour - compare_days * 24) < 1e-9:
                shape = (shoot.arclength, shoot.positions)
        if hour % 24 == 0 or hour == hours_total:
            row = dict(day=shoot.t / DAY, n=shoot.n_elements, n_min=min(day_counts),
                       n_max=max(day_counts), n_mean=float(np.mean(day_counts)), growing=shoot.n_elements - shoot.first_growing_element,
                       ms=1e3 * day_cpu / max(day_steps, 1),
                       wall=1e3 * day_wall / max(day_steps, 1), iters=day_iters / max(day_steps, 1),
                       rss=rss_mb(), length=shoot.length)
            # (trimmed at day 1 and at the end only, after the raw figure: an intervention)
            ends = abs(row["day"] - 1.0) < 1e-9 or hour == hours_total
            row["rss_trimmed"] = trimmed_rss_mb() if ends else row["rss"]
            rows.append(row)
            if log:
                print(f"  day {row['day']:5.1f}  N {row['n']:5d} (mean {row['n_mean']:5.1f}, "
                      f"{row['n_min']}-{row['n_max']})"
                      f"  growing {row['growing']:4d}  {row['ms']:6.2f} CPU ms/step ({row['wall']:6.2f} wall)"
                      f"  {row['iters']:4.2f} it/step  RSS {row['rss']:6.1f} MB"
                      f"  length {row['length']:.3f} m", flush=True)
            day_counts, day_wall, day_cpu, day_steps, day_iters = [], 0.0, 0.0, 0, 0
            if save_dir:
                shoot.save(os.path.join(save_dir, f"day{round(shoot.t / DAY):02d}.npz"))
    return rows, tips, shape, shoot


def resolution(shoot, levels: int = 3) -> str:
    """How well the graded mesh resolves the final state: the energy minima on this mesh and
    on the mesh with every mature element halved ``levels`` times (Shoot.subdivided)."""
    t0 = time.process_time()
    coarse, fine = shoot.subdivided(0), shoot.subdivided(levels)
    max_len = shoot.params["max_element_length"]
    refined = int(np.sum(np.ceil(np.diff(shoot.arclength) / max_len - 1e-9)))
    d_tip = float(np.linalg.norm(coarse.tip - fine.tip))
    d_shape = shape_distance((fine.arclength, fine.positions), (coarse.arclength, coarse.positions))
    return (f"resolution at day {shoot.t / DAY:g}: {shoot.n_elements} elements (fully refined: "
            f"about {refined}); halving the mature elements {levels} times ({fine.n_elements} "
            f"elements) moves the energy minimum's tip by {1e3 * d_tip:.2f} mm = "
            f"{100 * d_tip / shoot.length:.3f} % of the length, the centreline by at most "
            f"{1e3 * d_shape:.2f} mm ({time.process_time() - t0:.1f} s CPU)")


def shape_distance(a, b) -> float:
    """Largest distance between centreline a and centreline b interpolated at a's arc lengths."""
    (sa, pa), (sb, pb) = a, b
    pb_at = np.stack([np.interp(sa, sb, pb[:, i]) for i in range(3)], axis=1)
    return float(np.max(np.linalg.norm(pa - pb_at, axis=1)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=float, default=30.0, help="plant days of the graded run")
    ap.add_argument("--compare-days", type=float, default=3.0,
                    help="plant days compared against the fully refined run (0: skip)")
    ap.add_argument("--n-elements", type=int, default=128, help="initial elements")
    ap.add_argument("--save", metavar="DIR", help="write the graded run's state every plant day")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="parameter overrides for both runs (numbers)")
    args = ap.parse_args(argv)
    changes = {}
    for item in args.set:
        name, value = item.split("=", 1)
        changes[name] = float(value)
    params = ShootParams.paper_growing(**changes)
    print(f"graded mesh: mesh.grading {params['mesh.grading']:g}, mesh.max_length "
          f"{params['mesh.max_length']:g} m, mesh.fine_length {params['mesh.fine_length']:g} m, "
          f"max_element_length {params['max_element_length']:g} m, dt {params['time_step']:g} s")
    rows, tips_g, shape_g, final = run(params, args.days, args.n_elements, args.compare_days,
                                       save_dir=args.save)
    try:
        print("\n" + resolution(final))
    except MorphorodError as exc:
        print(f"\nresolution check failed: {exc}")
    ok = abs(rows[-1]["day"] - args.days) < 1e-6 if rows else False
    if not ok:
        print(f"\nthe graded run did not reach {args.days:g} days")
    day1 = next((r for r in rows if abs(r["day"] - 1.0) < 1e-9), rows[0])
    last = rows[-1]
    print(f"\nday {last['day']:g} vs day {day1['day']:g}: elements (hourly mean over the day) "
          f"{last['n_mean']:.1f} / {day1['n_mean']:.1f} = {last['n_mean'] / day1['n_mean']:.2f}, "
          f"at the end of the day {last['n']} / {day1['n']} (target <= 2); CPU ms/step {last['ms']:.2f} / {day1['ms']:.2f} "
          f"= {last['ms'] / day1['ms']:.2f} (target <= 2); RSS growth "
          f"{last['rss'] - day1['rss']:+.1f} MB (target <= 30)")
    print(f"per element: CPU µs per step and element {1e3 * last['ms'] / last['n_mean']:.1f} / "
          f"{1e3 * day1['ms'] / day1['n_mean']:.1f} = "
          f"{(last['ms'] / last['n_mean']) / (day1['ms'] / day1['n_mean']):.2f}; RSS growth after "
          f"malloc_trim(0) {last['rss_trimmed'] - day1['rss_trimmed']:+.1f} MB (the difference "
          "is free heap pages the allocator had kept)")
    ok &= last["n_mean"] <= 2 * day1["n_mean"] and last["ms"] <= 2 * day1["ms"] \
        and last["rss"] - day1["rss"] <= 30.0
    if args.compare_days > 0:
        print(f"\nfully refined mesh (mesh.grading 1), first {args.compare_days:g} days:")
        refined = params.replace(**{"mesh.grading": 1.0})
        _, tips_r, shape_r, _ = run(refined, args.compare_days, args.n_elements,
                                    args.compare_days)
        err = [float(np.linalg.norm(tg - tr)) / lg
               for (_, lg, tg), (_, _, tr) in zip(tips_g, tips_r)]
        worst = int(np.argmax(err))
        length = tips_g[-1][1]
        d_shape = shape_distance(shape_g, shape_r)
        print(f"tip: largest distance {100 * err[worst]:.3f} % of the length (at "
              f"{tips_g[worst][0] / HOUR:.0f} h; target <= 1 %); shape at {args.compare_days:g} "
              f"days: largest centreline distance {1e3 * d_shape:.3f} mm = "
              f"{100 * d_shape / length:.3f} % of the length {length:.3f} m")
        ok &= err[worst] <= 0.01
    print("\nall targets hold" if ok else "\nsome target does not hold")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
