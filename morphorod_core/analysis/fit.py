"""Fit the model to a measured shoot: parameter estimation from a tip track, with uncertainty.

::

    from morphorod_core.analysis.fit import fit, read_track, write_fit
    track = read_track("track.csv")                    # t_s, x_m, y_m[, z_m] (or a run directory)
    result = fit(track, "graviceptive", {"gravitropism.sensitivity": (0.4, 1.6),
                                         "length": (0.07, 0.08)}, out="out/fit")
    print("\\n".join(result.summary()))
    write_fit(result, "out/fit")                       # fit.json, fit.csv, fit.png

The objective is the tip-track misfit: the model's tip, sampled every time step and interpolated
(cubic) at the track's times (plus an optional fitted time shift), minus the measured tip, over
x, y (top view) or x, y, z, under a least-squares or robust loss (``soft_l1``, ``huber``, ...:
those of ``scipy.optimize.least_squares``, with the noise scale ``f_scale``). The free
parameters live in the unit cube (a log axis where the range spans decades). A global stage
evaluates a scrambled Sobol (or Latin-hypercube) design as one batch of Dask tasks on the sweep
engine (:func:`morphorod_core.sweep.engine`), then ``least_squares`` polishes the best few design
points, its finite-difference Jacobian columns computed here as parallel tasks on the same
client. The uncertainty is the linearised covariance ``s² (JᵀJ)⁻¹`` at the optimum (``s²`` the
residual variance); a parameter whose relative uncertainty is huge, or that lies along a
near-null singular vector of the column-normalised ``J``, is named as not identified by the
track. With ``out=DIR`` every simulated point is stored in ``DIR/points/<key>.json`` (the
sweeps' store): a rerun reads them back, so a killed fit restarts where it stopped.
See docs/fitting.md. Dask is imported only through :mod:`morphorod_core.sweep`, lazily.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..parameters import FLOAT, HOUR, MINUTE, ShootParams, spec

__all__ = ["fit", "read_track", "track_from_record", "Track", "Free", "free_parameter",
           "parse_free", "simulate_tip", "task_key", "write_fit", "FitResult", "FitError",
           "TrackError", "DEFAULT_FREE", "LOSSES"]

#: Suggested free parameters and bounds (SI units; docs/fitting.md): the sensitivities, the
#: gravitropic reaction delay and memory, the oscillator, the growth time τg, the initial length.
DEFAULT_FREE: Mapping[str, tuple[float, float]] = {
    "gravitropism.sensitivity": (0.1, 5.0),
    "proprioception.sensitivity": (1.0, 200.0),
    "gravitropism.reaction_time": (1 * MINUTE, 60 * MINUTE),
    "gravitropism.memory_time": (1 * MINUTE, 2 * HOUR),
    "oscillator.sensitivity": (0.1, 5.0),
    "oscillator.period": (10 * MINUTE, 2 * HOUR),
    "growth_time": (1 * HOUR, 200 * HOUR),
    "length": (0.02, 0.15),
}
#: ``least_squares`` losses (``rho`` of z = (r / f_scale)², as scipy defines them).
LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")
#: A range with high/low at least this is fitted on a log axis unless told otherwise.
AUTO_LOG_RATIO = 100.0
#: Default robust-loss scale (m): a few times the noise of a good tip tracking.
DEFAULT_F_SCALE = 5e-4
#: Residual (m) of every sample of a point whose simulation failed (keeps the solver finite).
PENALTY_M = 0.1
#: Relative uncertainty above which a parameter is reported as not identified.
MAX_RELATIVE_UNCERTAINTY = 0.5
#: Singular values of the column-normalised Jacobian below this fraction of the largest mark
#: a near-null direction; parameters with a component of at least NULL_COMPONENT are named.
NULL_RATIO = 1e-3
NULL_COMPONENT = 0.3
#: A profile's misfit rise at ±2σ outside this range of the linearised one is reported.
PROFILE_RANGE = (0.5, 2.0)
#: Bumped when the simulated record changes, so that stored points from older code are redone.
POINT_VERSION = 1


class FitError(ValueError):
    """A fit that cannot start (bad free parameter, bounds, loss, base) or a bad track."""


class TrackError(FitError):
    """A track that cannot be read: one line naming the file and what is wrong with it."""


# ------------------------------------------------------------------------------------------------
# the track
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Track:
    """A measured tip track: plant times ``t`` (n,) s and tip ``positions`` (n, 3) m (base at the
    origin, z up; z NaN when only a top view was tracked)."""

    t: np.ndarray
    positions: np.ndarray
    top_view: bool = False
    source: str = ""
    dropped: int = 0  # rows without a position (tracking drop-outs), skipped

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float).ravel()
        pos = np.asarray(self.positions, dtype=float)
        if pos.ndim != 2 or pos.shape[0] != t.size or pos.shape[1] not in (2, 3):
            raise TrackError(f"{self._where}track positions must be (n, 2) or (n, 3) for n = "
                             f"{t.size} times, got shape {pos.shape}")
        if pos.shape[1] == 2:
            pos = np.column_stack([pos, np.full(t.size, np.nan)])
        top = bool(self.top_view) or bool(np.isnan(pos[:, 2]).any())
        if top:  # a top view has no z (whatever was given)
            pos = pos.copy()
            pos[:, 2] = np.nan
        if t.size < 3:
            raise TrackError(f"{self._where}a track needs at least 3 samples, got {t.size}")
        if not np.isfinite(t).all() or not np.isfinite(pos[:, :2]).all():
            raise TrackError(f"{self._where}track times and x, y must be finite")
        if (t < 0).any():
            raise TrackError(f"{self._where}the track starts at t = {t.min():g} s, before the "
                             "model's plant time 0: shift it with a time offset")
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            raise TrackError(f"{self._where}track times must increase: sample {bad[0] + 1} at "
                             f"t = {t[bad[0] + 1]:g} s follows t = {t[bad[0]]:g} s")
        if np.nanmax(np.abs(pos)) > 5.0:
            raise TrackError(f"{self._where}tip positions up to {np.nanmax(np.abs(pos)):g} m: "
                             "not a shoot in metres (name the unit in the column, e.g. x_mm)")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "top_view", top)

    @property
    def _where(self) -> str:
        return f"{self.source}: " if self.source else ""

    @property
    def axes(self) -> tuple[int, ...]:
        """The fitted coordinates: (0, 1) in a top view, else (0, 1, 2)."""
        return (0, 1) if self.top_view else (0, 1, 2)

    def first_hours(self, hours: float) -> "Track":
        """The samples of the first ``hours`` plant hours."""
        keep = self.t <= hours * HOUR + 1e-9
        return Track(self.t[keep], self.positions[keep], self.top_view, self.source, self.dropped)


#: Column names: time words, axis words and units (the unit from the name, e.g. ``time [h]``).
_TIME_WORDS = {"t", "time", "times", "timestamp", "elapsed", "plant_time"}
_TIME_ALONE = {"seconds": 1.0, "sec": 1.0, "secs": 1.0, "minutes": MINUTE, "min": MINUTE,
               "mins": MINUTE, "hours": HOUR, "hour": HOUR, "hr": HOUR, "hrs": HOUR}
_TIME_UNITS = {"": 1.0, "s": 1.0, "sec": 1.0, "secs": 1.0, "second": 1.0, "seconds": 1.0,
               "min": MINUTE, "mins": MINUTE, "minute": MINUTE, "minutes": MINUTE,
               "h": HOUR, "hr": HOUR, "hrs": HOUR, "hour": HOUR, "hours": HOUR,
               "d": 86400.0, "day": 86400.0, "days": 86400.0}
_LENGTH_UNITS = {"": 1.0, "m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0,
                 "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "micron": 1e-6, "microns": 1e-6}
_AXIS_PREFIXES = ("tip", "apex", "pos", "position")
_MISSING = {"", "nan", "na", "n/a", "none", "null", "-"}


def _column(name: str) -> tuple[str, float] | None:
    """``(quantity, scale to SI)`` of a header cell (``t``/``x``/``y``/``z``), ``None`` for an
    unrelated column; :class:`TrackError` text (a str) for a known quantity in an unknown unit."""
    norm = name.strip().lower().replace("µ", "u").replace("μ", "u")
    tokens = [t for t in re.split(r"[\s\[\](){}/\-.,:;_]+", norm) if t]
    if not tokens:
        return None
    if len(tokens) == 1 and tokens[0] in _TIME_ALONE:
        return "t", _TIME_ALONE[tokens[0]]
    if len(tokens) > 1 and tokens[0] in _AXIS_PREFIXES:
        tokens = tokens[1:]
    if tokens[0] == "plant" and len(tokens) > 1 and tokens[1] == "time":
        tokens = ["time", *tokens[2:]]
    quantity, unit = tokens[0], "_".join(tokens[1:])
    if quantity in _TIME_WORDS:
        if unit in _TIME_UNITS:
            return "t", _TIME_UNITS[unit]
        raise TrackError(f"column '{name}': unknown time unit '{unit}' (s, min, h, d)")
    if quantity in ("x", "y", "z"):
        if unit in _LENGTH_UNITS:
            return quantity, _LENGTH_UNITS[unit]
        if unit in ("px", "pixel", "pixels"):
            raise TrackError(f"column '{name}': positions in pixels; convert them to a length "
                             "(m, cm, mm) first")
        raise TrackError(f"column '{name}': unknown length unit '{unit}' (m, cm, mm, um)")
    return None


def read_track(source, *, time_offset: float = 0.0, top_view: bool = False) -> Track:
    """Read a tip track: a CSV of time and tip position, or a ``morphorod simulate`` output
    directory (its ``tip.csv``).

    Columns are found by name in any common spelling (``t``, ``time_s``, ``time [h]``, ``t_min``,
    ``seconds``; ``x``, ``x_m``, ``x_mm``, ``tip_x (cm)``; a bare name is SI) and converted to SI;
    other columns are ignored, rows without a position skipped. ``time_offset`` (s) is added to
    the times (to align the track's clock with the model's plant time 0); ``top_view`` ignores z
    (the default when there is no z column). :class:`TrackError`, one line, if the file cannot be
    read as a track.
    """
    path = Path(source)
    if path.is_dir():
        if not (path / "tip.csv").is_file():
            raise TrackError(f"{path}: a directory without tip.csv (not a `morphorod simulate` "
                             "output directory)")
        path = path / "tip.csv"
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or " ".join(str(exc).split())
        raise TrackError(f"{path}: cannot read the track ({reason})") from None
    lines = [(k, ln) for k, ln in enumerate(text.splitlines(), 1)
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise TrackError(f"{path}: empty track (expected a header t_s,x_m,y_m[,z_m] and rows)")
    try:
        dialect = csv.Sniffer().sniff(lines[0][1], delimiters=",;\t")
        delimiter = dialect.delimiter
    except csv.Error:
        delimiter = ","
    rows = list(csv.reader([ln for _, ln in lines], delimiter=delimiter))
    header = [h.strip() for h in rows[0]]
    found: dict[str, list[tuple[int, float]]] = {}
    try:
        for j, name in enumerate(header):
            kind = _column(name)
            if kind is not None:
                found.setdefault(kind[0], []).append((j, kind[1]))
    except TrackError as exc:
        raise TrackError(f"{path}: {exc}") from None
    listed = ", ".join(header) if any(header) else "(none)"
    for q in ("t", "x", "y", "z"):
        if len(found.get(q, ())) > 1:
            names = ", ".join(header[j] for j, _ in found[q])
            raise TrackError(f"{path}: more than one {'time' if q == 't' else q} column "
                             f"({names}); keep one")
    missing = [q for q in ("t", "x", "y") if q not in found]
    if missing:
        what = " and ".join({"t": "time", "x": "x", "y": "y"}[q] for q in missing)
        raise TrackError(f"{path}: no {what} column among the columns found ({listed}); "
                         "expected t_s, x_m, y_m[, z_m] (or e.g. time_h, x_mm, y_mm)")
    use_z = "z" in found and not top_view
    cols = [("t", *found["t"][0]), ("x", *found["x"][0]), ("y", *found["y"][0])]
    if use_z:
        cols.append(("z", *found["z"][0]))
    t, pos, dropped = [], [], 0
    for (lineno, _), row in zip(lines[1:], rows[1:]):
        values = []
        for q, j, scale in cols:
            cell = row[j].strip() if j < len(row) else ""
            if cell.lower() in _MISSING:
                values.append(math.nan)
                continue
            try:
                values.append(float(cell) * scale)
            except ValueError:
                raise TrackError(f"{path}: line {lineno}, column '{header[j]}': not a number: "
                                 f"{cell!r}") from None
        if any(math.isnan(v) for v in values[:3]):
            dropped += 1
            continue
        t.append(values[0] + float(time_offset))
        pos.append(values[1:] if use_z else values[1:] + [math.nan])
    t_arr, p_arr = np.array(t), np.array(pos).reshape(-1, 3)
    if use_z and np.isnan(p_arr[:, 2]).all():  # an empty z column: a top view
        use_z = False
    elif use_z:  # a 3D track: rows without z are drop-outs too
        keep = ~np.isnan(p_arr[:, 2])
        dropped += int((~keep).sum())
        t_arr, p_arr = t_arr[keep], p_arr[keep]
    return Track(t_arr, p_arr, top_view=not use_z, source=str(path), dropped=dropped)


def track_from_record(record, interval: float, noise: float = 0.0, seed: int = 0,
                      top_view: bool = False) -> Track:
    """A synthetic track from a simulated :class:`~morphorod_core.scenarios.Record`: the tip every
    ``interval`` s (interpolated), with Gaussian noise of ``noise`` m per coordinate (seeded)."""
    from scipy.interpolate import CubicSpline

    t = np.arange(0.0, record.times[-1] + 1e-9, float(interval))
    tips = CubicSpline(record.times, record.tips, axis=0)(t)
    tips = tips + np.random.default_rng(seed).normal(0.0, noise, tips.shape)
    return Track(t, tips, top_view=top_view, source=f"{record.scenario or 'model'} (synthetic)")


# ------------------------------------------------------------------------------------------------
# free parameters
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Free:
    """A free parameter: its table name, bounds (SI) and whether its axis is logarithmic."""

    name: str
    low: float
    high: float
    log: bool = False

    def value(self, u: float) -> float:
        """The value at ``u`` in [0, 1] of the unit axis."""
        if self.log:
            return float(math.exp(math.log(self.low) + u * math.log(self.high / self.low)))
        return float(self.low + u * (self.high - self.low))

    def unit(self, v: float) -> float:
        """The inverse of :meth:`value`."""
        if self.log:
            return math.log(v / self.low) / math.log(self.high / self.low)
        return (v - self.low) / (self.high - self.low)

    def derivative(self, u: float) -> float:
        """d value / d u (to carry uncertainties from the unit axis to SI)."""
        if self.log:
            return self.value(u) * math.log(self.high / self.low)
        return self.high - self.low

    def label(self) -> str:
        unit = "1/s" if self.name == "growth_rate" else spec(self.name).unit
        return self.name if unit in ("", "-") else f"{self.name} [{unit}]"


def _pseudo():
    from .stability import PSEUDO_PARAMETERS

    return PSEUDO_PARAMETERS


def free_parameter(name: str, low: float, high: float, log: bool | None = None) -> Free:
    """A validated :class:`Free`: a float entry of the parameter table (or ``growth_rate``),
    ``low < high`` both inside the table's range; ``log`` defaults to high/low ≥ 100."""
    if name not in _pseudo():
        try:
            s = spec(name)
        except ValueError as exc:
            raise FitError(str(exc)) from None
        if s.kind != FLOAT:
            raise FitError(f"free parameter '{name}': a {s.kind} parameter cannot be fitted "
                           "(only real-valued ones)")
    try:
        low, high = float(low), float(high)
    except (TypeError, ValueError):
        raise FitError(f"free parameter '{name}': bounds must be numbers, got {low!r}, "
                       f"{high!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise FitError(f"free parameter '{name}': need finite bounds LOW < HIGH, got "
                       f"{low:g}:{high:g}")
    if name in _pseudo():
        if not low > 0:
            raise FitError(f"free parameter '{name}': bounds must be > 0, got {low:g}")
    else:
        for v in (low, high):
            try:
                s.validate(v)
            except ValueError as exc:
                raise FitError(f"free parameter '{name}': bound {v:g} is outside the table's "
                               f"range {s.range_text()} ({' '.join(str(exc).split())})") from None
    if log is None:
        log = low > 0 and high / low >= AUTO_LOG_RATIO
    if log and not low > 0:
        raise FitError(f"free parameter '{name}': a log axis needs LOW > 0, got {low:g}")
    return Free(name, low, high, bool(log))


def parse_free(text: str) -> Free:
    """``NAME=LOW:HIGH[:log|:lin]`` → :class:`Free` (``NAME`` alone: the suggested bounds of
    :data:`DEFAULT_FREE`)."""
    name, sep, rng = text.partition("=")
    name = name.strip()
    if not sep:
        if name in DEFAULT_FREE:
            return free_parameter(name, *DEFAULT_FREE[name])
        raise FitError(f"--free expects NAME=LOW:HIGH[:log], got {text!r} (bounds are suggested "
                       f"only for {', '.join(DEFAULT_FREE)})")
    parts = [p.strip() for p in rng.split(":")]
    log = None
    if len(parts) == 3 and parts[2].lower() in ("log", "lin", "linear"):
        log = parts[2].lower() == "log"
        parts = parts[:2]
    if len(parts) != 2:
        raise FitError(f"--free {name}: expected LOW:HIGH or LOW:HIGH:log, got {rng!r}")
    try:
        low, high = float(parts[0]), float(parts[1])
    except ValueError:
        raise FitError(f"--free {name}: bounds must be numbers, got {rng!r}") from None
    return free_parameter(name, low, high, log)


def _as_free(free) -> list[Free]:
    if isinstance(free, Mapping):
        items = []
        for name, b in free.items():
            if isinstance(b, Free):
                items.append(b)
            else:
                b = tuple(b)
                items.append(free_parameter(name, b[0], b[1], b[2] if len(b) > 2 else None))
    else:
        items = [f if isinstance(f, Free) else parse_free(f) for f in free]
    if not items:
        raise FitError("no free parameter: give at least one NAME=LOW:HIGH")
    names = [f.name for f in items]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise FitError(f"free parameter '{twice[0]}' given twice")
    if "growth_rate" in names and "growth_time" in names:
        raise FitError("growth_rate and growth_time are the same parameter: free only one")
    return items


def _set(params: ShootParams, name: str, value: float) -> ShootParams:
    pseudo = _pseudo()
    if name in pseudo:
        target, conv = pseudo[name]
        return params.replace(**{target: conv(float(value))})
    return params.replace(**{name: float(value)})


# ------------------------------------------------------------------------------------------------
# one simulated point (runs on a worker)
# ------------------------------------------------------------------------------------------------
def simulate_tip(task: Mapping[str, Any]) -> dict:
    """Simulate one point of a fit: the model's tip every ``sample_interval`` s over
    ``duration`` s. Never raises for a model failure: ``status`` says what happened (``ok``,
    ``stopped`` with what was computed, ``invalid``, ``error``)."""
    from ..scenarios import Event, simulate

    wall = time.perf_counter()
    out: dict = {"status": "ok", "error": "", "t": [], "tips": []}
    try:
        try:
            params = ShootParams(task["params"])
            events = tuple(Event(e[0], e[1], e[2] if len(e) > 2 else None)
                           for e in task["events"])
        except ValueError as exc:
            out.update(status="invalid", error=" ".join(str(exc).split()))
            return out
        rec = simulate(params, task["duration"], task["n_elements"], task["sample_interval"],
                       task["duration"], events)
        out["t"] = rec.times.tolist()
        out["tips"] = rec.tips.tolist()
        if rec.stopped:
            out.update(status="stopped", error=rec.stopped)
    except Exception as exc:  # a failed point is a result, never a failed fit
        out.update(status="error", error=f"{type(exc).__name__}: {' '.join(str(exc).split())}")
    finally:
        out["wall_s"] = time.perf_counter() - wall
    return out


def task_key(task: Mapping[str, Any]) -> str:
    """A stable hash of everything that determines a point's record (its file name in
    ``DIR/points``; the prefix keeps it apart from the sweeps' points)."""
    text = json.dumps(task, sort_keys=True, default=_json_default)
    return "fit-" + hashlib.sha256(f"v{POINT_VERSION}:{text}".encode()).hexdigest()[:20]


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (tuple, np.ndarray)):
        return list(o)
    raise TypeError(type(o).__name__)


class _Points:
    """The simulated points of a fit: in memory, in ``DIR/points`` (read back on a rerun) and,
    for the missing ones, computed as one batch of tasks on the engine (started on first need)."""

    def __init__(self, stack: contextlib.ExitStack, client, scheduler, workers, store):
        self.stack, self.client, self.scheduler, self.workers = stack, client, scheduler, workers
        self.store = store
        self.cache: dict[str, dict] = {}
        self.computed = 0
        self.read_back = 0
        self._engine = None

    def _client(self):
        if self._engine is None:
            from . import sweep

            self._engine = self.stack.enter_context(
                sweep.engine(self.client, self.scheduler, self.workers))
        return self._engine

    def run(self, tasks: Sequence[Mapping], progress: Callable[[int, int], None] | None = None
            ) -> list[tuple[dict, bool]]:
        """``[(result, computed now), ...]`` for ``tasks``."""
        from . import sweep

        keys = [task_key(t) for t in tasks]
        todo: dict[str, Mapping] = {}
        fresh: set[str] = set()
        for k, t in zip(keys, tasks):
            if k in self.cache or k in todo:
                continue
            stored = sweep._load(self.store, k) if self.store is not None else None
            if stored is not None:
                self.cache[k] = stored
                self.read_back += 1
            else:
                todo[k] = t
        total, done = len(keys), [len(keys) - len(todo)]
        if progress:
            progress(done[0], total)
        if todo:
            order = list(todo)

            def on_result(j: int, result) -> None:
                key = order[j]
                if result is None:  # lost with its worker: not stored, a rerun retries it
                    result = {"status": "lost", "error": "the task's worker was lost",
                              "t": [], "tips": []}
                elif self.store is not None:
                    sweep._save(self.store, key, todo[key], result)  # self-describing
                self.cache[key] = result
                fresh.add(key)
                done[0] += 1
                if progress:
                    progress(done[0], total)

            if self.scheduler == "synchronous" and self.client is None:
                for j, key in enumerate(order):
                    on_result(j, simulate_tip(todo[key]))
            else:
                tag = sweep._token()
                sweep._gather(self._client(), simulate_tip, [todo[k] for k in order],
                              [f"morphorod-{k}-{tag}" for k in order], on_result)
            self.computed += len(order)
        return [(self.cache[k], k in fresh) for k in keys]


# ------------------------------------------------------------------------------------------------
# the objective
# ------------------------------------------------------------------------------------------------
def _rho(z: np.ndarray, loss: str) -> np.ndarray:
    """scipy's ``least_squares`` loss of ``z = (r / f_scale)²``."""
    if loss == "linear":
        return z
    if loss == "soft_l1":
        return 2.0 * (np.sqrt(1.0 + z) - 1.0)
    if loss == "huber":
        return np.where(z <= 1.0, z, 2.0 * np.sqrt(z) - 1.0)
    if loss == "cauchy":
        return np.log1p(z)
    return np.arctan(z)  # arctan


class _Model:
    """A simulated tip record as a function of plant time (cubic; held at its ends)."""

    def __init__(self, result: Mapping):
        from scipy.interpolate import CubicSpline

        self.status = result["status"]
        self.error = result.get("error", "")
        t = np.asarray(result["t"], dtype=float)
        tips = np.asarray(result["tips"], dtype=float).reshape(-1, 3)
        self.t, self.tips = t, tips
        self.spline = CubicSpline(t, tips, axis=0) if t.size >= 4 else None

    def covers(self, t_end: float) -> bool:
        return self.status == "ok" and self.spline is not None and self.t[-1] >= t_end - 1e-6

    def __call__(self, t: np.ndarray, nu: int = 0) -> np.ndarray:
        tc = np.clip(t, self.t[0], self.t[-1])
        out = self.spline(tc, nu)
        if nu:
            out[(t < self.t[0]) | (t > self.t[-1])] = 0.0
        return out


class _Objective:
    """Residuals of a model record against the track, and the loss."""

    def __init__(self, track: Track, loss: str, f_scale: float, shift: tuple | None):
        self.track, self.loss, self.f_scale, self.shift = track, loss, f_scale, shift
        self.axes = list(track.axes)
        self.measured = track.positions[:, self.axes]
        self.t_end = track.t[-1] + (max(0.0, shift[1]) if shift else 0.0)

    @property
    def size(self) -> int:
        return self.measured.size

    def residuals(self, model: _Model, shift: float = 0.0) -> np.ndarray:
        if not model.covers(self.t_end):
            return np.full(self.size, PENALTY_M)
        return (model(self.track.t + shift)[:, self.axes] - self.measured).ravel()

    def shift_column(self, model: _Model, shift: float) -> np.ndarray:
        """d residuals / d shift (the model's tip velocity at the shifted times)."""
        if not model.covers(self.t_end):
            return np.zeros(self.size)
        return model(self.track.t + shift, 1)[:, self.axes].ravel()

    def cost(self, r: np.ndarray) -> float:
        c2 = self.f_scale ** 2
        return float(0.5 * c2 * _rho(r * r / c2, self.loss).sum())

    def rms(self, r: np.ndarray) -> float:
        """RMS tip distance (m) over the samples."""
        return float(math.sqrt((r * r).sum() / self.track.t.size))

    def best_shift(self, model: _Model) -> float:
        """The time shift in the allowed range that minimises the cost (grid, then Brent)."""
        if not self.shift or not model.covers(self.t_end):
            return 0.0
        from scipy.optimize import minimize_scalar

        lo, hi = self.shift
        grid = np.linspace(lo, hi, 41)
        costs = [self.cost(self.residuals(model, s)) for s in grid]
        k = int(np.argmin(costs))
        a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        if a == b:
            return float(grid[k])
        res = minimize_scalar(lambda s: self.cost(self.residuals(model, s)), bounds=(a, b),
                              method="bounded", options={"xatol": 1e-3})
        return float(res.x) if res.fun <= costs[k] else float(grid[k])


# ------------------------------------------------------------------------------------------------
# the fit
# ------------------------------------------------------------------------------------------------
@dataclass
class FitResult:
    """The outcome of :func:`fit` (``to_dict()`` is what ``fit.json`` holds)."""

    base: str
    free: list
    fixed: dict
    best: dict                 # free parameter -> value (SI)
    uncertainty: dict          # free parameter -> 1σ (SI; None where not determined)
    correlation: list          # p x p (rows/columns in the order of `free`, shift last)
    rms_m: float               # RMS tip distance over the samples
    noise_m: float             # s: residual standard deviation per coordinate
    cost: float
    time_shift_s: float | None
    time_shift_sigma_s: float | None
    identifiable: dict         # free parameter -> bool
    warnings: list
    sensitivity: dict          # free parameter -> |dr/du| (unit axis), for the landscape
    singular_values: list      # of the column-normalised Jacobian
    n_simulations: int         # computed in this call
    n_read_back: int           # read back from DIR/points
    n_points: int              # evaluated points (all stages)
    wall_s: float
    options: dict
    starts: list               # each local polish: start, end, cost, status
    points: list = field(repr=False, default_factory=list)     # every evaluated point (fit.csv)
    track: Track | None = field(repr=False, default=None)
    model_t: np.ndarray | None = field(repr=False, default=None)
    model_tips: np.ndarray | None = field(repr=False, default=None)
    params: ShootParams | None = field(repr=False, default=None)
    profile: dict | None = None  # free parameter -> {minus, plus: {value, ratio}} (profile=True)

    def to_dict(self) -> dict:
        tr = self.track
        data = {
            "base": self.base,
            "free": [{"name": f.name, "low": f.low, "high": f.high, "log": f.log}
                     for f in self.free],
            "fixed": self.fixed, "best": self.best, "uncertainty": self.uncertainty,
            "relative_uncertainty": {k: (None if self.uncertainty[k] is None or v == 0 else
                                         abs(self.uncertainty[k] / v))
                                     for k, v in self.best.items()},
            "correlation": {"names": [f.name for f in self.free]
                            + (["time_shift_s"] if self.time_shift_s is not None else []),
                            "matrix": self.correlation},
            "rms_m": self.rms_m, "noise_m": self.noise_m, "cost": self.cost,
            "time_shift_s": self.time_shift_s, "time_shift_sigma_s": self.time_shift_sigma_s,
            "identifiable": self.identifiable, "warnings": self.warnings,
            "sensitivity": self.sensitivity, "singular_values": self.singular_values,
            "n_simulations": self.n_simulations, "n_read_back": self.n_read_back,
            "n_points": self.n_points, "wall_s": self.wall_s, "options": self.options,
            "starts": self.starts, "profile": self.profile,
            "track": None if tr is None else {
                "source": tr.source, "samples": int(tr.t.size), "t0_s": float(tr.t[0]),
                "t1_s": float(tr.t[-1]), "top_view": tr.top_view, "dropped_rows": tr.dropped},
        }
        return _strict(data)

    def summary(self) -> list[str]:
        """Human-readable lines: the parameters with their 1σ, the misfit, the warnings."""
        lines = [f"fit of {self.base} to {self.track.t.size if self.track else '?'} samples"
                 f"{' (top view)' if self.track is not None and self.track.top_view else ''}: "
                 f"RMS misfit {self.rms_m * 1e3:.4g} mm, noise s = {self.noise_m * 1e3:.4g} mm; "
                 f"{self.n_simulations} simulations ({self.n_read_back} read back) in "
                 f"{self.wall_s:.1f} s"]
        for f in self.free:
            v, s = self.best[f.name], self.uncertainty[f.name]
            sig = "not determined" if s is None else f"± {s:.3g} ({100 * abs(s / v):.2g} %)" \
                if v else f"± {s:.3g}"
            flag = "" if self.identifiable.get(f.name, False) else "   NOT IDENTIFIED"
            lines.append(f"  {f.name} = {v:.6g} {sig}{flag}")
        for name, sides in (self.profile or {}).items():
            if sides:
                lines.append(f"  profile of {name} at ±2σ: misfit rise " + " / ".join(
                    f"{sides[k]['ratio']:.3g}" for k in ("minus", "plus") if sides[k])
                    + " x the linearised one")
        if self.time_shift_s is not None:
            s = self.time_shift_sigma_s
            lines.append(f"  time shift = {self.time_shift_s:.1f} s"
                         + ("" if s is None else f" ± {s:.3g} s"))
        names = [f.name for f in self.free] + (["shift"] if self.time_shift_s is not None else [])
        strong = [(names[i], names[j], self.correlation[i][j]) for i in range(len(names))
                  for j in range(i + 1, len(names))
                  if self.correlation[i][j] is not None and abs(self.correlation[i][j]) > 0.9]
        for a, b, c in strong:
            lines.append(f"  correlation {a} / {b}: {c:+.3f}")
        lines += [f"warning: {w}" for w in self.warnings]
        return lines


def _strict(o):
    """Plain JSON values, ``None`` for NaN and infinities (``allow_nan=False`` safe)."""
    if isinstance(o, dict):
        return {str(k): _strict(v) for k, v in o.items()}
    if isinstance(o, (list, tuple, np.ndarray)):
        return [_strict(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def _base(base, fixed: Mapping[str, Any]):
    """``(params, events, n_elements, name)`` of a scenario name or a ShootParams."""
    from .. import scenarios as S

    try:
        if isinstance(base, ShootParams):
            return base.replace(**fixed), (), 64, "params"
        if isinstance(base, str):
            sc = S.scenario(base)
            return sc.params(**fixed), sc.events, sc.n_elements, sc.name
    except ValueError as exc:
        raise FitError(" ".join(str(exc).split())) from None
    raise FitError(f"base must be a scenario name or a ShootParams, got {base!r}")


def _events(events, duration: float) -> list:
    out = []
    for e in events:
        if e.time >= duration:
            continue
        lights = None if e.lights is None else {k: np.asarray(v).tolist()
                                                for k, v in e.lights.items()}
        out.append([float(e.time), {k: _json_default(v) if isinstance(v, (tuple, np.generic))
                                    else v for k, v in e.changes.items()}, lights])
    return out


def fit(track: Track, base, free, *, fixed: Mapping[str, Any] | None = None,
        hours: float | None = None, n_elements: int | None = None,
        time_shift: tuple[float, float] | None = None, loss: str = "linear",
        f_scale: float | None = None, design: str = "sobol", n_global: int | None = None,
        n_starts: int = 2, seed: int = 0, diff_step: float = 1e-3, max_nfev: int = 30,
        x_scale: float | str = 1.0, speculative: bool = True, profile: bool = False,
        client=None,
        scheduler: str | None = None, workers: int | None = None, out=None,
        progress: Callable[[int, int], None] | None = None,
        note: Callable[[str], None] | None = None) -> FitResult:
    """Fit the ``free`` parameters of ``base`` (a scenario name with its events, or a
    :class:`ShootParams`; ``fixed`` overrides) to ``track``.

    ``free``: ``{name: (low, high[, log])}``, :class:`Free` items or ``"NAME=LOW:HIGH[:log]"``
    strings. ``hours``: fit the first ``hours`` of the track only. ``time_shift``: ``(low,
    high)`` s of a fitted shift (model time = track time + shift). ``loss``/``f_scale``: see
    :data:`LOSSES`. ``design``: ``sobol`` or ``lhs``, ``n_global`` points (default 8 per free
    parameter, a power of 2 for Sobol); ``n_starts`` local polishes from the best of them, each
    at most ``max_nfev`` evaluations with Jacobian steps ``diff_step`` on the unit axes;
    ``speculative``: simulate a trial point's Jacobian points with it, in parallel (one round of
    tasks per accepted step instead of two; the probes of a rejected step are wasted);
    ``x_scale``: ``least_squares``' scale of the unit axes. ``profile``: also re-fit with each
    parameter held at ±2σ (:meth:`_Run.profile`; 2p small fits). ``client``/``scheduler``/``workers``: the engine (:func:`morphorod_core.sweep.engine`;
    ``scheduler="synchronous"`` runs in this process without Dask). ``out``: the directory of
    the resumable point store. ``progress(done, total)`` over the global design; ``note(text)``
    after each local polish. :class:`FitError` (a ``ValueError``) for bad input.
    """
    started = time.perf_counter()
    if not isinstance(track, Track):
        raise FitError(f"track must be a Track (read_track), got {type(track).__name__}")
    free = _as_free(free)
    fixed = dict(fixed or {})
    clash = [f.name for f in free if f.name in fixed]
    if clash:
        raise FitError(f"parameter '{clash[0]}' is both free and fixed")
    if loss not in LOSSES:
        raise FitError(f"unknown loss {loss!r}; one of {', '.join(LOSSES)}")
    f_scale = DEFAULT_F_SCALE if f_scale is None else float(f_scale)
    if not (math.isfinite(f_scale) and f_scale > 0):
        raise FitError(f"f_scale must be a positive length in m, got {f_scale!r}")
    if design not in ("sobol", "lhs"):
        raise FitError(f"unknown design {design!r}; sobol or lhs")
    if hours is not None:
        if not (math.isfinite(float(hours)) and hours > 0):
            raise FitError(f"hours must be a positive number, got {hours!r}")
        track = track.first_hours(float(hours))
    if time_shift is not None:
        lo, hi = (float(v) for v in time_shift)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise FitError(f"time shift range must be LOW < HIGH (s), got {lo:g}:{hi:g}")
        time_shift = (lo, hi)
    if not (isinstance(max_nfev, int) and max_nfev >= 1):
        raise FitError(f"max_nfev must be a positive integer, got {max_nfev!r}")
    if not (0 < diff_step < 0.5):
        raise FitError(f"diff_step must be in (0, 0.5) of the unit axis, got {diff_step!r}")
    params0, events, n0, name = _base(base, fixed)
    n_el = n0 if n_elements is None else int(n_elements)
    for f in free:  # the corners are valid parameter sets (cross-parameter rules too)
        for v in (f.low, f.high):
            try:
                _set(params0, f.name, v)
            except ValueError as exc:
                raise FitError(f"free parameter '{f.name}': {' '.join(str(exc).split())}") \
                    from None
    objective = _Objective(track, loss, f_scale, time_shift)
    sample = float(params0["time_step"])
    period_low = (next((f.low for f in free if f.name == "oscillator.period"), None)
                  or params0["oscillator.period"])
    if params0["oscillator.sensitivity"] > 0 or any(f.name == "oscillator.sensitivity"
                                                     for f in free):
        sample = min(sample, period_low / 16.0)  # a smooth interpolant of the loops
    # whole sample intervals: the steps are those of a `simulate` run sampled the same way
    duration = max(1, math.ceil(objective.t_end / sample - 1e-9)) * sample
    common = {"duration": duration, "n_elements": n_el, "sample_interval": sample,
              "events": _events(events, duration)}
    store = None
    if out is not None:
        store = Path(out) / "points"
        try:
            store.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FitError(f"{out}: cannot create the point store ({exc.strerror})") from None

    with contextlib.ExitStack() as stack:
        run = _Run(free, params0, common, objective,
                   _Points(stack, client, scheduler, workers, store), diff_step, speculative)
        ranked = run.design(design, n_global or max(8, 8 * len(free)), seed, progress)
        chosen: list[np.ndarray] = []  # the best design points, 5 % of the cube apart
        for _, u0 in ranked:
            if not any(np.max(np.abs(u0 - c)) < 0.05 for c in chosen):
                chosen.append(u0)
            if len(chosen) >= max(1, int(n_starts)):
                break
        starts = []
        for k, u0 in enumerate(chosen):
            starts.append(run.polish(k, u0, loss, f_scale, x_scale, max_nfev))
            if note:
                note(f"local polish {k + 1}/{len(chosen)}: RMS {starts[-1]['rms_m'] * 1e3:.4g} "
                     f"mm after {starts[-1]['nfev']} evaluations ({run.points.computed} "
                     "simulations so far)")
        c_best, x_best = min(((st["cost"], st["x"]) for st in starts), key=lambda cx: cx[0])
        if ranked[0][0] < c_best:  # the polish never loses the design's best
            c_best, x_best = ranked[0]
        J = run.jacobian(x_best, start=-1)  # uncertainty and identifiability at the optimum
        model_best, r = run.evaluate([x_best], ["final"], -1)[0]
        stats = _uncertainty(free, x_best, J, r, time_shift)
        profiles = None
        if profile:
            profiles = {}
            for j, f in enumerate(free):
                sigma = stats["sigma"][f.name]
                if sigma is None or not sigma > 0:
                    profiles[f.name] = None
                    continue
                profiles[f.name] = run.profile(j, x_best, sigma / f.derivative(x_best[j]),
                                               float(r @ r), stats["noise"] ** 2, max_nfev)
                for side in profiles[f.name].values():
                    if side is not None and not PROFILE_RANGE[0] <= side["ratio"] \
                            <= PROFILE_RANGE[1]:
                        stats["warnings"].append(
                            f"{f.name}: at {side['value']:.4g} (2σ) the misfit rises "
                            f"{side['ratio']:.2g} times the linearised prediction: its σ is "
                            "only indicative, the misfit is far from quadratic there")
                        break
            if note:
                note(f"profiles: {run.points.computed} simulations so far")

    best = {f.name: f.value(float(x_best[j])) for j, f in enumerate(free)}
    full = params0
    for f in free:
        full = _set(full, f.name, best[f.name])
    options = {"hours": hours, "n_elements": n_el, "time_shift": None if time_shift is None
               else list(time_shift), "loss": loss, "f_scale_m": f_scale, "design": design,
               "n_global": run.n_design, "n_starts": len(chosen), "seed": seed,
               "diff_step": diff_step, "max_nfev": max_nfev, "speculative": speculative,
               "profile": profile,
               "sample_interval_s": sample, "duration_s": duration}
    for st in starts:
        del st["x"]
    return FitResult(
        base=name, free=free, fixed={k: _json_default(v) if isinstance(v, tuple) else v
                                     for k, v in fixed.items()},
        best=best, uncertainty=stats["sigma"], correlation=stats["correlation"],
        rms_m=objective.rms(r), noise_m=stats["noise"], cost=objective.cost(r),
        time_shift_s=None if time_shift is None else run.shift(x_best),
        time_shift_sigma_s=stats["shift_sigma"], identifiable=stats["identifiable"],
        warnings=stats["warnings"], sensitivity=stats["sensitivity"],
        singular_values=stats["singular_values"], n_simulations=run.points.computed,
        n_read_back=run.points.read_back, n_points=len(run.rows),
        wall_s=time.perf_counter() - started, options=options, starts=starts, points=run.rows,
        track=track, model_t=None if model_best is None else model_best.t,
        model_tips=None if model_best is None else model_best.tips, params=full,
        profile=profiles)


class _Run:
    """One fit in progress: points of the unit cube to simulation tasks, residuals and
    Jacobians, the global design and the local polishes, and the rows of ``fit.csv`` (one per
    point and stage: the design, each polish, the final check)."""

    INVALID = {"status": "invalid", "error": "parameters rejected", "t": [], "tips": []}

    def __init__(self, free, params0, common, objective: _Objective, points: _Points,
                 diff_step: float, speculative: bool):
        self.free, self.params0, self.common = free, params0, common
        self.objective, self.points = objective, points
        self.diff_step, self.speculative = diff_step, speculative
        self.p = len(free)
        self.shift_range = objective.shift
        self.n_x = self.p + int(self.shift_range is not None)
        self.rows: list[dict] = []
        self.n_design = 0
        self._seen: set = set()

    # points ------------------------------------------------------------------------------------
    def task(self, u: np.ndarray) -> dict | None:
        """The simulation of unit point ``u``; ``None`` if its parameters are rejected."""
        try:
            q = self.params0
            for f, ui in zip(self.free, u[:self.p]):
                q = _set(q, f.name, f.value(float(np.clip(ui, 0.0, 1.0))))
        except ValueError:
            return None
        return {"params": {k: _json_default(v) if isinstance(v, tuple) else v
                           for k, v in q.items()}, **self.common}

    def shift(self, u) -> float:
        if self.shift_range is None:
            return 0.0
        lo, hi = self.shift_range
        return lo + float(u[self.p]) * (hi - lo)

    def _results(self, us, progress=None):
        tasks = [self.task(u) for u in us]
        got = iter(self.points.run([t for t in tasks if t is not None], progress))
        return [(self.INVALID, False) if t is None else next(got) for t in tasks]

    def _record(self, stage: str, start: int, u, result, computed: bool, r) -> None:
        key = (stage == "profile", start, u.tobytes())
        if key in self._seen:
            return
        self._seen.add(key)
        ok = result["status"] == "ok"
        row = {"stage": stage, "start": start}
        row.update({f.name: f.value(float(np.clip(ui, 0, 1)))
                    for f, ui in zip(self.free, u[:self.p])})
        if self.shift_range is not None:
            row["time_shift_s"] = self.shift(u)
        row.update(rms_m=self.objective.rms(r) if ok else math.nan,
                   cost=self.objective.cost(r) if ok else math.nan, status=result["status"],
                   computed=computed, error=" ".join(str(result.get("error", "")).split()))
        self.rows.append(row)

    def evaluate(self, us: Sequence[np.ndarray], stages: Sequence[str], start: int):
        """``[(model or None, residuals), ...]`` of the unit points ``us`` (with their shifts),
        simulated as one batch."""
        out = []
        for u, stage, (result, computed) in zip(us, stages, self._results(us)):
            model = _Model(result) if result["status"] in ("ok", "stopped") else None
            r = self.objective.residuals(model, self.shift(u)) if model is not None \
                else np.full(self.objective.size, PENALTY_M)
            self._record(stage, start, u, result, computed, r)
            out.append((model, r))
        return out

    # the global stage ---------------------------------------------------------------------------
    def design(self, kind: str, n: int, seed: int, progress) -> list[tuple[float, np.ndarray]]:
        """Simulate a scrambled Sobol (``kind="sobol"``, ``n`` rounded up to a power of 2) or
        Latin-hypercube design as one batch; ``[(cost, u), ...]`` of the points that cover the
        track, best first (with a free shift, each point's best shift appended to ``u``)."""
        from scipy.stats import qmc

        if kind == "sobol":
            m = max(1, math.ceil(math.log2(n)))
            u_design = qmc.Sobol(d=self.p, scramble=True, seed=seed).random_base2(m)
        else:
            u_design = qmc.LatinHypercube(d=self.p, seed=seed).random(n)
        self.n_design = len(u_design)
        ranked = []
        for u, (result, computed) in zip(u_design, self._results(list(u_design), progress)):
            model = _Model(result) if result["status"] == "ok" else None
            covered = model is not None and model.covers(self.objective.t_end)
            s = self.objective.best_shift(model) if covered else 0.0
            if self.shift_range is not None:
                lo, hi = self.shift_range
                u = np.append(u, (s - lo) / (hi - lo))
            r = self.objective.residuals(model, s) if covered \
                else np.full(self.objective.size, PENALTY_M)
            self._record("global", -1, u, result, computed, r)
            if covered:
                ranked.append((self.objective.cost(r), u))
        if not ranked:
            errors = sorted({row["error"] for row in self.rows if row["error"]})
            raise FitError(f"no point of the global design could be simulated over the track "
                           f"({'; '.join(errors[:2]) or 'every run stopped early'})")
        return sorted(ranked, key=lambda cu: cu[0])

    # the local stage ----------------------------------------------------------------------------
    def _probes(self, u: np.ndarray, held: int | None = None):
        """Forward-difference points of the free parameters (backward at the upper bound),
        but for the ``held`` one."""
        steps, probes = [], []
        for j in range(self.p):
            if j == held:
                continue
            h = self.diff_step if u[j] + self.diff_step <= 1.0 else -self.diff_step
            v = u.copy()
            v[j] += h
            steps.append((j, h))
            probes.append(v)
        return steps, probes

    def residuals(self, u, start: int, stage: str = "local", held: int | None = None):
        u = np.asarray(u, float)
        if self.speculative:  # the Jacobian's points alongside, in the same batch
            probes = self._probes(u, held)[1]
            probe_stage = "jacobian" if stage == "local" else stage
            return self.evaluate([u, *probes], [stage] + [probe_stage] * len(probes),
                                 start)[0][1]
        return self.evaluate([u], [stage], start)[0][1]

    def jacobian(self, u, start: int, held: int | None = None,
                 stage: str = "jacobian") -> np.ndarray:
        """d residuals / d u: the free parameters' columns from parallel simulations, the
        shift's from the model's tip velocity (the ``held`` parameter's column zero)."""
        u = np.asarray(u, float)
        steps, probes = self._probes(u, held)
        (model0, r0), *rest = self.evaluate([u, *probes], [stage] * (len(probes) + 1), start)
        J = np.zeros((r0.size, self.n_x))
        for (j, h), (_, rj) in zip(steps, rest):
            J[:, j] = (rj - r0) / h
        if self.shift_range is not None and held != self.p:
            lo, hi = self.shift_range
            J[:, self.p] = 0.0 if model0 is None else \
                self.objective.shift_column(model0, self.shift(u)) * (hi - lo)
        return J

    def polish(self, k: int, u0: np.ndarray, loss: str, f_scale: float, x_scale,
               max_nfev: int) -> dict:
        """``least_squares`` from ``u0`` on the unit cube; a summary with the end point ``x``."""
        from scipy.optimize import least_squares

        res = least_squares(lambda u: self.residuals(u, k), u0,
                            jac=lambda u: self.jacobian(u, k), bounds=(0.0, 1.0),
                            method="trf", loss=loss, f_scale=f_scale, x_scale=x_scale,
                            max_nfev=max_nfev, xtol=1e-6, ftol=1e-8, gtol=1e-8)
        r = self.residuals(res.x, k)
        return {"start": k, "from": self.named(u0), "to": self.named(res.x),
                "cost": self.objective.cost(r), "rms_m": self.objective.rms(r),
                "nfev": int(res.nfev), "njev": int(res.njev or 0), "status": int(res.status),
                "message": str(res.message), "x": res.x}

    def profile(self, j: int, x: np.ndarray, sigma_u: float, ssr: float, s2: float,
                max_nfev: int) -> dict:
        """Free parameter ``j`` held at its optimum ±2σ (clipped to its range), the others
        re-fitted (least squares, from the optimum): the rise of Σr² over the linearised
        prediction (δ/σ)² s², 1 where the quadratic model of the misfit holds."""
        from scipy.optimize import least_squares

        f = self.free[j]
        others = [i for i in range(self.n_x) if i != j]
        out = {}
        for side, sign in (("minus", -1.0), ("plus", 1.0)):
            uj = float(np.clip(x[j] + sign * 2.0 * sigma_u, 0.0, 1.0))
            if abs(uj - x[j]) < 0.5 * sigma_u:  # against its bound: no room for a profile
                out[side] = None
                continue

            def full(v, uj=uj):
                u = x.copy()
                u[others] = v
                u[j] = uj
                return u

            v = x[others]
            if others:
                res = least_squares(
                    lambda v: self.residuals(full(v), j, "profile", held=j), v,
                    jac=lambda v: self.jacobian(full(v), j, j, "profile")[:, others],
                    bounds=(0.0, 1.0), method="trf", max_nfev=max_nfev, xtol=1e-6)
                v = res.x
            r = self.residuals(full(v), j, "profile", held=j)
            delta = (uj - x[j]) / sigma_u
            out[side] = {"value": f.value(uj), "ratio": float((float(r @ r) - ssr)
                                                               / (delta * delta * s2))}
        return out

    def named(self, u) -> dict:
        d = {f.name: f.value(float(np.clip(u[j], 0, 1))) for j, f in enumerate(self.free)}
        if self.shift_range is not None:
            d["time_shift_s"] = self.shift(u)
        return d


def _uncertainty(free, x, J, r, time_shift=None) -> dict:
    """1σ, correlations, identifiability from the Jacobian ``J`` (unit axes; a last column for
    the time shift over its range ``time_shift``, if given) and the residuals ``r`` at ``x``."""
    p = len(free)
    n_x = J.shape[1]
    shifted = time_shift is not None
    names = [f.name for f in free] + (["time_shift_s"] if shifted else [])
    dof = max(1, r.size - n_x)
    s2 = float((r * r).sum() / dof)
    # carry the unit axes to SI: d value / d u on the diagonal
    scale = np.array([f.derivative(float(x[j])) for j, f in enumerate(free)]
                     + ([time_shift[1] - time_shift[0]] if shifted else []))
    norms = np.linalg.norm(J, axis=0)
    warnings: list[str] = []
    flagged: set[str] = set()
    dead = [names[j] for j in range(n_x) if not norms[j] > 0]
    if dead:
        flagged.update(dead)
        warnings.append(f"{', '.join(dead)}: no effect on the track (zero sensitivity); "
                        "not identified")
    live = norms > 0
    Jn = np.where(live, J / np.where(live, norms, 1.0), 0.0)
    sv = np.linalg.svd(Jn, compute_uv=False) if n_x else np.zeros(0)
    _, S, Vt = np.linalg.svd(J, full_matrices=False)
    cutoff = S.max() * 1e-10 if S.size and S.max() > 0 else 0.0
    inv = np.where(S > cutoff, 1.0 / np.where(S > cutoff, S, 1.0) ** 2, 0.0)
    cov_u = (Vt.T * inv) @ Vt * s2
    singular = S <= cutoff
    cov = cov_u * np.outer(scale, scale)
    sigma = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    if singular.any():  # an exactly null direction: its parameters are not determined
        null = np.abs(Vt[singular]).max(axis=0) >= NULL_COMPONENT
        sigma = np.where(null, math.nan, sigma)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sigma, sigma)
    np.fill_diagonal(corr, 1.0)
    # near-null directions of the column-normalised Jacobian
    if n_x and sv.size and sv.max() > 0:
        _, Sn, Vn = np.linalg.svd(Jn, full_matrices=False)
        for k in np.flatnonzero(Sn < NULL_RATIO * Sn.max()):
            who = [names[j] for j in np.flatnonzero(np.abs(Vn[k]) >= NULL_COMPONENT)
                   if names[j] not in dead]
            if who:
                flagged.update(who)
                warnings.append(f"{' and '.join(who)}: a near-null direction of the Jacobian "
                                f"(singular value {Sn[k] / Sn.max():.1e} of the largest): the "
                                "track constrains only a combination of them")
    values = [f.value(float(x[j])) for j, f in enumerate(free)] + \
        ([time_shift[0] + x[p] * (time_shift[1] - time_shift[0])] if shifted else [])
    for j, nm in enumerate(names[:p]):
        v, s = values[j], sigma[j]
        rel = abs(s / v) if v else math.inf
        if not math.isfinite(s) or rel > MAX_RELATIVE_UNCERTAINTY:
            if nm not in flagged:
                warnings.append(f"{nm}: relative uncertainty "
                                f"{'undetermined' if not math.isfinite(s) else f'{rel:.2g}'}: "
                                "not identified by this track")
            flagged.add(nm)
        f = free[j]
        if min(x[j], 1 - x[j]) < 1e-3:
            warnings.append(f"{nm} = {v:.4g} is at its bound ({f.low:g}:{f.high:g}): widen the "
                            "range; its uncertainty is that of a constrained estimate")
    return {"sigma": {names[j]: (float(sigma[j]) if math.isfinite(sigma[j]) else None)
                      for j in range(p)},
            "shift_sigma": (float(sigma[p]) if shifted and math.isfinite(sigma[p]) else None),
            "correlation": [[float(c) if math.isfinite(c) else None for c in row] for row in corr],
            "noise": math.sqrt(s2),
            "identifiable": {nm: nm not in flagged for nm in names[:p]},
            "sensitivity": {names[j]: float(norms[j]) for j in range(n_x)},
            "singular_values": [float(v) for v in sv],
            "warnings": warnings}


# ------------------------------------------------------------------------------------------------
# outputs
# ------------------------------------------------------------------------------------------------
def write_fit(result: FitResult, out, figure: bool = True) -> list[str]:
    """Write ``fit.json`` (strict JSON), ``fit.csv`` (every evaluated point) and ``fit.png``
    (measured and fitted tracks, misfit landscape) into ``out``; returns the file names."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = result.to_dict()
    (out / "fit.json").write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
    columns = ["stage", "start", *[f.name for f in result.free]]
    if result.time_shift_s is not None:
        columns.append("time_shift_s")
    columns += ["rms_m", "cost", "status", "computed", "error"]
    with open(out / "fit.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, columns, extrasaction="ignore")
        w.writeheader()
        for row in result.points:
            w.writerow({k: (f"{v:.10g}" if isinstance(v, float) else v) for k, v in row.items()})
    files = ["fit.json", "fit.csv"]
    if figure and result.model_t is not None:
        from .figures import fit_figure

        fit_figure(result, out / "fit.png")
        files.append("fit.png")
    return files
