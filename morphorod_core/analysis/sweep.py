"""Parameter sweeps and stability maps on Dask: one task per grid point, a tidy table back.

::

    from morphorod_core.sweep import sweep
    table = sweep("graviceptive", {"length": [0.06, 0.07, 0.08],
                                   "proprioception.sensitivity": [0.0, 0.5]}, hours=48)
    table.to_csv("sweep.csv")                    # a pandas DataFrame, one row per point

Each point is the base (a scenario of :mod:`morphorod_core.scenarios` with its events, or a
:class:`ShootParams`) with the point's values set, simulated for ``hours`` and reduced to the orbit
metrics of :mod:`morphorod_core.analysis` (:data:`METRICS`), plus the leading eigenvalue of the
straight shoot (docs/model.md §10). A point that fails (its parameters are inconsistent, the
solver gives up, a worker is lost for good) is a row with ``status`` and ``error``; it never stops
the sweep. With ``out=DIR`` each finished point is written to ``DIR/points/<key>.json`` as soon
as it arrives, and a later call with the same ``out`` reuses it instead of recomputing it.

The engine is ``dask.distributed`` (imported here only, lazily): an existing cluster
(``scheduler="tcp://host:8786"`` or ``DASK_SCHEDULER_ADDRESS``), else an embedded
``LocalCluster`` with one single-threaded worker process per core. See docs/sweeps.md.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import time
from itertools import product
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from ..parameters import HOUR, ShootParams, spec

__all__ = ["sweep", "stability_map", "engine", "run_point", "orbit_metrics", "point_key",
           "classify", "oscillation_rates", "linear_mode_rate",
           "grid_points", "to_dataset", "write_results", "map_chunk", "check_dependencies",
           "ProgressBar", "estimate_cost", "check_size", "METRICS", "STATUSES", "UNITS",
           "MAX_POINTS", "SweepError"]

#: Result columns after the grid's, in order (units in the names; docs/sweeps.md defines each).
METRICS = ("period_h", "amplitude_m", "offset_m", "axis_ratio", "sense", "sigma", "sigma_end",
           "sigma_linear", "sigma_linear_mode", "classification", "pattern", "simulated_h",
           "wall_s", "cpu_s", "status", "error")
#: ``status`` values: ``ok``; ``stopped`` (the solver gave up; metrics of what was computed);
#: ``invalid`` (the point's parameters are rejected, nothing run); ``error`` (an exception in the
#: task); ``lost`` (its worker died more often than the scheduler allows; not stored, so a rerun
#: retries it).
STATUSES = ("ok", "stopped", "invalid", "error", "lost")
#: Bumped when the metrics change, so that stored points from older code are recomputed.
METRICS_VERSION = 2
#: Amplitude change per cycle (relative) below which a cycle counts as saturated.
SATURATED_PER_CYCLE = 0.05
#: ... and the end rate must be below this fraction of the linear-regime rate ``|sigma|`` (a
#: slowly growing or decaying oscillation near the threshold changes by little per cycle, yet
#: at its linear rate: it is not a saturated cycle).
SATURATED_RATE_FRACTION = 0.25
#: The linear regime of a run: per-period amplitudes below this fraction of the run's largest
#: one, or below :data:`LINEAR_AMPLITUDE` (whichever is larger).
LINEAR_FRACTION = 0.2
#: ... or below this fraction of the shoot's length (a cycle saturates at amplitudes ~ ℓ: at
#: 1 % of ℓ the rate differs from the linear one by ~1e-4 of itself).
LINEAR_AMPLITUDE = 0.01
#: Per-period amplitudes below this fraction of the shoot's length, or below 1 % of the first
#: period's, are left out of the rate fits: there the solver's round-off (~1e-8 m) and slower
#: modes, not the oscillation, set the fitted amplitude.
AMPLITUDE_FLOOR = 1e-6


class SweepError(ValueError):
    """A sweep that cannot start (bad grid, unknown parameter, unreachable scheduler)."""


# ------------------------------------------------------------------------------------------------
# the cost, before anything is built
# ------------------------------------------------------------------------------------------------
#: Largest grid run without being asked for more (``max_points``; ``--max-points``).
MAX_POINTS = 10_000
#: CPU seconds of one time step of a point at up to 64 elements (about 2 ms measured on this
#: project's 2-core machine, rounded up), and per point outside the steps (set-up, metrics,
#: the linear eigenvalue). Rough by design: they tell minutes from days.
SECONDS_PER_STEP = 2.5e-3
SECONDS_PER_POINT = 0.5
#: Memory a pending point holds in this process and on the scheduler (its task, its row).
BYTES_PER_POINT = 20_000


def estimate_cost(n_points: int, hours: float, time_step: float, n_elements: int) -> dict:
    """Rough ``{'points', 'cpu_s', 'bytes'}`` of a sweep: CPU seconds (all workers together)
    and the memory of its pending tasks, from the size alone (nothing is built)."""
    steps = hours * 3600.0 / time_step
    per_point = SECONDS_PER_POINT + steps * SECONDS_PER_STEP * max(1.0, n_elements / 64.0)
    return {"points": int(n_points), "cpu_s": n_points * per_point,
            "bytes": n_points * BYTES_PER_POINT}


def describe_cost(cost: Mapping[str, float]) -> str:
    """``'about 560 CPU hours, 20 GB of task memory'``."""
    cpu = cost["cpu_s"]
    when = (f"{cpu:.0f} CPU s" if cpu < 120 else f"{cpu / 60:.0f} CPU min" if cpu < 7200
            else f"{cpu / 3600:,.0f} CPU hours")
    mem = cost["bytes"]
    size = f"{mem / 1e9:.3g} GB" if mem >= 1e9 else f"{mem / 1e6:.3g} MB"
    return f"about {when}, {size} of task memory"


def check_size(sizes: Sequence[int], hours: float, time_step: float, n_elements: int,
               max_points: int | None = MAX_POINTS) -> dict:
    """:class:`SweepError` if a grid with axes of ``sizes`` values exceeds ``max_points``
    (``None``: no limit), saying what it would cost; returns the estimate."""
    n = math.prod(int(k) for k in sizes)
    cost = estimate_cost(n, hours, time_step, n_elements)
    if max_points is not None and n > max_points:
        raise SweepError(f"the grid has {n} points ({describe_cost(cost)}), more than the limit "
                         f"of {max_points}; raise the limit (--max-points) to run it")
    return cost


# ------------------------------------------------------------------------------------------------
# the grid
# ------------------------------------------------------------------------------------------------
def _setter(name: str):
    """``(params, value) -> params`` for a table name or a pseudo-parameter (``growth_rate``)."""
    from .stability import PSEUDO_PARAMETERS

    if name in PSEUDO_PARAMETERS:
        target, conv = PSEUDO_PARAMETERS[name]

        def set_pseudo(p, v):
            if not v > 0:
                raise ValueError(f"parameter '{name}': must be > 0, got {v:g}")
            return p.replace(**{target: conv(float(v))})

        return set_pseudo
    spec(name)  # ValueError: unknown parameter (did you mean ...)
    return lambda p, v: p.replace(**{name: v})


def grid_points(grid: Mapping[str, Sequence[Any]]) -> list[dict]:
    """The Cartesian product of ``grid`` in C order (the last axis fastest), as dicts."""
    names = list(grid)
    if not names:
        raise SweepError("the grid is empty: give at least one parameter and its values")
    for name in names:
        if len(grid[name]) == 0:
            raise SweepError(f"grid axis '{name}' has no values")
        _setter(name)
    values = [[_plain(v) for v in grid[n]] for n in names]
    return [dict(zip(names, combo)) for combo in product(*values)]


def _plain(v):
    """Numpy scalars to Python ones (JSON, hashing, ShootParams validation)."""
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (list, np.ndarray)):
        return tuple(_plain(x) for x in v)
    return v


def _base(base, overrides: Mapping[str, Any]):
    """``(params, events, hours, n_elements, name)`` of a scenario name or a ShootParams."""
    if isinstance(base, ShootParams):
        return base.replace(**overrides), (), None, 64, None
    if isinstance(base, str):
        from .. import scenarios as S

        sc = S.scenario(base)
        return sc.params(**overrides), sc.events, sc.hours, sc.n_elements, sc.name
    raise SweepError(f"base must be a scenario name or a ShootParams, got {base!r}")


def point_key(task: Mapping[str, Any]) -> str:
    """A stable hash of everything that determines a point's result (its file name in
    ``DIR/points``)."""
    text = json.dumps({k: task[k] for k in ("params", "hours", "n_elements", "sample_interval",
                                            "cycles", "events")},
                      sort_keys=True, default=list)
    digest = hashlib.sha256(f"v{METRICS_VERSION}:{text}".encode()).hexdigest()
    return digest[:20]


# ------------------------------------------------------------------------------------------------
# one point (runs on a worker)
# ------------------------------------------------------------------------------------------------
def orbit_metrics(t, tips, cycles: float = 4.0) -> dict:
    """The sweep's metrics of one tip record (``t`` s, ``tips`` (n, 3) m); see docs/sweeps.md.

    ``period_h``, ``amplitude_m`` (largest distance from the orbit centre), ``axis_ratio``,
    ``sense`` and ``pattern`` from :func:`analysis.orbit_summary` over the last ``cycles`` whole
    periods; ``offset_m`` the largest horizontal tip offset from the base's vertical there;
    ``sigma`` (1/s) the rate of the per-period amplitude of the oscillation in the linear part
    of the run, ``sigma_end`` over the last cycles (:func:`oscillation_rates`);
    ``classification`` follows from these by :func:`classify` (the rule of docs/sweeps.md).
    """
    from . import metrics as an

    t = np.asarray(t, dtype=float)
    tips = np.asarray(tips, dtype=float)
    out = {k: math.nan for k in ("period_h", "amplitude_m", "offset_m", "axis_ratio", "sigma",
                                 "sigma_end")}
    out.update(sense=0, classification="static", pattern="none")
    if t.size < 16:
        out["classification"] = "too short"
        return out
    s = an.orbit_summary(t, tips, cycles)
    out.update(period_h=s["period_h"], amplitude_m=s["amplitude_m"], axis_ratio=s["axis_ratio"],
               sense=int(s["winding_sense"]), pattern=s["pattern"])
    r = an.horizontal_offset(tips)
    a, b = (h * HOUR for h in s["window_h"])
    out["offset_m"] = float(r[(t >= a - 1e-9) & (t <= b)].max())
    rates = oscillation_rates(t, tips, s["period_h"] * HOUR, cycles)
    out.update(sigma=rates["sigma"], sigma_end=rates["sigma_end"])
    out["oscillation_period_s"] = rates["period_s"]
    out["classification"] = classify(out)
    return out


def oscillation_rates(t, tips, end_period: float = math.nan, cycles: float = 4.0) -> dict:
    """Growth rates (1/s) of the oscillation's per-period amplitude (``analysis.period_amplitudes``):

    ``sigma`` over the linear regime (amplitudes up to :data:`LINEAR_FRACTION` of the largest or
    :data:`LINEAR_AMPLITUDE` of the length, above :data:`AMPLITUDE_FLOOR`), from the second
    period on (the first holds the start's transient; it is used only if fewer than three
    periods remain; with fewer than three in all, a fast growth, the matrix pencil's rate of the
    oscillation over the linear part); ``sigma_end`` over the last ``cycles`` periods of ``end_period`` s if that
    is within 25 % of the oscillation's period ``period_s``, else of ``period_s``. That period
    is the most energetic oscillatory mode's of the early run (matrix pencil, the linear part),
    else the dominant spectral peak's. ``nan`` where fewer than three periods qualify.
    """
    from . import metrics as an

    out = {"sigma": math.nan, "sigma_end": math.nan, "period_s": math.nan}
    r = an.horizontal_offset(tips)
    if not r.max() > 0:
        return out
    first = np.flatnonzero(r > LINEAR_FRACTION * r.max())
    stop = first[0] if first.size and first[0] >= 16 else t.size
    dt = (t[-1] - t[0]) / (t.size - 1)

    def fits(T):
        return math.isfinite(T) and 4 * dt <= T <= (t[-1] - t[0]) / 3

    T, pencil_rate = _leading_oscillation(t[:stop], tips[:stop], fits)
    if not fits(T):
        f = an.dominant_frequency(t, tips)
        T = 1.0 / f if f > 0 else math.nan
    if not fits(T):
        return out
    out["period_s"] = T
    length = float(np.linalg.norm(tips[0]))
    tm, amp, _ = an.period_amplitudes(t, tips, T)
    if amp.size < 3:
        return out
    floor = max(AMPLITUDE_FLOOR * length, 0.01 * amp[0])
    linear = amp <= max(LINEAR_FRACTION * amp.max(), LINEAR_AMPLITUDE * length)
    big = np.flatnonzero(~linear)
    if big.size:  # the linear regime ends where the amplitude first leaves it
        linear[big[0]:] = False
    use = linear & (amp >= floor)
    later = use.copy()
    later[0] = False
    if use.sum() >= 3:
        out["sigma"] = an.amplitude_rate(tm[later if later.sum() >= 3 else use],
                                         amp[later if later.sum() >= 3 else use])
    else:  # a fast growth leaves the linear regime within three periods: the pencil's rate
        out["sigma"] = pencil_rate
    # the end's own period if it is the same oscillation's (a saturated cycle's period differs
    # a little from the linear one), else the oscillation's: what is left of a decayed flutter
    # has no period of its own (zero crossings of slower motion)
    Te = end_period if math.isfinite(end_period) and abs(end_period / T - 1) < 0.25 else T
    tm, amp, _ = an.period_amplitudes(t[t >= t[-1] - (math.floor(cycles) + 1) * Te],
                                      tips[t >= t[-1] - (math.floor(cycles) + 1) * Te], Te)
    keep = amp >= floor
    if keep.sum() >= 3:
        out["sigma_end"] = an.amplitude_rate(tm[keep][-int(cycles):], amp[keep][-int(cycles):])
    return out


#: Damped modes fitted to the early run (matrix pencil): the flutter and the slow modes of the
#: static deflection settling (four oscillatory pairs below ℓ*, see `stability -k 10`).
PENCIL_MODES = 7


def _leading_oscillation(t, tips, fits) -> tuple[float, float]:
    """Period (s) and rate (1/s) of the oscillatory damped mode with the most energy over the
    record (``|a|² ∫ e^{2σt} dt``) among those whose period ``fits``; ``nan`` if none."""
    from . import metrics as an

    try:
        lam, amp = an.damped_modes(t, an._principal(an.horizontal(tips)), PENCIL_MODES)
    except (ValueError, np.linalg.LinAlgError):
        return math.nan, math.nan
    best, period, rate = 0.0, math.nan, math.nan
    t0, t1 = t[0], t[-1]
    for la, a in zip(lam, amp):
        if not la.imag > 0 or not fits(2.0 * math.pi / la.imag):
            continue
        s2 = 2.0 * la.real
        weight = (math.exp(s2 * t1) - math.exp(s2 * t0)) / s2 if abs(s2) * (t1 - t0) > 1e-9 \
            else t1 - t0
        energy = abs(a) ** 2 * weight
        if energy > best:
            best, period, rate = energy, 2.0 * math.pi / la.imag, float(la.real)
    return period, rate


def classify(row: Mapping[str, Any]) -> str:
    """The ``classification`` of a row from its own figures (the rule of docs/sweeps.md):

    ``static``: no oscillation (``sigma``, ``sigma_end`` and ``period_h`` all ``nan``);
    ``growing`` / ``decaying``: the amplitude still changes at the end (``sigma_end``) by more
    than :data:`SATURATED_PER_CYCLE` per cycle or by more than
    :data:`SATURATED_RATE_FRACTION` of the linear rate ``|sigma|``, the sign of ``sigma_end``
    saying which, except ``settling`` for one that grew (``sigma`` > 0) and now shrinks (an
    overshoot or a change of shape on the way to its cycle); an oscillation too small to
    measure at the end is ``decaying`` if ``sigma`` < 0; otherwise the cycle is saturated and named by its shape: ``epitrochoid`` /
    ``hypotrochoid`` (``pattern``), else ``pendular`` (``axis_ratio`` < 0.2), ``circular``
    (> 0.8) or ``elliptic``.
    """
    sigma, end = float(row["sigma"]), float(row["sigma_end"])
    T = float(row["period_h"]) * HOUR  # nan: no period at the end, so no saturated cycle
    if not (math.isfinite(sigma) or math.isfinite(end) or math.isfinite(T)):
        return "static"
    if not math.isfinite(end):
        if math.isfinite(sigma) and sigma < 0:
            return "decaying"
        if not math.isfinite(T):
            return "static"
    else:
        per_cycle = abs(math.expm1(end * T)) if math.isfinite(T) else math.inf
        slow = not math.isfinite(sigma) or abs(end) <= SATURATED_RATE_FRACTION * abs(sigma)
        if not (per_cycle <= SATURATED_PER_CYCLE and slow):
            if math.isfinite(sigma) and sigma > 0 > end:
                return "settling"  # grown out of the linear regime, not yet on its cycle
            return "growing" if end > 0 else "decaying"
    pattern, ratio = row["pattern"], float(row["axis_ratio"])
    if pattern in ("epitrochoid", "hypotrochoid"):
        return pattern
    if not math.isfinite(ratio):
        return "static"
    if ratio < 0.2:
        return "pendular"
    return "circular" if ratio > 0.8 else "elliptic"


def _linear_rate(params: ShootParams) -> float:
    """Re λ (1/s) of the straight shoot's leading eigenvalue (reduced model, §10)."""
    from .stability import growth_rate

    try:
        return float(growth_rate(params))
    except (ValueError, RuntimeError, np.linalg.LinAlgError):
        return math.nan


#: Eigenvalues searched for the run's own mode (the flutter pair is the 8th/9th at 6.8 cm).
MODE_EIGENVALUES = 12


def linear_mode_rate(params: ShootParams, period: float) -> float:
    """Re λ (1/s) of the oscillatory eigenvalue of §10 whose period is nearest ``period`` (s),
    within 10 %: the linear twin of a run's fitted ``sigma`` (``nan`` if none is that close).
    Below ℓ* the leading eigenvalue is a slow, non-oscillating mode (the static deflection
    settling), not the decaying flutter that the tip shows."""
    from .stability import leading_eigenvalues

    if not (math.isfinite(period) and period > 0):
        return math.nan
    try:
        eig = leading_eigenvalues(params, k=MODE_EIGENVALUES)
    except (ValueError, RuntimeError, np.linalg.LinAlgError):
        return math.nan
    osc = eig[eig.imag > 0]
    if osc.size == 0:
        return math.nan
    w = 2.0 * math.pi / period
    best = osc[np.argmin(np.abs(osc.imag - w))]
    return float(best.real) if abs(best.imag - w) <= 0.1 * w else math.nan


def run_point(task: Mapping[str, Any]) -> dict:
    """Simulate one grid point and return its metrics row (never raises for a model failure:
    the row's ``status``/``error`` say what went wrong)."""
    from ..scenarios import Event, simulate

    wall, cpu = time.perf_counter(), time.process_time()
    row: dict = {k: math.nan for k in METRICS}
    row.update(sense=0, classification="", pattern="none", status="ok", error="")
    try:
        params = ShootParams(task["params"])
        events = tuple(Event(t, c) for t, c in task["events"])
        rec = simulate(params, task["hours"] * HOUR, task["n_elements"],
                       task["sample_interval"], task["hours"] * HOUR, events)
        row["simulated_h"] = float(rec.times[-1] / HOUR) if rec.times.size else 0.0
        metrics = orbit_metrics(rec.times, rec.tips, task["cycles"])
        row.update({k: v for k, v in metrics.items() if k in METRICS})
        row["sigma_linear"] = _linear_rate(params)
        row["sigma_linear_mode"] = linear_mode_rate(
            params, metrics.get("oscillation_period_s", math.nan))
        if rec.stopped:
            row.update(status="stopped", error=rec.stopped)
    except Exception as exc:  # a failed point is a row, never a failed sweep
        row.update(status="error", error=f"{type(exc).__name__}: {' '.join(str(exc).split())}")
    row["wall_s"] = time.perf_counter() - wall
    row["cpu_s"] = time.process_time() - cpu
    return row


# ------------------------------------------------------------------------------------------------
# the engine
# ------------------------------------------------------------------------------------------------
#: Environment of the embedded workers: morphorod's matrices are small, one BLAS thread each.
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def engine(client=None, scheduler: str | None = None, workers: int | None = None,
           connect_timeout: float | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: ``client`` itself; else one connected to ``scheduler`` (or
    ``DASK_SCHEDULER_ADDRESS``), waiting for ``workers`` workers if given; else an embedded
    ``LocalCluster`` of ``workers`` (default: one per core) single-threaded worker processes.

    :class:`SweepError` if the scheduler cannot be reached.
    """
    if client is not None:
        yield client
        return
    check_dependencies("dask", "distributed")
    import dask
    from distributed import Client, LocalCluster

    address = scheduler or dask.config.get("scheduler-address", None)
    if address:
        try:
            c = Client(address, timeout=connect_timeout if connect_timeout is not None
                       else dask.config.get("distributed.comm.timeouts.connect"))
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"cannot reach the Dask scheduler at {address}: "
                             f"{' '.join(str(exc).split())}") from None
        with c:
            if workers:
                _wait_for_workers(c, int(workers), address)
            yield c
        return
    n = int(workers) if workers else (os.cpu_count() or 1)
    if n < 1:
        raise SweepError(f"workers must be >= 1, got {n}")
    import logging

    # no dashboard; the scheduler's HTTP routes (health, metrics) on a free port, not 8787
    with _sigint_ignored():  # the worker processes inherit SIG_IGN
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None,
                               scheduler_kwargs={"dashboard_address": ":0"},
                               silence_logs=logging.CRITICAL, env=dict(WORKER_ENV))
    with cluster, Client(cluster) as c:  # closed client first, then the cluster
        yield c


@contextlib.contextmanager
def _sigint_ignored():
    """Processes started in here ignore SIGINT (an ignored signal stays ignored across exec):
    a Ctrl-C, which the terminal sends to the whole process group, then stops only this
    process, which shuts the cluster down in order, instead of every worker printing its
    KeyboardInterrupt traceback."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


#: Seconds ``engine(scheduler=..., workers=N)`` waits for N workers to join.
WAIT_FOR_WORKERS = 300.0


def _wait_for_workers(client, n: int, address: str) -> None:
    import asyncio

    try:
        client.wait_for_workers(n, timeout=WAIT_FOR_WORKERS)
    except (TimeoutError, asyncio.TimeoutError):
        have = len(client.scheduler_info().get("workers", {}))
        raise SweepError(f"only {have} of {n} workers joined the scheduler at {address} within "
                         f"{WAIT_FOR_WORKERS:g} s") from None


def _gather(client, fn, tasks: Sequence, keys: Sequence[str],
            on_result: Callable[[int, Any], None]) -> dict[int, Exception]:
    """Submit ``fn(task)`` for every task, call ``on_result(index, result)`` as each finishes;
    returns ``{index: exception}`` for the tasks whose future failed (e.g. KilledWorker)."""
    from distributed import as_completed

    futures = {}
    for i, (task, key) in enumerate(zip(tasks, keys)):
        futures[client.submit(fn, task, key=key, pure=False)] = i
    failed: dict[int, Exception] = {}
    try:
        for fut in as_completed(list(futures)):
            i = futures[fut]
            if fut.status == "finished":
                on_result(i, fut.result())
            else:
                try:
                    fut.result()
                    exc: Exception = RuntimeError(f"future {fut.status}")
                except Exception as e:  # KilledWorker, CancelledError, ...
                    exc = e
                failed[i] = exc
                on_result(i, None)
            fut.release()
    finally:
        for fut in futures:
            fut.cancel()
    return failed


# ------------------------------------------------------------------------------------------------
# sweeps
# ------------------------------------------------------------------------------------------------
def sweep(base, grid: Mapping[str, Sequence[Any]], hours: float | None = None, *,
          client=None, scheduler: str | None = None, workers: int | None = None,
          overrides: Mapping[str, Any] | None = None, n_elements: int | None = None,
          sample_interval: float | None = None, cycles: float = 4.0, out=None,
          progress: Callable[[int, int], None] | None = None,
          max_points: int | None = MAX_POINTS):
    """Run every point of ``grid`` (``{parameter: values}``, Cartesian product) from ``base`` (a
    scenario name or a :class:`ShootParams`, with ``overrides``) for ``hours`` of plant time.

    Returns a ``pandas.DataFrame``, one row per point in grid order: the grid's parameters, then
    :data:`METRICS`. ``out``: a directory where each finished point is stored and from which a
    rerun resumes. ``progress(done, total)`` after every point. ``SweepError`` (a ``ValueError``)
    for a bad grid or an unreachable scheduler; ``attrs['computed']`` of the result counts the
    points actually run. A grid of more than ``max_points`` points is refused before anything
    is built (:func:`check_size`; ``None``: no limit).
    """
    check_dependencies("pandas")
    import pandas as pd

    try:
        params0, events, h0, n0, name = _base(base, dict(overrides or {}))
        hours = h0 if hours is None else float(hours)
        if hours is None or not (math.isfinite(hours) and hours > 0):
            raise SweepError(f"hours must be a positive number, got {hours!r}")
        n_el = n0 if n_elements is None else int(n_elements)
        check_size([len(v) for v in grid.values()], hours, params0["time_step"], n_el,
                   max_points)
        points = grid_points(grid)
    except SweepError:
        raise
    except ValueError as exc:
        raise SweepError(str(exc)) from None
    names = list(grid)
    setters = {k: _setter(k) for k in names}
    ev = [(e.time, dict(e.changes)) for e in events if e.time < hours * HOUR]

    rows: list[dict | None] = [None] * len(points)
    tasks, keys, todo = [], [], []  # todo[j]: the rows of task j (a value listed twice: 2 rows)
    index: dict[str, int] = {}
    store = None if out is None else Path(out) / "points"
    if store is not None:
        store.mkdir(parents=True, exist_ok=True)
    for i, point in enumerate(points):
        try:
            p = params0
            for k, v in point.items():
                p = setters[k](p, v)
        except ValueError as exc:
            rows[i] = _row(point, {"status": "invalid", "error": " ".join(str(exc).split())})
            continue
        task = {"params": {k: _plain(v) for k, v in p.items()}, "hours": hours,
                "n_elements": n_el, "sample_interval": sample_interval, "cycles": cycles,
                "events": ev}
        key = point_key(task)
        stored = _load(store, key)
        if stored is not None:
            rows[i] = _row(point, stored)
        elif key in index:
            todo[index[key]].append(i)
        else:
            index[key] = len(tasks)
            tasks.append(task)
            keys.append(key)
            todo.append([i])

    total = len(points)
    done = [total - sum(len(t) for t in todo)]
    if progress:
        progress(done[0], total)

    def on_result(j: int, result) -> None:
        if result is not None:
            for i in todo[j]:
                rows[i] = _row(points[i], result)
            if store is not None:
                _save(store, keys[j], points[todo[j][0]], result)
        done[0] += len(todo[j])
        if progress:
            progress(done[0], total)

    if tasks:
        with engine(client, scheduler, workers) as c:
            # a fresh key per submission: a key cancelled by an interrupted sweep may still be
            # being forgotten by the scheduler, and a new future of that key would be cancelled
            tag = _token()
            failed = _gather(c, run_point, tasks, [f"morphorod-point-{k}-{tag}" for k in keys],
                             on_result)
        for j, exc in failed.items():
            lost = {"status": "lost",
                    "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}
            for i in todo[j]:
                rows[i] = _row(points[i], lost)
    table = pd.DataFrame(rows, columns=[*names, *METRICS])
    table.attrs.update(computed=len(tasks), base=name or "params", hours=hours,
                       n_elements=n_el, grid={k: [_plain(v) for v in grid[k]] for k in names},
                       overrides={k: _plain(v) for k, v in (overrides or {}).items()})
    return table


DEPENDENCIES = ("dask", "distributed", "pandas", "xarray")


def check_dependencies(*modules: str) -> None:
    """:class:`SweepError` naming the missing ones of ``modules`` (default
    :data:`DEPENDENCIES`): one clear line instead of a traceback."""
    import importlib.util

    modules = modules or DEPENDENCIES
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        raise SweepError(f"sweeps need {', '.join(missing)}: pip install '.[sweep]' (or "
                         "`pip install -r requirements.txt`)")


def _token() -> str:
    import uuid

    return uuid.uuid4().hex[:12]


def _row(point: Mapping[str, Any], result: Mapping[str, Any]) -> dict:
    row = {k: math.nan for k in METRICS}
    row.update(sense=0, classification="", pattern="", error="")
    row.update({k: result[k] for k in METRICS if k in result})
    return {**point, **row}


def _load(store: Path | None, key: str) -> dict | None:
    if store is None:
        return None
    path = store / f"{key}.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    result = data.get("result") if isinstance(data, dict) else None
    if not (isinstance(result, dict) and result.get("status") in STATUSES):
        return None
    return {k: (math.nan if v is None and k in UNITS else v) for k, v in result.items()}


def _save(store: Path, key: str, point: Mapping[str, Any], result: Mapping[str, Any]) -> None:
    """Write one finished point atomically (a crash leaves either the whole file or none)."""
    from .recording import strict_json

    path = store / f"{key}.json"
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(strict_json({"point": dict(point), "result": dict(result)}),
                              allow_nan=False))  # NaN as null: strict JSON for any reader
    os.replace(tmp, path)


# ------------------------------------------------------------------------------------------------
# outputs: CSV, NetCDF (xarray), phase diagram
# ------------------------------------------------------------------------------------------------
#: Units of the numeric result columns (``1``: dimensionless), the ``units`` of sweep.nc.
UNITS = {"period_h": "h", "amplitude_m": "m", "offset_m": "m", "axis_ratio": "1", "sense": "1",
         "sigma": "1/s", "sigma_end": "1/s", "sigma_linear": "1/s", "sigma_linear_mode": "1/s",
         "simulated_h": "h", "wall_s": "s", "cpu_s": "s"}


def _axis_units(name: str) -> str:
    from .stability import PSEUDO_PARAMETERS

    if name in PSEUDO_PARAMETERS:
        return "1/s"  # growth_rate = 1/τg
    unit = spec(name).unit
    return "1" if unit in ("", "-") else unit


def to_dataset(table):
    """The table as an ``xarray.Dataset`` on the grid's axes (one dimension per parameter,
    named as a Python identifier: ``proprioception.sensitivity`` → ``proprioception_sensitivity``,
    the table name in its ``parameter`` attribute); every numeric variable has ``units``."""
    check_dependencies("xarray")
    import xarray as xr

    from ..export import identifier

    grid = table.attrs["grid"]
    names = list(grid)
    dims = [identifier(k) for k in names]
    shape = tuple(len(grid[k]) for k in names)
    coords = {d: (d, np.asarray(grid[k]), {"parameter": k, "units": _axis_units(k)})
              for d, k in zip(dims, names)}
    data = {}
    for col in METRICS:
        values = table[col].to_numpy()
        if values.dtype == object:
            values = values.astype(str)
        attrs = {"units": UNITS[col]} if col in UNITS else {}
        data[col] = (dims, values.reshape(shape), attrs)
    attrs = {"base": table.attrs["base"], "hours": table.attrs["hours"],
             "n_elements": table.attrs["n_elements"],
             "overrides": json.dumps(table.attrs["overrides"], default=list),
             "description": "morphorod sweep: orbit metrics per grid point (docs/sweeps.md)"}
    return xr.Dataset(data, coords=coords, attrs=attrs)


def write_results(table, out, figure: bool = True, log_axes: Sequence[str] = ()) -> list[str]:
    """Write ``sweep.csv``, ``sweep.nc`` (scipy NetCDF backend) and, for 1-D and 2-D grids,
    ``phase_diagram.png`` into ``out``; returns the file names."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "sweep.csv", index=False)
    to_dataset(table).to_netcdf(out / "sweep.nc", engine="scipy")
    files = ["sweep.csv", "sweep.nc"]
    if figure and 1 <= len(table.attrs["grid"]) <= 2:
        from .figures import phase_diagram_figure

        phase_diagram_figure(table, out / "phase_diagram.png", log_axes)
        files.append("phase_diagram.png")
    return files


# ------------------------------------------------------------------------------------------------
# stability maps through the same engine
# ------------------------------------------------------------------------------------------------
def _spectrum_points(task) -> list[tuple]:
    """Leading growth rate and frequency of a chunk of map points, each with its CPU time
    (``nan`` where the eigenvalue cannot be computed)."""
    from .stability import spectrum

    out = []
    for values in task["points"]:
        cpu = time.process_time()
        try:
            s = spectrum(ShootParams(values), k=1, n_s=task["n_s"], n_delay=task["n_delay"],
                         statoliths=task["statoliths"])
            rate, freq = s.growth_rate, s.frequency
        except (ValueError, RuntimeError, np.linalg.LinAlgError):
            rate = freq = math.nan
        out.append((rate, freq, time.process_time() - cpu))
    return out


#: A stability-map point costs ~15 ms of CPU, a few times the scheduler's cost per task: map
#: points go in chunks of at least MAP_MIN_CHUNK points, about MAP_CHUNKS_PER_WORKER chunks per
#: worker when there are enough points (load balance; docs/sweeps.md).
MAP_CHUNKS_PER_WORKER = 16
MAP_MIN_CHUNK = 16


def map_chunk(n_points: int, n_workers: int) -> int:
    """Stability-map points per task for ``n_points`` points on ``n_workers`` workers."""
    return max(MAP_MIN_CHUNK, math.ceil(n_points / (MAP_CHUNKS_PER_WORKER * max(1, n_workers))))


def stability_map(params, x_name: str, x_values, y_name: str, y_values, *, client=None,
                  scheduler: str | None = None, workers: int | None = None,
                  progress: Callable[[int, int], None] | None = None, n_s: int | None = None,
                  n_delay: int | None = None, statoliths: bool = True,
                  chunk: int | None = None, cpu_seconds: list | None = None):
    """:func:`morphorod_core.analysis.stability.stability_map` on the sweep engine.

    Same arguments and result (a :class:`~morphorod_core.stability.StabilityMap`); a point whose
    eigenvalue cannot be computed is ``nan``. Each task takes ``chunk`` points (default: about
    :data:`MAP_CHUNKS_PER_WORKER` tasks per worker, at least :data:`MAP_MIN_CHUNK` points
    each); ``progress(done, total)`` counts points.
    ``cpu_seconds``, if a list, receives the CPU time of every point (for the benchmark).
    """
    from .stability import DEFAULT_N_DELAY, DEFAULT_N_S, StabilityMap, _as_params

    p = _as_params(params)
    if x_name == y_name:
        raise SweepError(f"the two axes must differ, got {x_name!r} twice")
    try:
        sx, sy = _setter(x_name), _setter(y_name)
    except ValueError as exc:
        raise SweepError(str(exc)) from None
    xs = np.asarray(x_values, dtype=float).ravel()
    ys = np.asarray(y_values, dtype=float).ravel()
    points = []
    for yv in ys:
        py = sy(p, float(yv))
        points.extend(sx(py, float(xv)).to_dict() for xv in xs)
    n = len(points)
    rate = np.full(n, np.nan)
    freq = np.full(n, np.nan)
    done = [0]
    with engine(client, scheduler, workers) as c:
        if chunk is None:
            chunk = map_chunk(n, len(c.scheduler_info().get("workers", {})))
        starts = list(range(0, n, int(chunk)))
        common = {"n_s": DEFAULT_N_S if n_s is None else int(n_s),
                  "n_delay": DEFAULT_N_DELAY if n_delay is None else int(n_delay),
                  "statoliths": bool(statoliths)}
        tasks = [{"points": points[a:a + int(chunk)], **common} for a in starts]

        def on_result(j, result):
            a = starts[j]
            if result is not None:
                for k, (r, f, cpu) in enumerate(result):
                    rate[a + k], freq[a + k] = r, f
                    if cpu_seconds is not None:
                        cpu_seconds.append(cpu)
            done[0] += len(tasks[j]["points"])
            if progress:
                progress(done[0], n)

        tag = _token()
        _gather(c, _spectrum_points, tasks, [f"morphorod-map-{tag}-{j}" for j in range(len(tasks))],
                on_result)
    shape = (len(ys), len(xs))
    return StabilityMap(x_name, xs, y_name, ys, rate.reshape(shape), freq.reshape(shape))


class ProgressBar:
    """A plain progress bar of finished points on ``stream`` (stderr by default)."""

    def __init__(self, enabled: bool = True, stream=None, width: int = 30, label: str = "points"):
        import sys

        self.enabled, self.width, self.label = enabled, width, label
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self.first: int | None = None
        self.last = -1.0

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or total <= 0:
            return
        now = time.perf_counter()
        if self.first is None:
            self.first, self.start = done, now  # points found in DIR do not count for the eta
        if done < total and now - self.last < 0.2:
            return
        self.last = now
        fraction = done / total
        filled = int(round(self.width * fraction))
        ran = done - self.first
        eta = (now - self.start) * (total - done) / ran if ran > 0 else math.nan
        eta_text = f" eta {eta:5.0f} s" if math.isfinite(eta) and done < total else ""
        self.stream.write(f"\r[{'#' * filled}{'.' * (self.width - filled)}] {done}/{total} "
                          f"{self.label}{eta_text}  ")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()

    def close(self) -> None:
        """End an unfinished bar's line (an interrupted sweep), so the next message starts on
        its own."""
        if self.enabled and self.last >= 0 and self.first is not None:
            self.stream.write("\n")
            self.stream.flush()
            self.enabled = False
