"""Tip-orbit metrics for the scenarios of docs/model.md §9 (used by the tests, the CLI and the docs).

Every function takes plain numpy arrays: sample times ``t`` (s, increasing) and tip positions
``tips`` of shape ``(n, 3)`` (world frame, z up; only the horizontal projection ``(x, y)`` is
used) or already-projected ``(n, 2)`` arrays. Nothing here runs a simulation.

* amplitude: :func:`horizontal_offset`, :func:`envelope` (running maximum of the offset over one
  period), :func:`growth_rate` (slope of the log-envelope: the linear growth rate Re λ);
* timing: :func:`zero_crossings`, :func:`period` (mean spacing of the upward zero crossings of the
  principal component), :func:`periodogram`, :func:`spectral_peaks` (Hann window, zero padding,
  parabolic refinement of the log power), :func:`dominant_frequency`, :func:`frequency_track`;
* shape: :func:`axis_ratio` (minor/major axis from the principal components), :func:`winding_sense`
  (the sense in which the tip goes round the orbit's centre: +1 counter-clockwise seen from above,
  z up; -1 clockwise; 0 a line), :func:`classify_trochoid` (epi- or hypo-trochoid from the signs of
  the two leading components of the complex spectrum of ``x + iy``);
* whole periods: :func:`orbit` measures amplitude, axis ratio and sense over the last whole
  periods of a window (so that they do not depend on where the window starts and ends) and says
  which window it used; :func:`orbit_summary` does so for the last cycles of a run, and
  :func:`period_amplitudes` gives the amplitude of each period (for growth rates).

Conventions: frequencies in Hz (1/s). For a complex spectrum (``x + iy``) a positive frequency is
a counter-clockwise rotation seen from above (+z), a negative one clockwise; a planar (pendular)
motion has equal peaks at ``±f``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

__all__ = [
    "Peak", "Trochoid", "horizontal", "select", "uniform", "horizontal_offset", "envelope",
    "growth_rate", "zero_crossings", "period", "periodogram", "spectral_peaks",
    "dominant_frequency", "component_amplitude", "frequency_track", "axis_ratio",
    "winding_sense", "classify_trochoid", "orbit_summary", "damped_modes", "oscillation_rate",
    "Orbit", "orbit", "window_period", "period_amplitudes", "amplitude_rate",
]


# ------------------------------------------------------------------------------------------------
# input handling
# ------------------------------------------------------------------------------------------------
def horizontal(tips) -> np.ndarray:
    """The horizontal projection ``(n, 2)`` of tip positions ``(n, 2)`` or ``(n, 3)``."""
    a = np.asarray(tips, dtype=float)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ValueError(f"tip positions must have shape (n, 2) or (n, 3), got {a.shape}")
    return a[:, :2]


def _times(t, n: int) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.shape != (n,):
        raise ValueError(f"times must have shape ({n},), got {t.shape}")
    if n > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("times must be strictly increasing")
    return t


def select(t, data, start: float | None = None, stop: float | None = None):
    """The samples with ``start <= t <= stop`` (either bound optional): ``(t, data)``."""
    t = np.asarray(t, dtype=float)
    data = np.asarray(data)
    keep = np.ones(t.shape, bool)
    if start is not None:
        keep &= t >= start
    if stop is not None:
        keep &= t <= stop
    return t[keep], data[keep]


def uniform(t, data):
    """``(t, data)`` on a uniform grid with the same number of samples (linear interpolation).

    Returned unchanged if the sampling is already uniform to 1e-6 relative.
    """
    t = np.asarray(t, dtype=float)
    data = np.asarray(data, dtype=float)
    _times(t, data.shape[0])
    if t.size < 3:
        return t, data
    dt = np.diff(t)
    if np.ptp(dt) <= 1e-6 * dt.mean():
        return t, data
    grid = np.linspace(t[0], t[-1], t.size)
    flat = data.reshape(t.size, -1)
    out = np.stack([np.interp(grid, t, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return grid, out.reshape(data.shape)


# ------------------------------------------------------------------------------------------------
# amplitude
# ------------------------------------------------------------------------------------------------
def horizontal_offset(tips, centre=(0.0, 0.0)) -> np.ndarray:
    """Horizontal distance (m) of the tip from ``centre`` (default: the vertical through the base)."""
    xy = horizontal(tips)
    return np.hypot(xy[:, 0] - centre[0], xy[:, 1] - centre[1])


def envelope(t, values, width: float):
    """Running maximum of ``values`` over windows of duration ``width`` (s): ``(t_mid, env)``.

    With ``width`` one period of the oscillation, this is the amplitude envelope of a pendular or
    circular orbit (the offset of a pendular orbit passes through 0 twice a period).
    """
    t, v = uniform(t, np.asarray(values, dtype=float))
    if t.size < 2:
        raise ValueError("need at least two samples")
    n = int(round(width / (t[1] - t[0]))) + 1
    if not 2 <= n <= t.size:
        raise ValueError(f"window of {width:g} s does not fit the {t[-1] - t[0]:g} s record "
                         f"sampled every {t[1] - t[0]:g} s")
    env = sliding_window_view(v, n).max(axis=1)
    mid = sliding_window_view(t, n).mean(axis=1)
    return mid, env


def growth_rate(t, tips, width: float, start: float | None = None, stop: float | None = None,
                centre=(0.0, 0.0)) -> float:
    """Exponential growth rate (1/s) of the horizontal tip offset: least-squares slope of
    ``log(envelope)`` over ``[start, stop]`` (windows of ``width`` s, about one period).

    In the linear regime it estimates Re λ of the leading pair (docs/model.md §10); negative = decaying.
    """
    t = _times(t, np.asarray(tips).shape[0])
    mid, env = envelope(t, horizontal_offset(tips, centre), width)
    mid, env = select(mid, env, start, stop)
    if mid.size < 2 or np.any(env <= 0):
        raise ValueError("the envelope needs at least two positive samples in the interval")
    return float(np.polyfit(mid, np.log(env), 1)[0])


# ------------------------------------------------------------------------------------------------
# timing
# ------------------------------------------------------------------------------------------------
def _principal(xy: np.ndarray) -> np.ndarray:
    """Projection of the centred horizontal positions on their major principal axis."""
    c = xy - xy.mean(axis=0)
    w, v = np.linalg.eigh(c.T @ c)
    return c @ v[:, -1]


def zero_crossings(t, signal) -> np.ndarray:
    """Times of the upward zero crossings of ``signal - mean(signal)``, linearly interpolated."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(signal, dtype=float)
    x = x - x.mean()
    i = np.nonzero((x[:-1] < 0.0) & (x[1:] >= 0.0))[0]
    frac = -x[i] / (x[i + 1] - x[i])
    return t[i] + frac * (t[i + 1] - t[i])


def period(t, tips) -> float:
    """Mean period (s) from the upward zero crossings of the major principal component of the
    horizontal orbit (``nan`` with fewer than two crossings)."""
    xy = horizontal(tips)
    t = _times(t, xy.shape[0])
    z = zero_crossings(t, _principal(xy))
    if z.size < 2:
        return math.nan
    return float((z[-1] - z[0]) / (z.size - 1))


def periodogram(t, tips, complex_: bool = True, pad: int = 8):
    """Hann-windowed periodogram ``(f, P)`` of the horizontal tip motion (mean removed).

    ``complex_=True``: spectrum of ``x + iy`` over signed frequencies (sorted, Hz), whose sign is
    the sense of rotation; ``False``: the sum of the one-sided spectra of ``x`` and ``y``.
    ``pad`` is the zero-padding factor (interpolates the spectrum, no extra resolution).
    """
    xy = horizontal(tips)
    t, xy = uniform(_times(t, xy.shape[0]), xy)
    n = t.size
    if n < 8:
        raise ValueError("need at least 8 samples for a spectrum")
    dt = t[1] - t[0]
    w = np.hanning(n)
    m = int(pad) * n
    c = xy - xy.mean(axis=0)
    if complex_:
        z = (c[:, 0] + 1j * c[:, 1]) * w
        F = np.fft.fftshift(np.fft.fft(z, m))
        f = np.fft.fftshift(np.fft.fftfreq(m, dt))
        P = np.abs(F) ** 2
    else:
        F = np.fft.rfft(c * w[:, None], m, axis=0)
        f = np.fft.rfftfreq(m, dt)
        P = (np.abs(F) ** 2).sum(axis=1)
    # normalized so that A e^{2πi f t} (complex) or A cos(2π f t) (real) peaks at ≈ A²
    return f, P * ((1.0 if complex_ else 2.0) / w.sum()) ** 2


@dataclass(frozen=True)
class Peak:
    """A spectral peak: ``frequency`` (Hz; signed for complex spectra), ``power`` (≈ amplitude²,
    m²) and ``relative`` power (to the strongest peak)."""

    frequency: float
    power: float
    relative: float

    @property
    def period(self) -> float:
        return 1.0 / abs(self.frequency) if self.frequency else math.inf

    @property
    def amplitude(self) -> float:
        return math.sqrt(self.power)


def spectral_peaks(t, tips, n: int = 2, complex_: bool = True, separation: float = 0.15,
                   fmin: float = 0.0, pad: int = 8) -> list[Peak]:
    """The ``n`` strongest local maxima of the periodogram, strongest first.

    Peaks whose ``|f|`` is within ``separation`` (relative) of a stronger peak's ``|f|`` with the
    same sign are skipped (side lobes, slow amplitude modulation), as are ``|f| <= fmin`` (Hz) and
    the zero frequency. Frequencies are refined by a parabola through the log power at the three
    samples around each maximum.
    """
    f, P = periodogram(t, tips, complex_, pad)
    logp = np.log(np.maximum(P, P.max() * 1e-300))
    i = np.nonzero((P[1:-1] > P[:-2]) & (P[1:-1] >= P[2:]))[0] + 1
    i = i[np.abs(f[i]) > fmin]
    i = i[np.argsort(-P[i])]
    df = f[1] - f[0]
    picked: list[Peak] = []
    for k in i:
        a, b, c = logp[k - 1], logp[k], logp[k + 1]
        denom = a - 2 * b + c
        shift = 0.5 * (a - c) / denom if denom < 0 else 0.0
        freq = float(f[k] + shift * df)
        power = float(np.exp(b - 0.25 * (a - c) * shift))
        if abs(freq) <= max(fmin, 0.5 * df * int(pad)):
            continue
        if any(np.sign(p.frequency) == np.sign(freq)
               and abs(abs(freq) - abs(p.frequency)) <= separation * abs(p.frequency)
               for p in picked):
            continue
        picked.append(Peak(freq, power, 0.0))
        if len(picked) == n:
            break
    top = picked[0].power if picked else 1.0
    return [Peak(p.frequency, p.power, p.power / top) for p in picked]


def dominant_frequency(t, tips, complex_: bool = False) -> float:
    """Frequency (Hz) of the strongest spectral peak (signed if ``complex_``)."""
    peaks = spectral_peaks(t, tips, 1, complex_)
    return peaks[0].frequency if peaks else math.nan


def component_amplitude(t, tips, frequency: float) -> float:
    """Amplitude (m) of the rotating component ``A e^{2πi f t}`` of ``x + iy`` at the signed
    ``frequency`` (Hz): least squares over the record, jointly with the other sense ``-f``."""
    xy = horizontal(tips)
    t = _times(t, xy.shape[0])
    z = (xy[:, 0] - xy[:, 0].mean()) + 1j * (xy[:, 1] - xy[:, 1].mean())
    basis = np.stack([np.exp(2j * np.pi * frequency * t), np.exp(-2j * np.pi * frequency * t),
                      np.ones_like(t)], axis=1)
    coef = np.linalg.lstsq(basis, z, rcond=None)[0]
    return float(abs(coef[0]))


def frequency_track(t, tips, width: float, step: float | None = None, complex_: bool = False):
    """Dominant frequency (Hz) in sliding windows of ``width`` s every ``step`` s (default
    ``width/4``): ``(t_centre, f)``; shows e.g. the oscillator-to-flutter handover of §9."""
    xy = horizontal(tips)
    t, xy = uniform(_times(t, xy.shape[0]), xy)
    step = width / 4.0 if step is None else step
    centres, freqs = [], []
    start = t[0]
    while start + width <= t[-1] + 1e-9 * width:
        tw, w = select(t, xy, start, start + width)
        centres.append(start + 0.5 * width)
        freqs.append(dominant_frequency(tw, w, complex_))
        start += step
    return np.array(centres), np.array(freqs)


# ------------------------------------------------------------------------------------------------
# orbit shape
# ------------------------------------------------------------------------------------------------
def axis_ratio(tips) -> float:
    """Minor/major axis ratio of the horizontal orbit: ``sqrt(λmin/λmax)`` of the covariance of
    the positions (PCA). 0 for a pendular (straight-line) orbit, 1 for a circle."""
    xy = horizontal(tips)
    c = xy - xy.mean(axis=0)
    ev = np.linalg.eigvalsh(c.T @ c / max(len(c), 1))
    if ev[1] <= 0:
        return math.nan
    return float(math.sqrt(max(ev[0], 0.0) / ev[1]))


def winding_sense(tips, tol: float = 1e-3) -> int:
    """The sense in which the tip goes round the centre (mean) of its horizontal orbit, seen from
    above with z up: +1 counter-clockwise, -1 clockwise, 0 if it does not go round.

    Definition: the sign of the net angle swept about the centre (the winding number), counted
    only if it is at least half a turn; 0 for a line (minor/major axis below ``tol``: a pendular
    orbit passes through its centre and has no sense). For two rotating components (a trochoid)
    the sense is that of the larger one (the one with the larger spectral peak), whose circle the
    smaller one's loops ride on.
    """
    xy = horizontal(tips)
    if len(xy) < 3:
        return 0
    ratio = axis_ratio(xy)
    if not math.isfinite(ratio) or ratio < tol:
        return 0
    c = xy - xy.mean(axis=0)
    z = c[:, 0] + 1j * c[:, 1]
    z = z[np.abs(z) > 0]
    turns = float(np.angle(z[1:] / z[:-1]).sum()) / (2.0 * math.pi)
    return 0 if abs(turns) < 0.5 else int(np.sign(turns))


@dataclass(frozen=True)
class Trochoid:
    """Two rotating components ``z ≈ A1 e^{2πi f1 t} + A2 e^{2πi f2 t}`` of the tip projection.

    ``kind`` is ``'epitrochoid'`` when both turn the same way (signs of f1, f2 agree),
    ``'hypotrochoid'`` when they turn opposite ways, ``'pendular'`` when the second component is
    the mirror image of the first (same |f|: a planar orbit), ``'single'`` when the second peak
    is weaker than ``threshold`` (relative power): a plain circle or ellipse.
    """

    kind: str
    peaks: tuple

    @property
    def frequencies(self) -> tuple:
        return tuple(p.frequency for p in self.peaks)

    @property
    def amplitude_ratio(self) -> float:
        return self.peaks[1].amplitude / self.peaks[0].amplitude if len(self.peaks) > 1 else 0.0


def classify_trochoid(t, tips, threshold: float = 1e-3, separation: float = 0.15) -> Trochoid:
    """Epi-/hypo-trochoid from the complex spectrum of ``x + iy`` (see :class:`Trochoid`)."""
    peaks = spectral_peaks(t, tips, 2, True, separation)
    if len(peaks) < 2 or peaks[1].relative < threshold:
        return Trochoid("single", tuple(peaks[:1]))
    f1, f2 = peaks[0].frequency, peaks[1].frequency
    if abs(abs(f1) - abs(f2)) <= separation * abs(f1):
        kind = "pendular"
    elif np.sign(f1) == np.sign(f2):
        kind = "epitrochoid"
    else:
        kind = "hypotrochoid"
    return Trochoid(kind, tuple(peaks))


def orbit_summary(t, tips, cycles: float = 4.0) -> dict:
    """Metrics of the last ``cycles`` whole periods of the record (for the CLI and the docs).

    The period is that of the second half of the run (:func:`period`; ``nan``: no oscillation
    there, and then the other metrics are over that second half and ``pattern`` is ``'none'``);
    ``window_h`` and ``periods`` say over which samples the metrics were taken (:func:`orbit`).
    """
    xy = horizontal(tips)
    t = _times(t, xy.shape[0])
    out: dict = {"duration_h": float((t[-1] - t[0]) / 3600.0)}
    t2, w2 = select(t, xy, t[0] + 0.5 * (t[-1] - t[0]))
    T = period(t2, w2) if t2.size > 8 else math.nan
    if math.isfinite(T) and T > 0:
        n = max(1, int(math.floor(cycles + 1e-9)))
        o = orbit(t, xy, t[-1] - n * T * (1.0 + 1e-6), None, T, n)
    else:
        o = orbit(t2, w2, period=math.inf) if t2.size >= 3 else orbit(t, xy, period=math.inf)
    out["period_h"] = o.period / 3600.0 if o.periods else math.nan
    out["window_h"] = [o.start / 3600.0, o.stop / 3600.0]
    out["periods"] = o.periods
    out["amplitude_m"] = o.amplitude
    out["axis_ratio"] = o.axis_ratio
    out["winding_sense"] = o.sense
    out["pattern"] = "none"
    tw, w = select(t, xy, o.start, o.stop)
    if o.periods and len(w) >= 16:
        tro = classify_trochoid(tw, w)
        out["pattern"] = tro.kind
        out["frequencies_per_h"] = [p.frequency * 3600.0 for p in tro.peaks]
    return out


# ------------------------------------------------------------------------------------------------
# whole periods
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Orbit:
    """The horizontal tip orbit measured over whole periods (see :func:`orbit`).

    ``start``/``stop`` (s): the window actually used; ``periods``: whole periods in it (0: no
    period was found, and the metrics are over the whole given window); ``period`` (s, ``nan``
    if none); ``centre`` (m): mean position over the window; ``amplitude`` (m): largest distance
    from the centre (a circle's radius, a pendular swing's half-amplitude); ``axis_ratio``:
    minor/major; ``sense``: :func:`winding_sense`.
    """

    start: float
    stop: float
    periods: int
    period: float
    centre: tuple
    amplitude: float
    axis_ratio: float
    sense: int


def window_period(t, tips) -> float:
    """The period (s) of the horizontal motion in a window of at least one period, ``nan`` if
    there is none (the motion does not come back within the window).

    Two upward zero crossings of the major principal component or more: their mean spacing
    (:func:`period`). Between one and two periods there is only one: then the least-squares
    closed curve ``c + Σ A_k e^{ikωt}`` (0 < |k| <= 3: an ellipse and its first overtones, as
    a large pendular swing has) is fitted over ω, starting from the spacing of the upward and
    downward crossings.
    """
    xy = horizontal(tips)
    t = _times(t, xy.shape[0])
    if t.size < 8:
        return math.nan
    p = _principal(xy)
    if not np.any(p):
        return math.nan
    up = zero_crossings(t, p)
    if up.size >= 2:
        return float((up[-1] - up[0]) / (up.size - 1))
    down = zero_crossings(t, -p)
    both = np.sort(np.concatenate([up, down]))
    if both.size < 2:
        return math.nan
    w0 = math.pi / float(np.mean(np.diff(both)))
    z = (xy[:, 0] - xy[:, 0].mean()) + 1j * (xy[:, 1] - xy[:, 1].mean())
    s = t - t.mean()

    def misfit(w):
        basis = np.stack([np.exp(1j * k * w * s) for k in (-3, -2, -1, 0, 1, 2, 3)], axis=1)
        coef = np.linalg.lstsq(basis, z, rcond=None)[0]
        return float(np.sum(np.abs(basis @ coef - z) ** 2))

    from scipy.optimize import minimize_scalar

    grid = w0 * np.linspace(0.7, 1.4, 36)  # not down to w0/2, whose overtones fit as well
    k = int(np.argmin([misfit(w) for w in grid]))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    w = float(minimize_scalar(misfit, bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-10 * w0}).x)
    if misfit(w) > 0.1 * float(np.sum(np.abs(z) ** 2)):
        return math.nan  # not an oscillation: a closed curve explains < 90 % of the motion
    T = 2.0 * math.pi / w
    return T if T <= (t[-1] - t[0]) * 1.01 else math.nan


#: Points per period on which :func:`orbit` resamples the whole periods (cubic spline).
RESAMPLE = 512


def orbit(t, tips, start: float | None = None, stop: float | None = None,
          period: float | None = None, max_periods: int | None = None) -> Orbit:
    """Amplitude, axis ratio and sense of the horizontal orbit over the last whole periods of
    ``[start, stop]`` (s), so that they do not depend on where the window cuts a cycle.

    ``period`` (s) defaults to :func:`window_period` of the window; ``math.inf`` means "do not
    look for one". The window is shortened at its start to the largest whole number of periods
    it holds (at most ``max_periods``), the track resampled on a uniform grid of
    :data:`RESAMPLE` points per period (cubic spline), and the centre, the largest distance
    from it and the principal axes taken over that grid: exact for a circle, an ellipse or a
    pendular swing of constant amplitude, whatever the window. Without a period (or a window
    shorter than one) the metrics are those of all the window's samples, with ``periods = 0``.
    The samples of a window of exactly one period span one sample interval less than a period:
    the spline is extended over that last interval (``start`` may precede the first sample by
    less than one interval).
    """
    xy = horizontal(tips)
    t = _times(t, xy.shape[0])
    t, xy = select(t, xy, start, stop)
    if t.size < 3:
        raise ValueError(f"the window holds {t.size} samples; at least 3 are needed")
    T = window_period(t, xy) if period is None else float(period)
    # the samples cover one interval more than t[-1] - t[0]: a window of one period sampled
    # every dt holds samples over T - dt at worst, and the spline reaches the rest
    cover = (t[-1] - t[0]) * t.size / (t.size - 1)
    n = int(math.floor(cover / T * (1.0 + 1e-6))) if math.isfinite(T) and T > 0 else 0
    if max_periods is not None:
        n = min(n, int(max_periods))
    if n >= 1:
        from scipy.interpolate import CubicSpline

        a = t[-1] - n * T
        m = n * RESAMPLE
        grid = a + (np.arange(m) + 0.5) * ((t[-1] - a) / m)
        pts = CubicSpline(t, xy, axis=0)(grid)
        used = (float(a), float(t[-1]))
    else:
        pts, T = xy, math.nan
        used = (float(t[0]), float(t[-1]))
    centre = pts.mean(axis=0)
    r = np.hypot(pts[:, 0] - centre[0], pts[:, 1] - centre[1])
    return Orbit(used[0], used[1], n, T if n else math.nan, (float(centre[0]), float(centre[1])),
                 float(r.max()), axis_ratio(pts), winding_sense(pts))


def period_amplitudes(t, tips, period: float):
    """The amplitude (m) of each whole period of the record: ``(t_mid, a, explained)`` for
    consecutive windows of ``period`` s from the first sample, each fitted with the ellipse
    ``c + v s + q s² + A e^{iωs} + B e^{-iωs}`` (``s = t - t_mid``; the drift terms take a slowly
    moving centre: a static deflection still settling, a much slower mode); ``a = |A| + |B|`` is
    its semi-major axis (the same fraction of the true amplitude in every period, since the
    drift terms take the same share of each: rates from ``log a`` are unbiased) and
    ``explained`` the fraction of the window's motion (about the drifting centre) the ellipse
    accounts for: near 1 for an oscillation at ``period``, small where it has decayed below
    other, slower motion."""
    xy = horizontal(tips)
    t = _times(t, xy.shape[0])
    if not (math.isfinite(period) and period > 0):
        raise ValueError(f"the period must be a positive number of seconds, got {period!r}")
    z = xy[:, 0] + 1j * xy[:, 1]
    w = 2.0 * math.pi / period
    mids, amps, explained = [], [], []
    edge = t[0]
    while edge + period <= t[-1] + 1e-9 * period:
        keep = (t >= edge) & (t <= edge + period)
        if keep.sum() >= 8:
            tm = edge + 0.5 * period
            s = t[keep] - tm
            drift = np.stack([np.ones_like(s), s, s * s - period ** 2 / 12.0], 1)
            basis = np.concatenate([np.stack([np.exp(1j * w * s), np.exp(-1j * w * s)], 1),
                                    drift], 1)
            coef = np.linalg.lstsq(basis, z[keep], rcond=None)[0]
            rest = z[keep] - drift @ np.linalg.lstsq(drift, z[keep], rcond=None)[0]
            total = float(np.sum(np.abs(rest) ** 2))
            misfit = float(np.sum(np.abs(basis @ coef - z[keep]) ** 2))
            mids.append(tm)
            amps.append(abs(coef[0]) + abs(coef[1]))
            explained.append(1.0 - misfit / total if total > 0 else 0.0)
        edge += period
    return np.array(mids), np.array(amps), np.array(explained)


def amplitude_rate(t_mid, amps, start: float | None = None, stop: float | None = None) -> float:
    """Exponential rate (1/s) of per-period amplitudes: least-squares slope of ``log(a)`` over the
    periods with midpoints in ``[start, stop]`` (``nan`` with fewer than three)."""
    t_mid, amps = select(t_mid, amps, start, stop)
    ok = amps > 0
    if ok.sum() < 3:
        return math.nan
    return float(np.polyfit(t_mid[ok], np.log(amps[ok]), 1)[0])


# ------------------------------------------------------------------------------------------------
# linear regime: damped complex exponentials
# ------------------------------------------------------------------------------------------------
def damped_modes(t, signal, n_modes: int = 3, pencil: float = 1.0 / 3.0):
    """Complex rates ``λ = σ + iω`` (1/s, ω in rad/s) and complex amplitudes of the fit
    ``signal ≈ Σ a_k e^{λ_k t}`` by the matrix-pencil method (Hua & Sarkar 1990), strongest first.

    For the linear regime of the straight shoot: a real signal (e.g. the tip's x coordinate) with
    ``n_modes = 3`` gives the leading pair ``σ ± iω`` (compare with Re/Im of the eigenvalues of
    docs/model.md §10) and the slow offset. ``signal`` may be real or complex; uniform sampling is
    enforced by interpolation.
    """
    t, y = uniform(t, np.asarray(signal))
    n = t.size
    L = max(n_modes, int(pencil * n))
    if n - L < n_modes + 1:
        raise ValueError(f"{n} samples are too few for {n_modes} modes")
    dt = t[1] - t[0]
    Y = sliding_window_view(np.asarray(y, dtype=complex), L + 1)  # (n - L, L + 1) Hankel
    _, _, vh = np.linalg.svd(Y, full_matrices=False)
    V = vh[:n_modes].conj().T  # (L + 1, M)
    z = np.linalg.eigvals(np.linalg.pinv(V[:-1]) @ V[1:])
    lam = np.log(z.astype(complex)) / dt
    vander = np.exp(np.outer(t - t[0], lam))
    amp = np.linalg.lstsq(vander, np.asarray(y, dtype=complex), rcond=None)[0]
    with np.errstate(over="ignore", invalid="ignore"):  # spurious fast modes overflow: inf
        amp = amp * np.exp(-lam * t[0])  # amplitudes referred to t = 0
    order = np.argsort(-np.abs(amp * np.exp(lam * t[-1])))  # strongest at the end of the record
    return lam[order], amp[order]


def oscillation_rate(t, tips, n_modes: int = 3) -> complex:
    """Leading oscillatory rate ``σ + iω`` (1/s, ω ≥ 0) of the horizontal tip motion in the
    linear regime, from :func:`damped_modes` of its major principal component."""
    xy = horizontal(tips)
    t = _times(t, xy.shape[0])
    lam, _ = damped_modes(t, _principal(xy), n_modes)
    osc = lam[np.abs(lam.imag) > 1e-12]
    if osc.size == 0:
        return complex(math.nan, math.nan)
    top = osc[0]
    return complex(top.real, abs(top.imag))
