"""Memory variables and delays (docs/model.md §6): exponential integrator + DelayHistory."""

import io

import numpy as np
import pytest

from morphorod_core.biology.history import DelayHistory
from morphorod_core.biology.memory import relax, relax_weights

TAU_R = 720.0  # 12 min reaction time (§8)
TAU_M = 720.0  # 12 min memory time (§8)


# ------------------------------------------------------------------------------------ helpers
def _drive(history, stimulus, w0, t_end, dt, tau_r, tau_m):
    """The shoot's loop (design.md steps 2, 3, 7): read s at t−τr, relax w, push s(t_{n+1})."""
    t, w = 0.0, np.array(w0, dtype=float)
    ts, ws = [t], [w.copy()]
    while t < t_end - 1e-9:
        t1 = t + dt
        s0, s1 = history.at(t - tau_r), history.at(t1 - tau_r)
        w = relax(w, s0, s1, dt, tau_m)
        history.push(t1, stimulus(t1))
        t = t1
        ts.append(t)
        ws.append(w.copy())
    return np.array(ts), np.array(ws)


def _ramp_response(t, start, width, tau):
    """Exact response of τ ẇ = −w + r(t), w(start) = 0, r a ramp 0 → 1 over [start, start+width]."""
    x = np.maximum(t - start, 0.0)
    inside = (x + tau * np.expm1(-x / tau)) / width  # response to the rising part
    # after the ramp: 1 − (τ/δ)(e^{δ/τ} − 1) e^{−x/τ}, free of cancellation
    after = 1.0 - (tau / width) * np.expm1(width / tau) * np.exp(-x / tau)
    return np.where(x <= width, inside, after)


def _step_response(t, tau_r, tau_m):
    """docs/model.md §6 memory + delay for a unit step at t = 0: 1 − exp(−(t − τr)/τm) after τr, 0 before."""
    return np.where(t > tau_r, -np.expm1(-(t - tau_r) / tau_m), 0.0)


# ------------------------------------------------------------------------------------ relax
def test_relax_limits_and_weights():
    w0, s0, s1 = np.array([[2.0, -1.0]]), np.array([[0.5, 0.0]]), np.array([[1.0, 3.0]])
    np.testing.assert_array_equal(relax(w0, s0, s1, 10.0, 0.0), s1)  # no memory: follows s
    np.testing.assert_array_equal(relax(w0, s0, s1, 0.0, 5.0), w0)  # no time: unchanged
    # weights sum to one (constant input is a fixed point) and are accurate at tiny and huge x
    for x in [1e-300, 1e-12, 1e-6, 1e-3, 0.3, 0.5, 0.7, 3.0, 50.0, 1e3, 1e300]:
        E, a, b = relax_weights(x, 1.0)
        assert abs(E + a + b - 1.0) < 1e-15
        if x <= 1e-4:  # series: b = x/2 − x²/6 + x³/24, a = x/2 − x²/3 + x³/8 (+ O(x⁴))
            assert abs(b / (x / 2 - x * x / 6 + x**3 / 24) - 1) < 1e-13
            assert abs(a / (x / 2 - x * x / 3 + x**3 / 8) - 1) < 1e-13
        if x >= 50:  # a = 1/x − e^{−x}, b = 1 − 1/x
            assert abs(a * x - 1) < 1e-13 and abs(b - (1 - 1 / x)) < 1e-15
    # per-point τ (broadcast (n, 1)), including τ = 0
    tau = np.array([[0.0], [10.0]])
    out = relax(np.zeros((2, 2)), np.ones((2, 2)), np.ones((2, 2)), 10.0, tau)
    np.testing.assert_allclose(out, [[1, 1], [-np.expm1(-1)] * 2], rtol=1e-15)


@pytest.mark.parametrize("dt", [TAU_R / 64, 0.73 * TAU_R / 64])
def test_step_stimulus_through_delay_and_memory(dt):
    """Unit step at t = 0 (s = 0 up to t = 0, 1 from the next sample on), read at t − τr.

    The history interpolates linearly between its samples, so the step it stores is a ramp over
    the first step [0, dt]; when dt divides τr every kink falls on a step boundary and the
    scheme must reproduce the ramp's exact response to round-off. Either way it must approach
    the closed form 1 − exp(−(t − τr)/τm) within the ramp width, be exactly 0 up to τr, and
    converge to it as dt → 0.
    """
    n = 3
    hist = DelayHistory(0.0, np.zeros((n, 1)), TAU_R)
    ts, ws = _drive(hist, lambda t: np.ones((n, 1)), np.zeros((n, 1)), 12 * TAU_M, dt, TAU_R,
                    TAU_M)
    w = ws[:, 0, 0]
    assert np.all(ws == ws[:, :1, :])  # every point sees the same stimulus
    assert np.all(w[ts <= TAU_R] == 0.0)  # nothing before the delay has elapsed
    closed = _step_response(ts, TAU_R, TAU_M)
    ramp = _ramp_response(ts, TAU_R, dt, TAU_M)
    divides = abs(TAU_R / dt - round(TAU_R / dt)) < 1e-12
    if divides:
        np.testing.assert_allclose(w, ramp, rtol=0, atol=2e-15 * len(ts) ** 0.5)
        # the ramp lags the step by half its width: |w − closed| <= dt/(2τm) (+ O(dt²))
        assert np.max(np.abs(w - closed)) <= dt / (2 * TAU_M) * 1.01
    else:
        assert np.max(np.abs(w - ramp)) <= dt / TAU_M
        assert np.max(np.abs(w - closed)) <= 2 * dt / TAU_M
    # convergence to the exact step response (first order, set by the ramp width)
    hist = DelayHistory(0.0, np.zeros((n, 1)), TAU_R)
    ts2, ws2 = _drive(hist, lambda t: np.ones((n, 1)), np.zeros((n, 1)), 12 * TAU_M, dt / 2,
                      TAU_R, TAU_M)
    err1 = np.max(np.abs(w - closed))
    err2 = np.max(np.abs(ws2[:, 0, 0] - _step_response(ts2, TAU_R, TAU_M)))
    assert 1.6 < err1 / err2 < 2.5


def test_linear_stimulus_is_exact_for_any_steps_and_delays():
    """s(t) = a + b t: interpolation, extrapolation and the integrator are all exact."""
    rng = np.random.default_rng(0)
    n, k = 5, 2
    a, b = rng.normal(size=(n, k)), rng.normal(size=(n, k)) / 100.0
    stim = lambda t: a + b * t  # noqa: E731
    steps = rng.uniform(5.0, 40.0, size=200)  # irregular steps
    for tau_r in [100.0, 3.0, 0.0]:  # 3 and 0 < dt: extrapolation past the newest sample
        for tau_m in [50.0, 0.0, 1e-9, 1e5]:  # 1e5: dt/τ < 0.5, the series branch
            hist = DelayHistory(-tau_r - 1.0, stim(-tau_r - 1.0), tau_r)
            hist.push(0.0, stim(0.0))
            w0 = rng.normal(size=(n, k))
            t, w = 0.0, w0.copy()
            for dt in steps:
                w = relax(w, hist.at(t - tau_r), hist.at(t + dt - tau_r), dt, tau_m)
                t += dt
                hist.push(t, stim(t))
            if tau_m == 0:
                exact = stim(t - tau_r)
            else:  # w = w_p + (w0 − w_p(0)) e^{−t/τ},  w_p = a + b (t − τr) − τ b
                wp = lambda tt: a + b * (tt - tau_r) - tau_m * b  # noqa: E731
                exact = wp(t) + (w0 - wp(0.0)) * np.exp(-t / tau_m)
            np.testing.assert_allclose(w, exact, rtol=1e-11, atol=1e-11)


def test_second_order_for_a_smooth_stimulus_read_through_the_history():
    """Sinusoidal stimulus, delay not a multiple of dt: global error of w is O(dt²)."""
    omega = 2 * np.pi / 1440.0
    tau_r, tau_m = TAU_R, TAU_M
    phase = np.array([[0.0, 1.0], [2.0, -0.5]])  # two points, two components
    stim = lambda t: np.sin(omega * t + phase)  # noqa: E731
    denom = 1 + (omega * tau_m) ** 2

    def exact(t):  # periodic solution of τ ẇ = −w + sin(ω(t − τr) + φ)
        x = omega * (t - tau_r) + phase
        return (np.sin(x) - omega * tau_m * np.cos(x)) / denom

    errors = []
    # none divides τr = 720; τr/dt = 10⅓, 20⅔, 41⅓ put the delayed reads at the same relative
    # position between samples (f(1 − f) = 2/9), so the error constants match and the order shows
    for dt in tau_r / (31.0 / 3.0) / np.array([1.0, 2.0, 4.0]):
        m = int(np.ceil(tau_r / dt)) + 1
        hist = DelayHistory(-m * dt, stim(-m * dt), tau_r)
        for j in range(m - 1, -1, -1):
            hist.push(-j * dt, stim(-j * dt))
        ts, ws = _drive(hist, stim, exact(0.0), 3 * 3600.0, dt, tau_r, tau_m)
        errors.append(max(np.max(np.abs(w - exact(t))) for t, w in zip(ts, ws)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 1.85) & (orders < 2.2)), (errors, orders)


# ------------------------------------------------------------------------------------ history
def _filled(times, rng, n=4, k=3, horizon=np.inf):
    vals = rng.normal(size=(len(times), n, k))
    h = DelayHistory(times[0], vals[0], horizon)
    for t, v in zip(times[1:], vals[1:]):
        h.push(t, v)
    return h, vals


def test_interpolation_between_samples_matches_np_interp():
    rng = np.random.default_rng(1)
    times = np.cumsum(rng.uniform(0.5, 3.0, size=30))
    h, vals = _filled(times, rng)
    queries = rng.uniform(times[0], times[-1], size=50)
    for tq in queries:
        expected = np.empty(vals.shape[1:])
        for i in range(vals.shape[1]):
            for j in range(vals.shape[2]):
                expected[i, j] = np.interp(tq, times, vals[:, i, j])
        np.testing.assert_allclose(h.at(tq), expected, rtol=1e-14, atol=1e-14)
    for t, v in zip(times, vals):  # exact at the samples
        np.testing.assert_array_equal(h.at(t), v)


def test_constant_history_before_the_start_and_extrapolation_after_the_end():
    rng = np.random.default_rng(2)
    v0 = rng.normal(size=(3, 2))
    h = DelayHistory(10.0, v0, 100.0)
    np.testing.assert_array_equal(h.at(-50.0), v0)  # before t0: the initial value (§6)
    np.testing.assert_array_equal(h.at(30.0), v0)  # one sample: constant after it too
    v1 = rng.normal(size=(3, 2))
    h.push(12.0, v1)
    np.testing.assert_array_equal(h.at(9.0), v0)
    np.testing.assert_allclose(h.at(13.0), v1 + 0.5 * (v1 - v0), rtol=1e-15, atol=1e-15)
    out = h.at(-1.0)  # a copy, not a view of the buffer
    out[...] = 7.0
    np.testing.assert_array_equal(h.at(-1.0), v0)


def test_horizon_drops_old_samples_and_memory_stays_bounded():
    rng = np.random.default_rng(3)
    dt, horizon = 11.25, TAU_R
    h = DelayHistory(0.0, rng.normal(size=(20, 2)), horizon)
    ref = DelayHistory(0.0, h.at(0.0), np.inf)  # keeps everything
    caps = []
    for i in range(1, 10001):
        v = rng.normal(size=(20, 2))
        h.push(i * dt, v)
        ref.push(i * dt, v)
        caps.append(h.capacity)
        if i % 997 == 0:  # what the shoot reads is unaffected by dropping, bit for bit
            for delay in [horizon, horizon / 3, 0.0, 0.4 * dt]:
                np.testing.assert_array_equal(h.at(h.t_last + 0.3 * dt - delay),
                                              ref.at(ref.t_last + 0.3 * dt - delay))
            np.testing.assert_array_equal(h.at(h.t_last - horizon), ref.at(ref.t_last - horizon))
    needed = horizon / dt + 3
    assert len(h) <= needed
    assert max(caps) <= 4 * needed  # bounded, independent of the 10⁴ pushes
    assert len(ref) == 10001 and ref.capacity >= 10001
    assert h.times[0] <= h.t_last - horizon  # still enough to read at the horizon


def test_set_horizon_shrinks_now_and_clamps_when_grown():
    rng = np.random.default_rng(4)
    h, vals = _filled(np.arange(0.0, 200.0, 1.0), rng, horizon=np.inf)
    assert len(h) == 200
    h.set_horizon(10.0)
    assert len(h) <= 13 and h.times[0] <= h.t_last - 10.0
    oldest = h.times[0]
    np.testing.assert_array_equal(h.at(h.t_last - 10.0), vals[int(h.t_last - 10.0)])
    h.set_horizon(100.0)  # dropped data is not recovered: reads clamp to the oldest sample
    np.testing.assert_array_equal(h.at(h.t_last - 100.0), vals[int(oldest)])
    h.push(200.0, vals[0])
    assert h.times[0] == oldest  # nothing dropped until the longer horizon is covered again
    with pytest.raises(ValueError):
        h.set_horizon(-1.0)


def test_remap_points_over_all_samples():
    rng = np.random.default_rng(5)
    times = np.arange(0.0, 30.0, 1.5)
    h, vals = _filled(times, rng, n=4, k=3, horizon=np.inf)
    lo = np.array([0, 0, 1, 2, 2, 3])
    hi = np.array([0, 1, 2, 3, 3, 3])
    w = np.array([0.0, 0.5, 0.25, 0.0, 0.9, 0.0])
    h.remap_points(lo, hi, w)
    assert h.shape == (6, 3) and len(h) == len(times)
    for t, v in zip(times, vals):
        expected = np.stack([(1 - w[j]) * v[lo[j]] + w[j] * v[hi[j]] for j in range(6)])
        np.testing.assert_allclose(h.at(t), expected, rtol=1e-15, atol=1e-15)
        np.testing.assert_array_equal(h.at(t)[[0, 3, 5]], v[[0, 2, 3]])  # w = 0: exact copies
    np.testing.assert_array_equal(h.times, times)
    h.push(100.0, np.zeros((6, 3)))  # new shape from now on
    with pytest.raises(ValueError):
        h.push(101.0, np.zeros((4, 3)))
    with pytest.raises(ValueError):
        h.remap_points(np.array([0, 7]), np.array([1, 1]), np.array([0.0, 0.0]))


def test_state_round_trip_is_exact_and_continues_bit_for_bit():
    rng = np.random.default_rng(6)
    h, _ = _filled(np.cumsum(rng.uniform(1.0, 20.0, size=300)), rng, n=7, k=2, horizon=200.0)
    h.remap_points(np.arange(7), np.minimum(np.arange(7) + 1, 6), rng.uniform(size=7))
    d = h.state_dict()
    assert all(isinstance(v, np.ndarray) for v in d.values())
    buf = io.BytesIO()
    np.savez(buf, **d)
    buf.seek(0)
    loaded = dict(np.load(buf))
    g = DelayHistory.from_state_dict(loaded)
    for key in d:
        np.testing.assert_array_equal(g.state_dict()[key], d[key])
    t = h.t_last
    for _ in range(500):  # continue both; every read identical
        t += rng.uniform(1.0, 20.0)
        v = rng.normal(size=(7, 2))
        h.push(t, v)
        g.push(t, v)
        for tq in [t - 200.0, t - 77.7, t + 3.0, t - 1e6]:
            np.testing.assert_array_equal(h.at(tq), g.at(tq))
    for key in d:
        np.testing.assert_array_equal(g.state_dict()[key], h.state_dict()[key])


def test_push_validates_time_and_shape():
    h = DelayHistory(0.0, np.zeros((2, 3)), 10.0)
    with pytest.raises(ValueError, match="increase strictly"):
        h.push(0.0, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="shape"):
        h.push(1.0, np.zeros((3, 2)))
    with pytest.raises(ValueError):
        h.push(np.nan, np.zeros((2, 3)))
    with pytest.raises(ValueError):
        DelayHistory(0.0, np.zeros(3), 1.0)


def test_at_many_equals_at_for_every_case():
    """Batched reads (one product for a step's Gauss points) agree with single reads: before the
    start, linear near the ends, cubic inside, extrapolated after the last sample."""
    rng = np.random.default_rng(4)
    hist = DelayHistory(0.0, rng.standard_normal((5, 2)), horizon=1e9)
    assert np.array_equal(hist.at_many([3.0], order=3)[0], hist.at(3.0, order=3))
    times = np.cumsum(rng.uniform(0.5, 2.0, 9))
    for t in times:
        hist.push(t, rng.standard_normal((5, 2)))
    queries = [-1.0, 0.0, 0.3, times[0], times[1] + 0.1, times[4] + 0.4, times[-2] + 0.01,
               times[-1], times[-1] + 0.7]
    for order in (1, 3):
        got = hist.at_many(queries, order=order)
        assert got.shape == (len(queries), 5, 2)
        for row, t in zip(got, queries):
            assert np.allclose(row, hist.at(t, order=order), rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="NaN"):
        hist.at_many([1.0, float("nan")])
