"""Orbit metrics on synthetic tracks with known answers: whole periods make amplitude, axis ratio
and sense independent of the window; per-period amplitudes give the growth rate."""

import math

import numpy as np
import pytest

from morphorod_core.analysis import metrics as an
from morphorod_core.parameters import HOUR

T = 1.61 * HOUR  # the graviceptive flutter's period
DT = 30.0


def _track(t, x, y, offset=(0.004, -0.002)):
    return np.stack([x + offset[0], y + offset[1], 0.07 + 0 * t], axis=1)


def _circle(t, r=0.0522, sense=1):
    w = 2 * np.pi / T
    return _track(t, r * np.cos(w * t + 0.4), sense * r * np.sin(w * t + 0.4))


def _pendulum(t, a=0.0541, tilt=0.3):
    """A swing of constant half-amplitude ``a`` along a line at ``tilt`` rad, with a 3rd
    harmonic (a large swing is not a pure sine)."""
    w = 2 * np.pi / T
    s = a * (np.cos(w * t) + 0.05 * np.cos(3 * w * t)) / 1.05
    return _track(t, s * math.cos(tilt), s * math.sin(tilt))


WINDOWS = [(40.0, 1.0), (40.3, 1.3), (41.1, 2.0), (42.0, 2.6), (40.0, 3.73), (43.7, 6.0)]


@pytest.mark.parametrize("start,periods", WINDOWS)
def test_circle_and_pendulum_give_their_amplitude_and_ratio_in_any_window(start, periods):
    t = np.arange(0.0, 60 * HOUR, DT)
    a, b = start * HOUR, start * HOUR + periods * T
    circle = an.orbit(t, _circle(t), a, b)
    assert circle.amplitude == pytest.approx(0.0522, rel=1e-4)
    assert circle.axis_ratio == pytest.approx(1.0, abs=1e-4)
    assert circle.sense == 1 and circle.period == pytest.approx(T, rel=1e-4)
    assert circle.periods == math.floor(periods + 1e-9)
    # the window used: whole periods ending at the last sample of the given window
    assert circle.stop <= b and circle.stop > b - DT
    assert circle.stop - circle.start == pytest.approx(circle.periods * T, rel=1e-4)
    assert circle.centre == pytest.approx((0.004, -0.002), abs=1e-6)
    swing = an.orbit(t, _pendulum(t), a, b)
    assert swing.amplitude == pytest.approx(0.0541, rel=1e-4)
    assert swing.axis_ratio < 1e-6 and swing.sense == 0
    assert an.orbit(t, _circle(t, sense=-1), a, b).sense == -1


def test_a_window_shorter_than_a_period_has_no_period():
    t = np.arange(0.0, 10 * HOUR, DT)
    o = an.orbit(t, _circle(t), 2 * HOUR, 2 * HOUR + 0.6 * T)
    assert o.periods == 0 and math.isnan(o.period)
    assert (o.start, o.stop) == (2 * HOUR, pytest.approx(2 * HOUR + 0.6 * T, abs=DT))
    still = np.tile([0.01, 0.0, 0.07], (t.size, 1))
    o = an.orbit(t, still)
    assert o.periods == 0 and math.isnan(o.period) and o.sense == 0


def test_the_old_window_dependence_is_gone():
    """What analyze printed before: the maximum distance from the mean of an arbitrary window
    (2.48 periods) overstates a circle's radius; over whole periods it does not."""
    t = np.arange(0.0, 60 * HOUR, DT)
    tips = _circle(t)
    tw, w = an.select(t, tips, 40 * HOUR, 44 * HOUR)
    c = w[:, :2] - w[:, :2].mean(axis=0)
    assert np.hypot(*c.T).max() > 1.05 * 0.0522  # the old figure
    assert an.orbit(t, tips, 40 * HOUR, 44 * HOUR).amplitude == pytest.approx(0.0522, rel=1e-4)


def test_winding_sense_follows_the_larger_rotating_component():
    """A hypotrochoid whose flutter (+0.647 1/h, the larger) turns counter-clockwise and whose
    oscillator (-2.5 1/h) turns clockwise goes round its centre counter-clockwise: +1, although
    the oscillator sweeps more signed area (the definition used before, which gave -1)."""
    t = np.arange(0.0, 24 * HOUR, DT)
    f1, f2 = 0.647 / HOUR, -2.5 / HOUR
    for a1, a2, sense in ((0.04, 0.025, 1), (0.015, 0.03, -1)):
        z = a1 * np.exp(2j * np.pi * f1 * t) + a2 * np.exp(2j * np.pi * f2 * t)
        tips = np.stack([z.real, z.imag, 0 * t], axis=1)
        area = 0.5 * np.sum(z.real[:-1] * z.imag[1:] - z.imag[:-1] * z.real[1:])
        assert np.sign(area) == -1  # the oscillator's sense, in both cases
        assert an.winding_sense(tips) == sense
        top = an.spectral_peaks(t, tips, 1)[0]
        assert np.sign(top.frequency) == sense  # the dominant peak's sense


def test_per_period_amplitudes_give_the_decay_rate_despite_a_settling_offset():
    """A flutter decaying at σ on top of a static deflection that settles 40 times more slowly
    and 70 times larger (as below ℓ*): the per-period ellipse with a drifting centre gives σ."""
    sigma, w = -8.3e-5, 2 * np.pi / (1.75 * HOUR)
    t = np.arange(0.0, 24 * HOUR, 90.0)
    drift = 2e-4 * (1 - np.exp(-t / (55 * HOUR)))
    x = 3e-6 * np.exp(sigma * t) * np.cos(w * t) + drift
    tips = np.stack([x, 0.01 * x, 0 * t], axis=1)
    tm, amp, explained = an.period_amplitudes(t, tips, 2 * np.pi / w)
    assert len(tm) == 13 and (explained > 0.99).all()
    assert an.amplitude_rate(tm, amp) == pytest.approx(sigma, rel=0.01)
    # the old estimate: slope of the log running maximum of the offset (the drift dominates)
    assert not an.growth_rate(t, tips, 2 * np.pi / w) < 0


def test_led_steering_has_no_period_and_says_so():
    """The tip steps after a lamp a quarter turn every 6 h: no oscillation, so no period and no
    trochoid pattern in simulate's line (it printed "period nan h ... hypotrochoid")."""
    from morphorod_core import cli
    from morphorod_core.scenarios import run_scenario

    r = run_scenario("led_steering", n_elements=16, time_step=300.0)
    s = an.orbit_summary(r.times, r.tips)
    assert math.isnan(s["period_h"]) and s["periods"] == 0 and s["pattern"] == "none"
    assert s["window_h"] == [pytest.approx(12.0), pytest.approx(24.0)]  # the second half
    line = cli._orbit_line(s)
    assert line.startswith("no period over the second half of the run; t = 12 .. 24 h:")
    assert "nan" not in line and "trochoid" not in line
    periodic = an.orbit_summary(*_circle_record())
    line = cli._orbit_line(periodic)
    assert line.startswith("last 4 periods (t = ") and "period 1.61 h" in line
    assert "sense +1" in line and "amplitude 5.22 cm" in line


def _circle_record():
    t = np.arange(0.0, 20 * HOUR, DT)
    return t, _circle(t)
