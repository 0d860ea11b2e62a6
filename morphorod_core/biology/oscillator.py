"""Endogenous oscillator of the differential-growth law (docs/model.md §6).

``v(t) = (cos 2πt/τe, σ sin 2πt/τe)`` in the director frame, ``τe`` the period and ``σ = ±1`` the
sense of rotation: ``σ = +1`` turns ``v`` from ``d1`` toward ``d2``, counter-clockwise about
``d3`` (parameter ``oscillator.sense``).

:func:`oscillator_integral` gives ``∫ v dt`` over a step exactly, in the cancellation-free
product form ``∫_{t0}^{t1} e^{iωt} dt = Δ · sinc(Δ/τe) · e^{iω t_mid}`` (``Δ = t1 − t0``,
``np.sinc(x) = sin(πx)/(πx)``), with the phase reduced modulo ``τe`` exactly (``np.fmod``) so
that long runs (``t ≫ τe``) lose no accuracy.
"""

from __future__ import annotations

import numpy as np

__all__ = ["oscillator", "oscillator_integral"]


def _check(period, sense) -> float:
    period = float(period)
    if not period > 0 or not np.isfinite(period):
        raise ValueError(f"oscillator: period must be finite and > 0, got {period!r}")
    if sense not in (1, -1):
        raise ValueError(f"oscillator: sense must be +1 or -1, got {sense!r}")
    return period


def _phase(t, period: float) -> np.ndarray:
    """2π t / τe with t reduced modulo τe first (fmod is exact)."""
    return (2.0 * np.pi / period) * np.fmod(np.asarray(t, dtype=float), period)


def oscillator(t, period, sense):
    """``v(t) = (cos 2πt/τe, σ sin 2πt/τe)`` (§6); ``t`` scalar or array, result ``(..., 2)``."""
    period = _check(period, sense)
    phi = _phase(t, period)
    return np.stack([np.cos(phi), sense * np.sin(phi)], axis=-1)


def oscillator_integral(t0, t1, period, sense):
    """Exact ``∫_{t0}^{t1} v(t) dt`` (§6), shape ``(..., 2)``; ``t0``, ``t1`` broadcast.

    Equals ``(t1 − t0) · sinc((t1 − t0)/τe) · v(t_mid)`` with ``t_mid = (t0 + t1)/2``: accurate
    to round-off for any step, short or long, at any time.
    """
    period = _check(period, sense)
    t0 = np.asarray(t0, dtype=float)
    t1 = np.asarray(t1, dtype=float)
    delta = t1 - t0
    # t_mid mod τe without forming t0 + t1 (which would round at large t)
    mid = np.fmod(t0, period) + 0.5 * delta
    phi = _phase(mid, period)
    scale = delta * np.sinc(delta / period)
    return np.stack([scale * np.cos(phi), sense * scale * np.sin(phi)], axis=-1)
