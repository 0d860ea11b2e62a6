#!/usr/bin/env python3
"""Benchmark of morphorod_core: per-step cost and where it goes, scaling in N, the 40-hour run.

Every figure is measured in this run on the reduced paper case (ℓ0 = 6.8 cm, Table 1), with the
compiled kernels (morphorod_core/kernels/) and, as the baseline, the numpy code they mirror
(MORPHOROD_KERNELS=numpy behaviour), alternating the two and keeping the best of k (the machine
may be shared: the load average is printed with each section):
  1. wall and CPU time per step for N = 64 … 4096 at the default time step; fitted scaling
     exponent between N = 256 and 4096 (target ≤ 1.0);
  2. the per-step breakdown at N = 128: equilibrium (residual + band Jacobian assembly, band LU,
     solve), growth kinematics, delay histories, memories, statoliths and stimuli, the rest
     (Python glue);
  3. the 40-hour run: tip error against a converged run (N = 256, dt = τr/128) for candidate
     (N, dt), each candidate's wall time, and the cheapest within 1 % of the horizontal tip
     excursion, allowing for the reference's own error (its distance to N = 128, dt = τr/64) (target ≤ 0.8 s, 1000× the authors' FEniCS code at ~790 s; milestone 1.6 s). The
     "790 s/wall" column divides that fixed, once-measured 790 s by the time measured now.

    ./dev bench            # everything (a few minutes)
    ./dev bench --quick    # step times and breakdown only
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from morphorod_core import Shoot, ShootParams, kernels  # noqa: E402
from morphorod_core.mechanics import equilibrium as equilibrium_mod  # noqa: E402
from morphorod_core.step import grow, remodel, sense  # noqa: E402
from morphorod_core.biology import history  # noqa: E402
from morphorod_core.mechanics import rod  # noqa: E402
from morphorod_core.biology import statoliths  # noqa: E402
from morphorod_core.biology.growth import GrowthKinematics  # noqa: E402

HOUR = 3600.0
#: s: the authors' FEniCS code for the 40-hour reduced paper run, measured once on this 2-core
#: development machine (issue 8, 2026-12); a fixed figure, not measured by this script.
FENICS_40H = 790.0
#: The header of the ratio column and what it means (printed under the table, so that nobody
#: reads the column as a ratio of two times measured in the same run).
FENICS_COLUMN = "790 s/wall"
FENICS_NOTE = (f"{FENICS_COLUMN}: a fixed {FENICS_40H:g} s (the authors' FEniCS code for the 40 "
               "hours, measured once on this machine, issue 8; not re-measured here, under "
               "whatever load it had then) divided by this run's wall time, scaled to 40 hours")
COMPILED = kernels.ENABLED  # numba importable and not disabled by MORPHOROD_KERNELS=numpy


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


class use_kernels:
    """Context manager: run with the compiled kernels on or off."""

    def __init__(self, enabled: bool):
        self.enabled, self.saved = enabled and COMPILED, kernels.ENABLED

    def __enter__(self):
        kernels.ENABLED = self.enabled

    def __exit__(self, *exc):
        kernels.ENABLED = self.saved


def warm_up() -> None:
    """Compile (or load from the on-disk cache) every kernel before anything is timed."""
    kernels.load(wait=True)  # a cold cache: wait for the compile, never time the numpy code
    with use_kernels(True):
        Shoot(ShootParams.paper_constant(), n_elements=8).advance(HOUR)


# ------------------------------------------------------------------------------ 1. step time
def step_time(n: int, steps: int, compiled: bool) -> tuple[float, float, float]:
    """Wall and CPU time per step (s) and mean Newton iterations, after a warm-up hour."""
    with use_kernels(compiled):
        shoot = Shoot(ShootParams.paper_constant(), n_elements=n)
        shoot.advance(HOUR)
        iters = 0
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            iters += shoot.step().iterations
        return ((time.perf_counter() - w0) / steps, (time.process_time() - c0) / steps,
                iters / steps)


def step_table(sizes, repeats: int) -> dict:
    dt = ShootParams.paper_constant()["time_step"]
    print(f"== step time, reduced paper case, dt = {dt:g} s ({load()}) ==")
    print(f"best of {repeats}, compiled and numpy runs alternating")
    print(f"{'N':>6} {'ms/step':>9} {'CPU ms':>8} {'numpy ms':>9} {'speed-up':>9} "
          f"{'Newton it':>10} {'plant h / wall s':>17}")
    out, cpu = {}, {}
    for n in sizes:
        steps = max(10, int(4000 / n))
        fast, slow = [], []
        for _ in range(repeats):
            fast.append(step_time(n, steps, True))
            slow.append(step_time(n, steps, False))
        f = min(fast)
        s = min(slow)
        out[n] = f[0]
        cpu[n] = min(r[1] for r in fast)
        print(f"{n:>6} {f[0] * 1e3:>9.3f} {f[1] * 1e3:>8.3f} {s[0] * 1e3:>9.3f} "
              f"{s[0] / f[0]:>8.1f}x {f[2]:>10.2f} {dt / f[0] / HOUR:>17.1f}", flush=True)
    big = np.array([n for n in sizes if n >= 256], float)
    if len(big) >= 2:
        slope = np.polyfit(np.log(big), np.log([out[int(n)] for n in big]), 1)[0]
        slope_cpu = np.polyfit(np.log(big), np.log([cpu[int(n)] for n in big]), 1)[0]
        print(f"scaling exponent, N = {int(big[0])}..{int(big[-1])}: {slope:.3f} in wall time, "
              f"{slope_cpu:.3f} in CPU time (target <= 1.0)")
    return out


# ------------------------------------------------------------------------------ 2. breakdown
class Breakdown:
    """Exclusive wall time per category of wrapped functions (time in nested ones subtracted)."""

    def __init__(self):
        self.total: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._stack: list[float] = []
        self._undo: list = []

    def wrap(self, owner, name: str, category: str, inclusive: bool = False) -> None:
        fn = getattr(owner, name, None)
        if fn is None:  # not in this version of the code
            return
        stack, total, calls = self._stack, self.total, self.calls

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            stack.append(0.0)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                dt = time.perf_counter() - t0
                inner = stack.pop()
                total[category] = total.get(category, 0.0) + dt - (0.0 if inclusive else inner)
                calls[category] = calls.get(category, 0) + 1
                if stack:
                    stack[-1] += dt

        setattr(owner, name, timed)
        self._undo.append((owner, name, fn))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for owner, name, fn in reversed(self._undo):
            setattr(owner, name, fn)


def breakdown(n: int, hours: float, compiled: bool) -> tuple[dict, float, int]:
    with use_kernels(compiled):
        shoot = Shoot(ShootParams.paper_constant(), n_elements=n)
        shoot.advance(HOUR)
        with Breakdown() as b:
            equilibrium = "equilibrium (compiled Newton)" if compiled else None
            if compiled:
                b.wrap(kernels, "newton", equilibrium)
            else:
                b.wrap(rod, "residual", "equilibrium: residual")
                b.wrap(rod, "_jacobian_blocks", "equilibrium: Jacobian assembly")
                b.wrap(rod, "_factor", "equilibrium: band LU (LAPACK)")
                b.wrap(rod, "_lu_solve", "equilibrium: band solve (LAPACK)")
                b.wrap(rod, "_newton", "equilibrium: Newton glue")
            for name in ("element_lengths_sigma", "regr_integral_sigma", "exit_time_sigma",
                         "split_long_elements_sigma"):
                b.wrap(GrowthKinematics, name, "growth kinematics")
            for name in ("at", "push", "set_horizon"):
                b.wrap(history.DelayHistory, name, "delay histories")
            b.wrap(sense, "memory_step", "memories (§6)")
            b.wrap(remodel, "rest_curvature_increment", "rest curvature (§6)")
            b.wrap(kernels, "relax_statoliths_lagrange", "statoliths (§7)")
            b.wrap(statoliths, "relax_statoliths_moving", "statoliths (§7)")
            b.wrap(statoliths, "relax_statoliths", "statoliths (§7)")
            b.wrap(sense, "stimuli", "stimuli (§6)")
            b.wrap(equilibrium_mod, "guess", "warm start")
            b.wrap(grow, "refresh_geometry", "geometry (centreline)")
            b.wrap(Shoot, "step", "total", inclusive=True)
            steps0 = shoot.steps
            shoot.advance(hours * HOUR)
        steps = shoot.steps - steps0
        total = b.total.pop("total")
        parts = {k: v / steps for k, v in b.total.items()}
        parts["the rest (Python glue)"] = total / steps - sum(parts.values())
        return parts, total / steps, steps


def print_breakdown(n: int) -> None:
    print(f"\n== where a step goes, N = {n}, dt = 90 s, 5 plant hours ({load()}) ==")
    fast, fast_total, _ = breakdown(n, 5.0, True)
    slow, slow_total, _ = breakdown(n, 5.0, False)
    print(f"{'':<36} {'compiled':>10} {'numpy':>10}   (ms per step, timers included)")
    keys = list(dict.fromkeys(list(slow) + list(fast)))
    keys.sort(key=lambda k: (k == "the rest (Python glue)", -slow.get(k, fast.get(k, 0.0))))
    for k in keys:
        f = fast.get(k)
        s = slow.get(k)
        print(f"{k:<36} {'' if f is None else f'{f * 1e3:10.3f}':>10} "
              f"{'' if s is None else f'{s * 1e3:10.3f}':>10}")
    print(f"{'total':<36} {fast_total * 1e3:10.3f} {slow_total * 1e3:10.3f}")
    with use_kernels(True):  # the compiled Newton's parts, on a converged state of the run
        shoot = Shoot(ShootParams.paper_constant(), n_elements=n)
        shoot.advance(HOUR)
        parts = kernel_parts(shoot)
    print("inside the compiled Newton (µs per call): "
          + ", ".join(f"{k} {v * 1e6:.1f}" for k, v in parts.items()))


def kernel_parts(shoot: Shoot, repeats: int = 200) -> dict:
    """Best-of time of each compiled kernel on the shoot's current equilibrium."""
    p = shoot.params
    n = shoot.n_elements
    h, K, loads = shoot._mechanics_inputs(shoot._sigma, shoot.t, 0)  # reduced: no mature part
    n_mid = rod.contact_force_mid(h, loads)
    m_ref = float(np.min(K[:, 0])) / float(np.sum(h))
    q, m = shoot._rod.quaternions, shoot._rod.moments
    u_rest = shoot._u_rest
    res, phi, Rm = np.empty((n, 6)), np.empty((n, 3)), np.empty((n, 3, 3))
    ab = np.zeros((6 * n, 3 * rod._BAND + 1))
    piv = np.empty(6 * n, np.int64)
    b = np.ones(6 * n)

    def best(fn):
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        return min(ts)

    out = {"residual": best(lambda: kernels.residual(q, m, h, u_rest, K, n_mid, m_ref, res, phi,
                                                     Rm)),
           "band Jacobian assembly": best(lambda: kernels.band_jacobian(
               phi, Rm, m, h, K, n_mid, m_ref, ab))}
    lu = ab.copy()
    out["band LU"] = best(lambda: (lu.__setitem__(slice(None), ab),
                                   kernels.band_lu(lu, rod._BAND, rod._BAND, piv)))
    out["band solve"] = best(lambda: kernels.band_solve(lu, rod._BAND, rod._BAND, piv, b.copy()))
    out["whole solve from the equilibrium"] = best(lambda: kernels.newton(
        q, m, h, u_rest, K, n_mid, m_ref, p["solver.tolerance"], p["solver.max_iterations"],
        0.5))
    return out


# ------------------------------------------------------------------------------ 3. 40-hour run
def tip_trajectory(n: int, dt: float, hours: float, compiled: bool = True,
                   sample: float = 600.0):
    """Tip positions every ``sample`` s of a reduced paper run; wall and CPU time of the run."""
    with use_kernels(compiled):
        shoot = Shoot(ShootParams.paper_constant(time_step=dt), n_elements=n)
        out = [shoot.tip]
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(int(round(hours * HOUR / sample))):
            shoot.advance(sample)
            out.append(shoot.tip)
        return np.array(out), time.perf_counter() - w0, time.process_time() - c0


CANDIDATES = [(24, 120.0), (32, 120.0), (40, 200.0), (48, 200.0), (64, 200.0), (48, 120.0),
              (64, 90.0), (128, 90.0)]


def long_run(hours: float, repeats: int) -> int:
    print(f"\n== {hours:g}-hour reduced paper run: accuracy and cost ({load()}) ==")
    ref, ref_wall, _ = tip_trajectory(256, 720.0 / 128, hours)
    scale = float(np.max(np.hypot(ref[:, 0], ref[:, 1])))
    print(f"converged reference N = 256, dt = 5.625 s: {ref_wall:.1f} s wall; max horizontal "
          f"tip excursion {scale * 1e3:.3f} mm")
    check, _, _ = tip_trajectory(128, 720.0 / 64, hours)
    ref_err = float(np.max(np.linalg.norm(check - ref, axis=1))) / scale
    print(f"its own convergence: N = 128, dt = 11.25 s differs from it by {ref_err:.4%} of the "
          f"excursion; a candidate counts as within 1 % if its error + {ref_err:.4%} < 1 %")
    print(f"error = max over the run (every 600 s) of |tip - ref| / excursion; wall and CPU: best "
          f"of {repeats}, compiled and numpy alternating")
    print(f"{'N':>5} {'dt [s]':>7} {'error':>9} {'wall [s]':>9} {'CPU [s]':>8} {'numpy [s]':>10} "
          f"{'speed-up':>9} {FENICS_COLUMN:>11}")
    best = None
    for n, dt in CANDIDATES:
        runs, base = [], []
        for _ in range(repeats):
            runs.append(tip_trajectory(n, dt, hours, True))
            base.append(tip_trajectory(n, dt, hours, False)[1])
        tips = runs[0][0]
        wall = min(r[1] for r in runs)
        cpu = min(r[2] for r in runs)
        err = float(np.max(np.linalg.norm(tips - ref, axis=1))) / scale
        ok = err + ref_err < 0.01  # within 1 % of the exact solution, not just of the reference
        print(f"{n:>5} {dt:>7.1f} {err:>9.4%} {wall:>9.3f} {cpu:>8.3f} {min(base):>10.3f} "
              f"{min(base) / wall:>8.1f}x {FENICS_40H / wall * 40.0 / hours:>10.0f}x"
              f"{'  within 1 %' if ok else ''}", flush=True)
        if ok and (best is None or wall < best[2]):
            best = (n, dt, wall, err, cpu)
    print(FENICS_NOTE)
    if best is None:
        print("no candidate within 1 %")
        return 1
    print(f"cheapest within 1 %: N = {best[0]}, dt = {best[1]:g} s: {hours:g} plant hours in "
          f"{best[2]:.3f} s wall, {best[4]:.3f} s CPU (target <= 0.8 s on a quiet machine; "
          f"milestone 1.6 s), error {best[3]:.3%}   ({load()})")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="step times and breakdown only")
    ap.add_argument("--hours", type=float, default=40.0, help="length of the accuracy run")
    ap.add_argument("--repeats", type=int, default=3, help="best of k for each timing")
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128, 256, 512, 1024, 2048, 4096])
    args = ap.parse_args(argv)
    if not COMPILED:
        print("note: numba is not installed or MORPHOROD_KERNELS=numpy: both columns are numpy")
    warm_up()
    step_table(args.sizes, args.repeats)
    print_breakdown(128)
    if args.quick:
        return 0
    return long_run(args.hours, args.repeats)


if __name__ == "__main__":
    raise SystemExit(main())
