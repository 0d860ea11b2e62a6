#!/usr/bin/env python3
"""Per-day cost and memory of the ``ground`` scenario (docs/model.md §12): contact on, touching.

Runs the ``ground`` scenario (the 30-day ``paper_growing`` shoot with the ground and
self-contact on) step by step and prints, per plant day: elements, ms/step, Newton iterations
per step, contact pairs (at the day's end and the most in any step), the smallest gap of the
day (m and in % of the radius; over the whole run it must stay >= -1 % r), the tip height and
the process RSS. As the baseline measured in the same process, the same shoot with contact off
is run first for days 1 to ``--compare-days`` (before it touches), so the cost of contact that
is on but not touching shows as a ratio.

States are saved to ``--out`` (default /tmp/morphorod_ground): ``day_XX.npz`` (Shoot.save) at
every day and ``series.npz`` (time, tip, min gap and contacts of every step);
scripts/benchmark_contact.py takes its touching states from there, and ``--figures DIR``
draws the scenario's figures (morphorod simulate's machinery) from the run.

    ./dev py scripts/benchmark_ground.py                    # 30 days (tens of minutes)
    ./dev py scripts/benchmark_ground.py --days 8 --figures /tmp/ground_figs
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..")))

from morphorod_core import Shoot, kernels  # noqa: E402
from morphorod_core.errors import MorphorodError  # noqa: E402
from morphorod_core.parameters import DAY, HOUR  # noqa: E402
from morphorod_core.scenarios import Record, scenario  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from benchmark_memory import rss_mb  # noqa: E402  (resident set size of this process, MB)


def run_day(shoot: Shoot, series: dict | None, steps: int | None = None) -> dict:
    """One plant day (or ``steps`` steps) step by step: the day's row of the table
    (``stopped``: the error that ended it early, the row then covers the steps before it)."""
    steps = round(DAY / shoot.params["time_step"]) if steps is None else steps
    iters, wall, contacts_max, gap_min, done, stopped = 0, 0.0, 0, np.inf, 0, None
    for _ in range(steps):
        start = time.perf_counter()
        try:
            info = shoot.step()
        except MorphorodError as exc:
            stopped = exc
            break
        done += 1
        wall += time.perf_counter() - start
        iters += info.iterations
        contacts_max = max(contacts_max, info.contacts)
        gap_min = min(gap_min, info.min_gap)
        if series is not None:
            series["t"].append(shoot.t)
            series["tip"].append(shoot.tip)
            series["min_gap"].append(info.min_gap)
            series["contacts"].append(info.contacts)
            series["length"].append(shoot.length)
    done = max(done, 1)
    return dict(elements=shoot.n_elements, ms=1e3 * wall / done, iters=iters / done,
                contacts=shoot.last_solve.contacts, contacts_max=contacts_max, gap=gap_min,
                z=float(shoot.tip[2]), rss=rss_mb(), steps=done, stopped=stopped)


def start(params, n_elements: int, series: bool) -> dict:
    shoot = Shoot(params, n_elements)
    return dict(shoot=shoot, rows=[], stopped=None, wall=0.0,
                series={"t": [0.0], "tip": [shoot.tip], "min_gap": [np.inf], "contacts": [0],
                        "length": [shoot.length]} if series else None,
                shapes={0: (shoot.t, shoot.positions, shoot.quaternions)})


def merged(parts: list) -> dict:
    """The day's row from the rows of its parts (in order)."""
    steps = sum(r["steps"] for r in parts)
    last = parts[-1]
    return dict(last, steps=steps, ms=sum(r["ms"] * r["steps"] for r in parts) / steps,
                iters=sum(r["iters"] * r["steps"] for r in parts) / steps,
                contacts_max=max(r["contacts_max"] for r in parts),
                gap=min(r["gap"] for r in parts),
                stopped=next((r["stopped"] for r in parts if r["stopped"]), None))


def day(run: dict, label: str, out: Path | None, partner: dict | None = None) -> bool:
    """Advance ``run`` by a plant day, keep its row (and its state in ``out``); False once a
    step has failed (the state kept then is the last good one, saved as ``stopped.npz``).
    With a ``partner`` run, the two alternate plant hour by plant hour (the machine's load
    hits both alike) and the partner's row is kept too."""
    shoot, begin = run["shoot"], time.perf_counter()
    if partner is None:
        row = run_day(shoot, run["series"])
    else:
        per_hour = round(HOUR / shoot.params["time_step"])
        mine, theirs = [], []
        for _ in range(24):
            if partner["stopped"] is None:
                t0 = time.perf_counter()
                theirs.append(run_day(partner["shoot"], partner["series"], per_hour))
                partner["wall"] += time.perf_counter() - t0
                if theirs[-1]["stopped"] is not None:
                    partner["stopped"] = f"stopped: {theirs[-1]['stopped']}"
            t0 = time.perf_counter()
            mine.append(run_day(shoot, run["series"], per_hour))
            run["wall"] += time.perf_counter() - t0
            if mine[-1]["stopped"] is not None:
                break
        if theirs:
            partner["rows"].append(merged(theirs))
        row = merged(mine)
    if partner is None:
        run["wall"] += time.perf_counter() - begin
    run["rows"].append(row)
    run["shapes"][len(run["rows"])] = (shoot.t, shoot.positions, shoot.quaternions)
    print(f"  {label}: {row_text(len(run['rows']), row, shoot.params['radius'])}  "
          f"wall {run['wall']:.0f} s", file=sys.stderr, flush=True)
    if row["stopped"] is not None:
        run["stopped"] = f"stopped at day {shoot.t / DAY:.3f}: {row['stopped']}"
        if out is not None:
            shoot.save(out / "stopped.npz")
            run["stopped"] += f" (last good state: {out / 'stopped.npz'})"
        return False
    if out is not None:
        shoot.save(out / f"day_{len(run['rows']):02d}.npz")
        save_series(out, run["series"])
    return True


def save_series(out: Path, s: dict) -> None:
    """Every step's time, tip, smallest gap, pairs and length so far, to ``out/series.npz``."""
    np.savez(out / "series.npz", t=np.array(s["t"]), tip=np.array(s["tip"]),
             min_gap=np.array(s["min_gap"]), contacts=np.array(s["contacts"]),
             length=np.array(s["length"]))


def redraw(out: Path, fig_dir: Path) -> None:
    """The figures of a run saved in ``out`` (also one still running or stopped early)."""
    from morphorod_core.analysis.figures import run_figures

    shoots = [Shoot.load(f) for f in sorted(out.glob("day_*.npz"))]
    first = shoots[0]
    shapes = {i + 1: (sh.t, sh.positions, sh.quaternions) for i, sh in enumerate(shoots)}
    d = np.load(out / "series.npz") if (out / "series.npz").exists() else None
    if d is not None and d["t"][-1] >= shoots[-1].t - 1e-6:
        keep = d["t"] <= shoots[-1].t + 1e-6
        series = {k: d[k][keep] for k in ("t", "tip", "min_gap", "contacts", "length")}
        sampled = "every step"
    else:  # a run still going (or killed) before it wrote its series: the daily states
        series = {"t": [sh.t for sh in shoots], "tip": [sh.tip for sh in shoots],
                  "min_gap": [sh.last_solve.min_gap for sh in shoots],
                  "contacts": [sh.last_solve.contacts for sh in shoots],
                  "length": [sh.length for sh in shoots]}
        sampled = "once a day (no series.npz for these days)"
    result = dict(series=series, shapes=shapes, stopped=None, wall=0.0)
    fig_dir.mkdir(parents=True, exist_ok=True)
    names = run_figures(record_of(result, first.params, first.initial_elements), fig_dir,
                        "ground_", xy_last=5 * 24.0)
    print(f"figures of {out} to day {shoots[-1].t / DAY:.2f}, sampled {sampled}, in {fig_dir}: "
          f"{', '.join(names.values())}")


HEADER = ("day  elements  ms/step  newton/step  contacts  min_gap_m  min_gap_%r  tip_z_m  "
          "RSS_MB")


def row_text(d: int, r: dict, radius: float) -> str:
    part = f" (first {r['steps']} steps)" if r["stopped"] is not None else ""
    return (f"{d:3d}  {r['elements']:8d}  {r['ms']:7.2f}  {r['iters']:11.2f}  "
            f"{r['contacts']:4d}/{r['contacts_max']:<4d} {r['gap']:10.3e}  "
            f"{100 * r['gap'] / radius:9.2f}  {r['z']:7.3f}  {r['rss']:6.1f}{part}")


def record_of(result: dict, params, n_elements: int) -> Record:
    """The run as a scenarios.Record (every step sampled, a shape per day)."""
    s = result["series"]
    days = sorted(result["shapes"])
    return Record(params=params, duration=float(s["t"][-1]), times=np.array(s["t"]),
                  tips=np.array(s["tip"]).reshape(-1, 3), lengths=np.array(s["length"]),
                  shape_times=np.array([result["shapes"][d][0] for d in days]),
                  shapes=[result["shapes"][d][1] for d in days],
                  shape_quaternions=[result["shapes"][d][2] for d in days],
                  scenario="ground", n_elements=n_elements, stopped=result["stopped"],
                  wall_time=result["wall"], min_gaps=np.array(s["min_gap"]),
                  contact_counts=np.array(s["contacts"]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=int, default=30)
    ap.add_argument("--n", type=int, default=None, help="initial elements (default: the "
                    "scenario's)")
    ap.add_argument("--compare-days", type=int, default=5,
                    help="days of the contact-off baseline (default 5: before it touches)")
    ap.add_argument("--out", default="/tmp/morphorod_ground", help="where states go")
    ap.add_argument("--figures", default=None, help="draw the run's figures into this folder")
    ap.add_argument("--redraw", action="store_true",
                    help="only draw the figures (--figures) of the run saved in --out")
    args = ap.parse_args()
    if args.redraw:
        redraw(Path(args.out), Path(args.figures or args.out))
        return
    kernels.load(wait=True)  # timings of the compiled code, never of a first start's numpy
    if not kernels.ENABLED:
        print("warning: the compiled kernels are unavailable, timing the numpy code",
              flush=True)
    sc = scenario("ground")
    n = sc.n_elements if args.n is None else args.n
    params = sc.params()
    radius = params["radius"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"ground: contact.ground = {params['contact.ground']} at z = "
          f"{params['contact.ground_height']:g} m, contact.self = {params['contact.self']}, "
          f"reach {params['contact.reach']:g} r, r = {radius:g} m; {args.days} days, {n} initial "
          f"elements, dt = {params['time_step']:g} s; load average {os.getloadavg()[0]:.2f}",
          flush=True)
    base = None
    if args.compare_days > 0:  # hour by hour in lockstep with the contact-on run
        base = start(sc.params(**{"contact.ground": False, "contact.self": False}), n, False)
    on = start(params, n, True)
    print(f"(each day's row goes to stderr as it is done)\n  {HEADER}", file=sys.stderr,
          flush=True)
    for d in range(1, args.days + 1):
        both = base is not None and d <= args.compare_days and base["stopped"] is None
        if not day(on, "ground", out, base if both else None):
            break
    print("\nground scenario, per plant day (gap: the smallest of the day, a lower bound in "
          "steps that do no search, §12; contacts: at the day's end / most in a step)")
    print(HEADER)
    for d, r in enumerate(on["rows"], 1):
        print(row_text(d, r, radius))
    gaps = [r["gap"] for r in on["rows"]]
    if gaps:
        worst = min(gaps)
        print(f"smallest gap over the run: {worst:.3e} m = {100 * worst / radius:.2f} % of r "
              f"({'OK' if worst >= -0.01 * radius else 'FAIL'}: must stay >= -1 % r)")
        first = np.flatnonzero(np.array(on["series"]["contacts"]) > 0)
        print(f"first contact at t = {on['series']['t'][first[0]] / DAY:.3f} d"
              if first.size else "no contact during the run")
    print(f"ground: final length {on['shoot'].length:.3f} m, {on['shoot'].n_elements} elements, "
          f"wall {on['wall']:.0f} s" + (f"; {on['stopped']}" if on["stopped"] else ""))
    if base is not None:
        print("\ncontact on vs off, the same shoot (days before it touches: on but not touching)")
        print("day  off_ms/step  on_ms/step  ratio  off_newton  on_newton  off_z_m  on_z_m")
        for d, (a, b) in enumerate(zip(base["rows"], on["rows"]), 1):
            if b["stopped"] is not None:
                continue
            print(f"{d:3d}  {a['ms']:11.2f}  {b['ms']:10.2f}  {b['ms'] / a['ms']:5.2f}  "
                  f"{a['iters']:10.2f}  {b['iters']:9.2f}  {a['z']:7.3f}  {b['z']:6.3f}"
                  + ("  (touching)" if b["contacts_max"] else ""))
        if base["stopped"]:
            print(f"contact off: {base['stopped']}")
    save_series(out, on["series"])
    print(f"states and series in {out}")
    if args.figures:
        from morphorod_core.analysis.figures import run_figures

        fig_dir = Path(args.figures)
        fig_dir.mkdir(parents=True, exist_ok=True)
        names = run_figures(record_of(on, params, n), fig_dir, "ground_", xy_last=5 * 24.0)
        print(f"figures in {fig_dir}: {', '.join(names.values())}")


if __name__ == "__main__":
    main()
