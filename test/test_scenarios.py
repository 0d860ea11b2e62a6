"""The claims of docs/model.md §9, quantitatively, on reduced-resolution runs of the scenario presets.

Every test compares the nonlinear Shoot with an independent number (the linear stability module,
the table's τe, a run without the ingredient under test) and fails if the claim were false.
Resolution: 24 elements, time step 120 s (the delays are 720 s); the linear rates of these runs
agree with morphorod_core.analysis.stability to < 1 % (graviceptive) and ~1.5 % (microgravity).
"""

import functools

import numpy as np
import pytest

from morphorod_core import ShootParams
from morphorod_core.analysis import metrics as an
from morphorod_core.analysis import stability as st
from morphorod_core.parameters import HOUR, MINUTE
from morphorod_core.scenarios import (SCENARIOS, Event, Scenario, list_scenarios, run_scenario,
                                      scenario, scenario_params, simulate)

N = 24
DT = 120.0
TINY_PLANAR = {"perturbation.tip_force": (1e-9, 0.0, 0.0), "perturbation.load": (0.0, 0.0, 0.0)}


def _key(overrides):
    return tuple(sorted(overrides.items()))


@functools.lru_cache(maxsize=None)
def _run(name, hours, items, n):
    return run_scenario(name, hours=hours, n_elements=n, **{"time_step": DT, **dict(items)})


def run(name, hours, n=N, **overrides):
    """A cached reduced-resolution run of scenario ``name`` (tip sampled every step)."""
    record = _run(name, float(hours), _key(overrides), n)
    assert record.completed, record.stopped
    return record


def window(record, start_h, stop_h=None):
    return an.select(record.times, record.tips, start_h * HOUR,
                     None if stop_h is None else stop_h * HOUR)


def linear_rate(record, start_h, stop_h, modes=5):
    t, tips = window(record, start_h, stop_h)
    return an.oscillation_rate(t, tips, modes)


# ------------------------------------------------------------------------------------------------
# scenarios are data
# ------------------------------------------------------------------------------------------------
def test_every_scenario_is_data_on_a_base_preset():
    assert {"graviceptive", "microgravity", "proprio_graviceptive", "endogenous",
            "endogenous_growing"} <= set(SCENARIOS)
    assert [n for n, _ in list_scenarios()] == list(SCENARIOS)
    for name, sc in SCENARIOS.items():
        assert isinstance(sc, Scenario) and sc.name == name
        assert sc.description and "\n" not in sc.description
        p = scenario_params(name)
        base = {"paper_constant": ShootParams.paper_constant(),
                "paper_growing": ShootParams.paper_growing()}[sc.base]
        for k, v in {**sc.overrides, **sc.perturbation}.items():
            assert p[k] == base.replace(**{k: v})[k]
        untouched = set(p) - set(sc.overrides) - set(sc.perturbation)
        assert all(p[k] == base[k] for k in untouched)
        assert sc.hours > 0 and sc.n_elements >= 2


def test_scenario_overrides_and_errors():
    p = scenario_params("graviceptive", length=0.07, **{"oscillator.sense": -1})
    assert p["length"] == 0.07 and p["oscillator.sense"] == -1
    assert p["proprioception.sensitivity"] == 0.0
    with pytest.raises(ValueError, match="valid scenarios: paper_constant, paper_growing, graviceptive, microgravity"):
        scenario_params("gravitropic")
    with pytest.raises(ValueError, match="unknown scenario"):
        scenario(None)
    with pytest.raises(ValueError, match="'radius'"):
        scenario_params("endogenous_growing", radius=-1.0)
    with pytest.raises(ValueError, match="unknown parameter 'lenght'"):
        scenario_params("endogenous_growing", lenght=0.1)
    with pytest.raises(ValueError, match="not a runtime parameter"):
        Event(3600.0, {"length": 0.1})


def test_events_are_applied_at_their_time_and_a_failed_solve_ends_the_run_cleanly():
    p = scenario_params("endogenous_subcritical", time_step=DT)
    ev = (Event(2 * HOUR, {"oscillator.sensitivity": 0.0}),)
    r = simulate(p, 3 * HOUR, 12, events=ev)
    plain = simulate(p, 3 * HOUR, 12)
    assert r.completed and r.times[-1] == 3 * HOUR and 2 * HOUR in r.times
    k = np.searchsorted(r.times, 2 * HOUR)
    assert np.array_equal(r.tips[:k + 1], plain.tips[:k + 1])  # identical up to the event
    assert np.abs(r.tips[-1] - plain.tips[-1]).max() > 1e-3  # then the oscillator is off
    # microgravity above the threshold coils until the equilibrium solver gives up
    bad = simulate(scenario_params("microgravity", time_step=600.0, growth_time=1800.0,
                                   **{"solver.max_iterations": 4}), 40 * HOUR, 12)
    assert not bad.completed and "stopped at t =" in bad.stopped
    assert 0 < bad.times[-1] < 40 * HOUR and len(bad.times) == len(bad.tips)


# ------------------------------------------------------------------------------------------------
# graviceptive: Hopf at ℓ*, pendular cycles unstable, circular stable
# ------------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def _onset_graviceptive():
    return st.critical_length(scenario_params("graviceptive"))


def test_graviceptive_flutter_sets_in_at_the_critical_length_of_the_linear_analysis():
    onset = _onset_graviceptive()
    assert 0.069 < onset.length < 0.071  # Table 1, α = η = 0
    p = scenario_params("graviceptive")
    # below ℓ*: the flutter pair decays, at the rate and frequency of the linear analysis
    below = run("graviceptive", 8, length=0.967 * onset.length, **TINY_PLANAR)
    lam = st.refine_eigenvalue(p.replace(length=0.967 * onset.length), onset.eigenvalue)
    est = linear_rate(below, 0.5, 8)
    assert lam.real < 0 and est.real < 0
    assert est.real == pytest.approx(lam.real, rel=0.1)
    assert est.imag == pytest.approx(lam.imag, rel=0.03)
    # above ℓ*: it grows (linear regime: amplitudes below 1 mm)
    above = run("graviceptive", 4, length=1.036 * onset.length, **TINY_PLANAR)
    lam = st.leading_eigenvalues(p.replace(length=1.036 * onset.length), k=1)[0]
    est = linear_rate(above, 0.5, 4)
    assert lam.real > 0 and est.real > 0
    assert est.real == pytest.approx(lam.real, rel=0.05)
    assert est.imag == pytest.approx(abs(lam.imag), rel=0.02)
    assert np.abs(above.tips[:, :2]).max() < 1e-3


def test_graviceptive_pendular_start_turns_circular_and_stays_circular():
    r = run("graviceptive", 48)
    T = an.period(*window(r, 20, 24))
    assert 1.3 * HOUR < T < 2.0 * HOUR
    ratio = lambda a, b: an.axis_ratio(window(r, a, b)[1])
    amplitude = lambda a, b: np.hypot(*window(r, a, b)[1][:, :2].T).max()
    # saturated pendular oscillation first: large amplitude, straight-line orbit
    assert amplitude(8, 16) > 0.03
    assert ratio(8, 12) < 0.02 and ratio(12, 16) < 0.02
    # the off-plane part grows on the pendular cycle (unstable) ...
    ratios = [ratio(a, a + 4) for a in (16, 20, 24, 28)]
    assert ratios[-1] > 5 * ratios[0]
    # ... into a circle that then persists (stable): minor/major -> 1 over the last cycles
    assert ratio(48 - 4 * T / HOUR, 48) > 0.95
    assert ratio(44 - 4 * T / HOUR, 44) > 0.9
    off = an.horizontal_offset(window(r, 48 - 2 * T / HOUR)[1],
                               centre=window(r, 48 - 2 * T / HOUR)[1][:, :2].mean(axis=0))
    assert off.std() < 0.1 * off.mean()  # constant radius: a circle, not an ellipse


def test_the_orbit_metrics_of_the_model_run_do_not_depend_on_the_window():
    """Amplitude and axis ratio over whole periods: windows that cut the pendular and the
    circular cycles at different phases give the same figures (the maximum distance from a
    window's mean varied by 10 %, the PCA ratio of a circle read 0.95)."""
    r = run("graviceptive", 48)
    T = an.period(*window(r, 20, 24)) / HOUR
    swing = [an.orbit(r.times, r.tips, a * HOUR, (a + k * T + f) * HOUR)
             for a, k, f in ((8.0, 2, 0.0), (8.7, 3, 0.4), (9.9, 5, 0.9), (10.3, 1, 0.1))]
    assert all(o.periods >= 1 for o in swing)
    amps = [o.amplitude for o in swing]
    assert max(amps) - min(amps) < 5e-3 * min(amps) and min(amps) > 0.03
    assert all(o.axis_ratio < 0.02 and o.sense == 0 for o in swing)
    circle = [an.orbit(r.times, r.tips, a * HOUR, 48 * HOUR) for a in (44.0, 44.7, 45.5, 46.2)]
    amps = [o.amplitude for o in circle]
    assert max(amps) - min(amps) < 5e-3 * min(amps)
    assert all(o.axis_ratio > 0.95 for o in circle)
    assert len({o.sense for o in circle}) == 1 and circle[0].sense != 0
    old = [np.hypot(*(w[:, :2] - w[:, :2].mean(axis=0)).T).max()
           for w in (window(r, a, b)[1] for a, b in ((8.0, 8 + 2.5 * T), (8.0, 8 + 3 * T)))]
    assert abs(old[0] - old[1]) > 0.02 * old[1]  # what the window did to the old figure


# ------------------------------------------------------------------------------------------------
# microgravity: threshold in the growth rate, independent of the length
# ------------------------------------------------------------------------------------------------
def test_microgravity_threshold_is_a_growth_rate_independent_of_the_length():
    p = scenario_params("microgravity")
    onset = st.critical_growth_rate(p)
    assert 3.0 * HOUR < onset.growth_time < 4.0 * HOUR
    assert p["growth_time"] < onset.growth_time  # the preset is above the critical rate
    with pytest.raises(ValueError, match="does not depend on the length"):
        st.critical_length(p)
    rates = {}
    for factor in (0.8, 1.25):  # growth time below / above τg*: rate above / below critical
        tg = factor * onset.growth_time
        lam = st.leading_eigenvalues(p.replace(growth_time=tg), k=1)[0]
        for length in (0.04, 0.10):
            r = run("microgravity", 6, length=length, growth_time=tg)
            est = linear_rate(r, 0.5, 6, modes=3)
            rates[factor, length] = est
            assert est.real == pytest.approx(lam.real, rel=0.05)
            assert est.imag == pytest.approx(abs(lam.imag), rel=0.02)
    for length in (0.04, 0.10):
        assert rates[0.8, length].real > 0 > rates[1.25, length].real
    for factor in (0.8, 1.25):
        a, b = rates[factor, 0.04], rates[factor, 0.10]
        assert abs(a.real - b.real) < 1e-3 * abs(a.real)
        assert abs(a.imag - b.imag) < 1e-3 * a.imag


# ------------------------------------------------------------------------------------------------
# proprio-graviceptive: a different (lower) ℓ*, pendular and circular limit cycles
# ------------------------------------------------------------------------------------------------
def test_proprioception_lowers_the_critical_length():
    lp = st.critical_length(scenario_params("proprio_graviceptive")).length
    lg = _onset_graviceptive().length
    assert lp < 0.98 * lg
    between = 0.5 * (lp + lg)
    gp = run("proprio_graviceptive", 8, length=between, **TINY_PLANAR)
    gg = run("graviceptive", 8, length=between, **TINY_PLANAR)
    assert linear_rate(gp, 1, 8).real > 0 > linear_rate(gg, 1, 8).real


def _limit_cycle(record, hours, cycles=3):
    """Amplitude envelope over consecutive windows of ``cycles`` periods at the end of a run."""
    T = an.period(*window(record, hours - 6, hours))
    t, tips = window(record, hours - 3 * cycles * T / HOUR)
    off = an.horizontal_offset(tips, centre=tips[:, :2].mean(axis=0))
    parts = np.array_split(off, 3)
    return T, np.array([p.max() for p in parts])


def test_proprio_graviceptive_pendular_and_circular_limit_cycles():
    assert 0.064 < st.critical_length(scenario_params("proprio_graviceptive")).length < 0.068
    planar = run("proprio_graviceptive_planar", 40)
    T, env = _limit_cycle(planar, 40)
    assert env.min() > 0.03 and np.ptp(env) < 0.01 * env.mean()  # saturated: a limit cycle
    assert an.axis_ratio(window(planar, 20)[1]) < 1e-3  # pendular, in the x-z plane
    assert np.abs(window(planar, 20)[1][:, 1]).max() < 1e-6 * env.mean()
    generic = run("proprio_graviceptive", 80)
    Tc, envc = _limit_cycle(generic, 80)
    assert envc.min() > 0.03 and np.ptp(envc) < 0.02 * envc.mean()
    tail = window(generic, 80 - 4 * Tc / HOUR)[1]
    assert an.axis_ratio(tail) > 0.9  # circular
    assert an.axis_ratio(window(generic, 18, 24)[1]) < 0.05  # the pendular cycle on the way
    assert abs(an.winding_sense(tail)) == 1
    assert an.classify_trochoid(*window(generic, 80 - 8 * Tc / HOUR)).kind == "single"
    assert an.classify_trochoid(*window(planar, 20)).kind == "pendular"


# ------------------------------------------------------------------------------------------------
# endogenous oscillator: period τe below ℓ*, trochoids above
# ------------------------------------------------------------------------------------------------
TAU_E = 24 * MINUTE


def test_endogenous_below_critical_length_converges_to_the_oscillator_period():
    p = scenario_params("endogenous_subcritical")
    assert p["oscillator.period"] == TAU_E and p["oscillator.sensitivity"] > 0
    assert p["length"] < st.critical_length(p.replace(**{"oscillator.sensitivity": 0.0})).length
    r = run("endogenous_subcritical", 16)
    t, tips = window(r, 12)
    assert an.period(t, tips) == pytest.approx(TAU_E, rel=0.005)
    peaks = an.spectral_peaks(t, tips, 2)
    assert peaks[0].frequency == pytest.approx(1 / TAU_E, rel=0.005)  # counter-clockwise
    assert len(peaks) < 2 or peaks[1].relative < 1e-2  # no second rhythm left
    assert an.axis_ratio(tips) > 0.95
    # the transient (the damped flutter mode) is gone: the start is not yet periodic at τe
    t0, tips0 = window(r, 0, 4)
    assert an.spectral_peaks(t0, tips0, 2)[1].relative > 1e-2


@functools.lru_cache(maxsize=None)
def _flutter_frequency():
    """Frequency of the circular flutter at ℓ = 6.8 cm without the oscillator (Hz)."""
    r = run("proprio_graviceptive", 80)
    return abs(an.dominant_frequency(*window(r, 68), complex_=True))


def test_endogenous_above_critical_length_traces_epitrochoids_with_both_frequencies():
    r = run("endogenous", 24)
    t, tips = window(r, 12)
    tro = an.classify_trochoid(t, tips)
    f = sorted(tro.frequencies, key=abs)
    assert f[0] == pytest.approx(_flutter_frequency(), rel=0.03)  # the flutter's
    assert f[1] == pytest.approx(1 / TAU_E, rel=0.01)  # the oscillator's, same sense
    assert min(p.relative for p in tro.peaks) > 0.05  # both present
    assert tro.kind == "epitrochoid"
    assert an.winding_sense(tips) == 1  # both turn counter-clockwise seen from above
    # mirror image with the oscillator turning the other way from the start
    m = run("endogenous", 24, **{"oscillator.sense": -1})
    tro_m = an.classify_trochoid(*window(m, 12))
    assert tro_m.kind == "epitrochoid"
    assert an.winding_sense(window(m, 12)[1]) == -1
    assert sorted(tro_m.frequencies, key=abs) == pytest.approx([-x for x in f], rel=0.01)


def test_reversing_the_oscillator_under_an_established_flutter_gives_hypotrochoids():
    r = run("endogenous_reversed", 40)
    assert r.events and r.events[0].changes["oscillator.sense"] == -1
    before = an.classify_trochoid(*window(r, 12, 24))
    after = an.classify_trochoid(*window(r, 28))
    assert before.kind == "epitrochoid" and after.kind == "hypotrochoid"
    f = sorted(after.frequencies, key=abs)
    assert f[0] == pytest.approx(_flutter_frequency(), rel=0.03)  # flutter keeps its sense
    assert f[1] == pytest.approx(-1 / TAU_E, rel=0.01)  # oscillator now clockwise
    assert min(p.relative for p in after.peaks) > 0.05
    # the sense is that of the dominant (larger) component, the counter-clockwise flutter:
    # +1, as simulate and analyze print it (the signed swept area, the oscillator's, said -1)
    t, tips = window(r, 28)
    assert after.peaks[0].frequency > 0 and an.winding_sense(tips) == 1
    assert an.orbit_summary(t, tips)["winding_sense"] == 1


# ------------------------------------------------------------------------------------------------
# growing shoot: from the oscillator's frequency to the flutter's
# ------------------------------------------------------------------------------------------------
GROW = {"max_element_length": 3e-3}


def test_growing_shoot_hands_over_from_the_oscillator_to_the_flutter():
    hours = 54
    r = run("endogenous_growing", hours, **GROW)
    ref = run("endogenous_growing", hours, **GROW, **{"oscillator.sensitivity": 0.0})  # flutter alone
    assert r.lengths[-1] == pytest.approx(ref.lengths[-1]) and r.lengths[-1] > 0.2
    width = 6 * HOUR
    tc, fc = an.frequency_track(r.times, r.tips, width, width / 2)
    L = np.interp(tc, r.times, r.lengths)
    # onset of the flutter in the growing shoot: from this length on, the oscillatory pair of the
    # reference run grows (matrix-pencil rate in 4 h windows); later than the reduced model's ℓ*
    starts = np.arange(0.0, 30.0, 2.0)
    sigma = np.array([linear_rate(ref, a, a + 4).real for a in starts])
    first = len(sigma) - np.argmin((sigma[::-1] > 0))  # start of the final run of growth
    assert 0 < first < len(sigma) and (sigma[first:] > 0).all() and sigma[first - 1] < 0
    onset = np.interp((starts[first] + 2) * HOUR, ref.times, ref.lengths)
    reduced = st.critical_length(scenario_params("endogenous_growing", reduced_model=True,
                                                 **{"oscillator.sensitivity": 0.0})).length
    assert reduced < onset < 0.1
    f_flutter = abs(an.dominant_frequency(*window(ref, hours - 6), complex_=True))
    assert abs(fc[0] - 1 / TAU_E) < 0.01 / TAU_E  # oscillator-dominated while short
    assert abs(fc[-1] - f_flutter) < 0.03 * f_flutter  # flutter-dominated at the end
    is_osc = np.abs(fc - 1 / TAU_E) < 0.01 / TAU_E
    handover = np.argmin(is_osc)  # first window not dominated by the oscillator
    assert is_osc[:handover].all() and not is_osc[handover:].any()  # one handover
    assert L[handover] > onset
    # in between, trochoids: both frequencies with comparable weight
    both = [min(p.relative for p in an.spectral_peaks(*window(r, (c - width / 2) / HOUR,
                                                                (c + width / 2) / HOUR), 2))
            for c in tc]
    assert max(both) > 0.2
    assert an.axis_ratio(window(r, hours - 6)[1]) > 0.8


# ------------------------------------------------------------------------------------------------
# the metrics themselves, on synthetic orbits with known answers
# ------------------------------------------------------------------------------------------------
def _orbit(t, *components):
    z = sum(a * np.exp(2j * np.pi * f * t) for a, f in components)
    return np.stack([z.real, z.imag, np.zeros_like(t)], axis=1)


def test_metrics_on_synthetic_orbits():
    t = np.arange(0, 40 * HOUR, 60.0)
    f1, f2 = 1 / (1.5 * HOUR), 1 / TAU_E
    epi = _orbit(t, (0.04, f1), (0.01, f2))
    hypo = _orbit(t, (0.04, f1), (0.01, -f2))
    mirror = _orbit(t, (0.04, -f1), (0.01, -f2))
    for tips, kind in ((epi, "epitrochoid"), (hypo, "hypotrochoid"), (mirror, "epitrochoid")):
        tro = an.classify_trochoid(t, tips)
        assert tro.kind == kind
        assert tro.peaks[0].frequency == pytest.approx(np.sign(tips[1, 1]) * f1, rel=1e-3)
        assert tro.peaks[0].amplitude == pytest.approx(0.04, rel=0.02)
        assert tro.amplitude_ratio == pytest.approx(0.25, rel=0.03)
    assert an.winding_sense(_orbit(t, (0.03, f1))) == 1
    assert an.winding_sense(_orbit(t, (0.03, -f1))) == -1
    line = np.stack([0.03 * np.cos(2 * np.pi * f1 * t), 0.01 * np.cos(2 * np.pi * f1 * t)], 1)
    assert an.winding_sense(line) == 0 and an.axis_ratio(line) < 1e-6
    assert an.classify_trochoid(t, line).kind == "pendular"
    ellipse = np.stack([0.03 * np.cos(2 * np.pi * f1 * t), 0.01 * np.sin(2 * np.pi * f1 * t)], 1)
    assert an.axis_ratio(ellipse) == pytest.approx(1 / 3, rel=1e-2)  # 26.7 cycles
    assert an.period(t, ellipse) == pytest.approx(1.5 * HOUR, rel=1e-4)
    assert an.classify_trochoid(t, ellipse).kind == "single" or \
        an.classify_trochoid(t, ellipse).peaks[1].frequency == pytest.approx(-f1, rel=1e-3)
    # growth rate and frequency of a growing pendular oscillation (linear regime)
    sigma, omega = 1.2e-4, 2 * np.pi * f1
    x = 1e-5 * np.exp(sigma * t[:300]) * np.cos(omega * t[:300] + 0.3) + 2e-5
    tips = np.stack([x, 0.5 * x, np.zeros_like(x)], axis=1)
    lam = an.oscillation_rate(t[:300], tips)
    assert lam.real == pytest.approx(sigma, rel=1e-6) and lam.imag == pytest.approx(omega, rel=1e-6)
    assert an.growth_rate(t[:300], tips, 1.5 * HOUR, centre=(2e-5, 1e-5)) == \
        pytest.approx(sigma, rel=0.05)
    tc, fc = an.frequency_track(t, epi, 6 * HOUR)
    assert np.allclose(fc, f1, rtol=1e-2) and len(tc) == 23 and tc[0] == 3 * HOUR
