"""The compiled kernels (morphorod_core/kernels.py) against the numpy code they mirror."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import lapack

from morphorod_core import Shoot, ShootParams, SolverError, kernels
from morphorod_core.mechanics import rod
from morphorod_core.mechanics.rod import RodLoads, RodState, solve_equilibrium, straight_state
from morphorod_core.mechanics.rotations import quat_exp, quat_from_two_vectors, quat_mul

pytest.importorskip("numba")

P = ShootParams.paper_constant()
EI = P["youngs_modulus"] * P.second_moment


@pytest.fixture
def compiled(monkeypatch):
    monkeypatch.setattr(kernels, "ENABLED", True)


def _problem(n, seed=0, scale=0.7):
    rng = np.random.default_rng(seed)
    length = 0.05
    h = np.full(n, length / n) * (1.0 + 0.3 * rng.random(n))
    K = np.tile([EI, 1.3 * EI, EI / 1.5], (n, 1))
    q = quat_exp(rng.standard_normal((n + 1, 3)) * scale)
    q[0] = [0.0, 0.0, 0.0, 1.0]
    M = rng.standard_normal((n + 1, 3)) * 1e-5
    M[-1] = 0.0
    u_rest = rng.standard_normal((n, 3)) * 5.0
    loads = RodLoads(np.tile([1e-3, 0.0, -P.weight_per_length], (n, 1)),
                     np.array([1e-5, 0.0, 2e-5]))
    n_mid = rod.contact_force_mid(h, loads)
    return RodState(q, M), h, u_rest, K, loads, n_mid, EI / length


def test_residual_matches_numpy():
    for seed, scale in [(0, 0.7), (1, 1e-6), (2, 2.5)]:  # small angles take the series branches
        x, h, u_rest, K, _, n_mid, m_ref = _problem(9, seed, scale)
        ref, phi_ref, Rm_ref = rod.residual(x, h, u_rest, K, n_mid, m_ref)
        res, phi, Rm = np.empty((9, 6)), np.empty((9, 3)), np.empty((9, 3, 3))
        norm, merit = kernels.residual(x.quaternions, x.moments, h, u_rest, K, n_mid, m_ref,
                                       res, phi, Rm)
        assert np.allclose(res, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
        assert np.allclose(phi, phi_ref, rtol=0, atol=1e-14)
        assert np.allclose(Rm, Rm_ref, rtol=0, atol=1e-14)
        assert norm == pytest.approx(np.abs(ref).max(), rel=1e-12)
        assert merit == pytest.approx(np.sum(ref * ref), rel=1e-12)


def test_band_jacobian_matches_numpy_blocks():
    for seed, scale in [(0, 0.7), (3, 1e-6), (4, 2.0)]:
        n = 7
        x, h, u_rest, K, _, n_mid, m_ref = _problem(n, seed, scale)
        _, phi, Rm = rod.residual(x, h, u_rest, K, n_mid, m_ref)
        pat = rod._Pattern.get(n)
        ref = np.zeros((3 * rod._BAND + 1, pat.size))
        ref[pat.band_rows, pat.band_cols] = rod._jacobian_blocks(
            phi, Rm, x, h, K, n_mid, m_ref).reshape(-1)[pat.mask]
        ab = np.full_like(ref.T, np.nan)  # the kernel must zero what it does not fill
        kernels.band_jacobian(phi, Rm, x.moments, h, K, n_mid, m_ref, ab)
        assert np.allclose(ab.T, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_band_lu_and_solve_match_lapack():
    rng = np.random.default_rng(7)
    kl = ku = 8
    n = 60
    dense = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - kl), min(n, i + ku + 1)):
            dense[i, j] = rng.standard_normal()  # no diagonal dominance: pivoting happens
    ab = np.zeros((2 * kl + ku + 1, n))
    for j in range(n):
        for i in range(max(0, j - ku), min(n, j + kl + 1)):
            ab[kl + ku + i - j, j] = dense[i, j]
    lu_ref, piv_ref, info = lapack.dgbtrf(ab.copy(), kl, ku)
    assert info == 0
    lu, piv = ab.T.copy(), np.empty(n, np.int64)  # the kernels' storage is LAPACK's transposed
    assert kernels.band_lu(lu, kl, ku, piv) == 0
    assert np.array_equal(piv, piv_ref) and np.any(piv != np.arange(n))
    assert np.allclose(lu.T, lu_ref, rtol=0, atol=1e-10 * np.abs(lu_ref).max())
    b = rng.standard_normal(n)
    x = b.copy()
    kernels.band_solve(lu, kl, ku, piv, x)
    assert np.allclose(dense @ x, b, rtol=0, atol=1e-10)
    singular = ab.T.copy()
    singular[5] = 0.0
    assert kernels.band_lu(singular, kl, ku, np.empty(n, np.int64)) == 6  # LAPACK's info


def test_compiled_solve_equals_numpy_solve(compiled, monkeypatch):
    n = 24
    x, h, u_rest, K, loads, _, _ = _problem(n, 5, 0.05)
    guess = RodState(x.quaternions, x.moments)
    a, info_a = solve_equilibrium(guess, h, u_rest, K, loads, tol=1e-11)
    monkeypatch.setattr(kernels, "ENABLED", False)
    b, info_b = solve_equilibrium(guess, h, u_rest, K, loads, tol=1e-11)
    assert info_a.iterations == info_b.iterations >= 3
    assert np.allclose(a.quaternions, b.quaternions, rtol=0, atol=1e-12)
    assert np.allclose(a.moments, b.moments, rtol=0, atol=1e-12 * np.abs(b.moments).max())
    assert np.allclose(a.frames[1], b.frames[1], rtol=0, atol=1e-12)
    assert np.array_equal(guess.quaternions, x.quaternions)  # the guess is not modified


def test_compiled_solve_raises_the_numpy_errors(compiled, monkeypatch):
    n = 16
    h = np.full(n, 0.05 / n)
    K = np.tile([EI, EI, EI * P.torsion_ratio], (n, 1))
    base = quat_from_two_vectors([0, 0, 1], [1, 0, 0])
    loads = RodLoads(np.tile([0.0, 0.0, -1e3], (n, 1)), np.zeros(3))
    with pytest.raises(SolverError, match="did not converge") as exc:
        solve_equilibrium(straight_state(n, base), h, np.zeros((n, 3)), K, loads, max_iter=2)
    assert exc.value.iterations == 2
    bad = RodLoads(np.tile([0.0, 0.0, np.nan], (n, 1)), np.zeros(3))
    with pytest.raises(SolverError, match="did not converge"):
        solve_equilibrium(straight_state(n, base), h, np.zeros((n, 3)), K, bad)
    # a zero pivot (band_lu's info, tested above) reaches the caller as LAPACK's error does
    real = kernels.newton

    def zero_pivot(q, m, *args):
        out = list(real(q, m, *args))
        out[4], out[6] = 7, kernels.SINGULAR
        return tuple(out)

    monkeypatch.setattr(kernels, "newton", zero_pivot)
    with pytest.raises(SolverError, match="singular"):
        solve_equilibrium(straight_state(n, base), h, np.zeros((n, 3)), K, loads)


def test_statolith_kernel_matches_numpy():
    from morphorod_core.biology import statoliths
    from morphorod_core.step.sense import lagrange_weights as _lagrange_weights

    rng = np.random.default_rng(3)
    n = 11
    times = np.array([0.0, 90.0, 180.0, 290.0])
    samples = rng.standard_normal((4, n, 3))
    samples /= np.linalg.norm(samples, axis=2, keepdims=True)
    samples[1:] = samples[0] + 0.1 * samples[1:]  # a smoothly moving vertical
    h0 = samples[2] + 0.3 * rng.standard_normal((n, 3))
    h0 /= np.linalg.norm(h0, axis=1, keepdims=True)

    def vertical(t):
        w = _lagrange_weights(times, t)
        e = sum(wk * ek for wk, ek in zip(w, samples))
        return e / np.linalg.norm(e, axis=1, keepdims=True)

    for dt, tau in [(110.0, 120.0), (110.0, 20.0), (5.0, 120.0)]:
        ref = statoliths.relax_statoliths_moving(h0, vertical, 180.0, dt, tau)
        got = kernels.relax_statoliths_lagrange(h0, times, samples, 180.0, dt, tau, 0.25)
        assert np.allclose(got, ref, rtol=0, atol=1e-14)


def _tips_with_and_without_kernels(monkeypatch, make):
    """{True: tips, False: tips} of the shoot ``make()`` every 1800 s for 3 h, compiled and numpy."""
    tips = {}
    for enabled in (True, False):
        monkeypatch.setattr(kernels, "ENABLED", enabled)
        shoot = make()
        out = []
        for _ in range(6):
            shoot.advance(1800.0)
            out.append(shoot.tip)
        tips[enabled] = np.array(out)
    return tips


@pytest.mark.parametrize("preset", ["paper_constant", "paper_growing"])
def test_shoot_trajectory_same_with_and_without_kernels(preset, monkeypatch):
    tips = _tips_with_and_without_kernels(
        monkeypatch, lambda: Shoot(getattr(ShootParams, preset)(), n_elements=24))
    assert np.allclose(tips[True], tips[False], rtol=0, atol=1e-12)


def test_centerline_and_warm_start_kernels_match_numpy(monkeypatch):
    from types import SimpleNamespace

    from morphorod_core.mechanics.equilibrium import guess

    x, h, *_ = _problem(13, 8, 0.3)
    phi, Rm = rod.element_frames(x.quaternions)
    base = np.array([0.01, -0.02, 0.03])
    got = kernels.centerline(phi, Rm, h, base)
    monkeypatch.setattr(kernels, "ENABLED", False)
    ref = rod.centerline(x.quaternions, h, base=base)
    assert np.allclose(got, ref, rtol=0, atol=1e-15)
    # warm start: states along a smooth motion (frames turning ~0.02 rad a step, the moments
    # moving), extrapolated linearly (two states) and quadratically (three), compiled and numpy
    rng = np.random.default_rng(4)
    spin = 0.01 * rng.standard_normal((14, 3))
    spin[0] = 0.0
    dm = 1e-6 * rng.standard_normal((14, 3))

    def state(k):
        return RodState(quat_mul(x.quaternions, quat_exp(k * spin + 0.3 * k * k * spin[::-1])),
                        x.moments + k * dm + 0.2 * k * k * dm[::-1])

    cur, prev, older = state(0.0), state(-1.0), state(-2.5)
    warm = SimpleNamespace()  # only the fields the warm start reads
    warm.rod, warm.t = cur, 100.0
    warm.last_solve = rod.SolveInfo(1, 0.0, True, 0.0)
    for past in (None, (75.0, older)):
        warm.prev = (90.0, prev, past)
        monkeypatch.setattr(kernels, "ENABLED", False)
        ref = guess(warm, 110.0)
        monkeypatch.setattr(kernels, "ENABLED", True)
        got = guess(warm, 110.0)
        assert np.allclose(got.quaternions, ref.quaternions, rtol=0, atol=1e-14)
        assert np.array_equal(got.quaternions[0], cur.quaternions[0])
        assert np.allclose(got.moments, ref.moments, rtol=0, atol=1e-20)
        assert np.max(np.abs(got.quaternions - cur.quaternions)) > 1e-3  # it did extrapolate
    # the quadratic reproduces a quadratic path of the moments exactly
    exact = state(1.0).moments
    assert np.allclose(got.moments, exact, rtol=0, atol=1e-18)
    # on the energy's valley floor the guess is linear (the older state is not used)
    warm.last_solve = rod.SolveInfo(1, 1e-4, True, 0.0, energy_minimum=True)
    linear = guess(warm, 110.0)
    warm.prev = (90.0, prev, None)
    assert np.array_equal(linear.quaternions, guess(warm, 110.0).quaternions)
    assert not np.allclose(linear.moments, exact, rtol=0, atol=1e-18)
    # no extrapolation across a jump (a frame turning more than 0.2 rad in the last step)
    jump = RodState(quat_mul(cur.quaternions, quat_exp(np.tile([0.0, 0.3, 0.0], (14, 1)))),
                    cur.moments)
    for enabled in (False, True):
        monkeypatch.setattr(kernels, "ENABLED", enabled)
        for past in (None, (75.0, older)):
            warm.prev = (90.0, jump, past)
            assert np.array_equal(guess(warm, 110.0).quaternions, cur.quaternions)
    q, m = kernels.extrapolate(prev.quaternions, cur.quaternions, prev.moments, cur.moments, 1.0)
    assert np.array_equal(q[0], cur.quaternions[0])


def test_a_kernel_that_cannot_compile_falls_back_to_numpy(monkeypatch):
    """A broken numba install must not break the library: the numpy code runs, with a warning."""
    def broken(*args):
        raise RuntimeError("LLVM says no")

    monkeypatch.setattr(kernels, "ENABLED", True)
    monkeypatch.setattr(kernels, "_loaded", False)
    monkeypatch.setattr(kernels, "newton", broken)
    with pytest.warns(RuntimeWarning, match="LLVM says no"):
        shoot = Shoot(ShootParams.paper_constant(), n_elements=8)
    assert kernels.ENABLED is False
    shoot.advance(600.0)
    assert np.all(np.isfinite(shoot.positions))


@pytest.mark.parametrize("half, radius", [(0.0, 5e-4), (3.0, 5e-4), (0.0, 0.0)])
def test_lamp_stimulus_kernel_matches_numpy(half, radius):
    from scipy.spatial.transform import Rotation

    from morphorod_core.biology.phototropism import light_vector, point_phototropic_stimulus

    rng = np.random.default_rng(4)
    nodes = np.cumsum(rng.normal(scale=0.01, size=(13, 3)), axis=0)
    R = Rotation.random(9, random_state=rng).as_matrix()  # the last 9 elements are active
    lamps = np.vstack([rng.normal(scale=0.1, size=(5, 3)), nodes[6] + 1e-5])  # one in the stem
    inten = rng.uniform(0.0, 0.02, 6)
    far = np.array([0.0, 0.6, 0.8])
    mid = 0.5 * (nodes[-10:-1] + nodes[-9:])
    ref = point_phototropic_stimulus(light_vector(mid, far, 0.7, lamps, inten, radius), R, half)
    out = np.empty((9, 2))
    kernels.lamp_stimulus(nodes, R, 0.7 * far, lamps, inten, radius, half, out)
    np.testing.assert_allclose(out, ref, rtol=1e-10, atol=1e-13)


def test_shoot_with_lamps_same_with_and_without_kernels(monkeypatch):
    def lit():
        shoot = Shoot(ShootParams.paper_constant(length=0.04), n_elements=24)
        shoot.set_light((0.0, 1.0, 0.0))
        shoot.set_lights([[0.05, 0.0, 0.04], [0.0, -0.05, 0.02]], [1e-3, 5e-4])
        return shoot

    tips = _tips_with_and_without_kernels(monkeypatch, lit)
    assert np.allclose(tips[True], tips[False], rtol=0, atol=1e-10)
    assert np.linalg.norm(tips[True][-1, :2]) > 1e-3  # the lamps did bend it


def _energy_problem(n, seed, scales):
    """A bent, twisted rod with rest curvature and gravity; element rotations of sizes scales."""
    x, h, u_rest, K, loads, _, _ = _problem(n, seed)
    rng = np.random.default_rng(seed + 100)
    phi = rng.standard_normal((n, 3))
    phi *= (np.broadcast_to(scales, (n,)) / np.linalg.norm(phi, axis=1))[:, None]
    q = np.empty((n + 1, 4))
    q[0] = x.quaternions[0]
    for e in range(n):
        q[e + 1] = quat_mul(q[e], quat_exp(phi[e]))
    return q, h, u_rest, K, loads


# exactly straight elements, the series branches (φ < 1e-4, chord θ < 1e-2) and large bends
_SCALES = [0.7, 1e-7, 3e-3, 2.5, np.array([0.0, 1e-9, 5e-5, 5e-3, 0.3, 2.9, 0.0])]


@pytest.mark.parametrize("n", [1, 2, 7, 50])
def test_energy_gradient_kernel_matches_numpy(n, compiled):
    from morphorod_core.mechanics import relax

    for k, scales in enumerate(_SCALES):
        scales = np.resize(scales, n)
        args = _energy_problem(n, 10 * n + k, scales)
        e_ref, g_ref = relax._energy_gradient_numpy(*args)
        e, g = relax.energy_gradient(*args)
        assert isinstance(e, float)
        assert e == pytest.approx(e_ref, rel=1e-12)
        assert np.allclose(g, g_ref, rtol=0, atol=1e-12 * np.abs(g_ref).max())
        assert not np.any(g[0])


@pytest.mark.parametrize("n", [1, 2, 7, 50])
def test_banded_hessian_kernel_matches_numpy(n, monkeypatch):
    """Element by element, the same central differences as the 9 global Hessian actions; entry
    (p, q ≥ p) is ∂g_p/∂δ_q as there (off an equilibrium the diagonal blocks are not symmetric:
    their antisymmetric part is ½[g]×, so a symmetrized block would differ by O(|g|))."""
    from morphorod_core.mechanics import relax

    for k, scales in enumerate(_SCALES[:4]):
        args = _energy_problem(n, 20 * n + k, np.resize(scales, n))
        monkeypatch.setattr(kernels, "ENABLED", False)
        ref = relax._banded_hessian(*args)
        monkeypatch.setattr(kernels, "ENABLED", True)
        band = relax._banded_hessian(*args)
        assert band.shape == ref.shape == (6, 3 * n)
        assert np.allclose(band, ref, rtol=0, atol=1e-6 * np.abs(ref).max())


def test_minimize_energy_same_minimum_with_and_without_kernels(monkeypatch):
    from morphorod_core.mechanics import relax

    n = 16
    shoot = Shoot(ShootParams.paper_constant(length=0.15), n_elements=n)  # past buckling
    h, K, loads = shoot._mechanics_inputs(shoot._sigma, shoot.t, shoot._first_active)
    rng = np.random.default_rng(3)
    u_rest = 20.0 * rng.standard_normal((n, 3))
    q = quat_mul(shoot.quaternions, quat_exp(0.2 * rng.standard_normal((n + 1, 3))))
    q[0] = shoot.quaternions[0]
    guess = RodState(q, np.zeros((n + 1, 3)))
    out = {}
    for enabled in (True, False):
        monkeypatch.setattr(kernels, "ENABLED", enabled)
        out[enabled] = relax.minimize_energy(guess, h, u_rest, K, loads)
    (a, it_a, g_a), (b, it_b, g_b) = out[True], out[False]
    assert it_a == it_b > 3
    e_a, e_b = (rod.energy(x.quaternions, h, u_rest, K, loads) for x in (a, b))
    assert e_a == pytest.approx(e_b, rel=1e-12, abs=1e-12 * abs(rod.energy(q, h, u_rest, K, loads)))
    assert np.allclose(a.quaternions, b.quaternions, rtol=0, atol=1e-10)
    assert np.allclose(a.moments, b.moments, rtol=0, atol=1e-10 * np.abs(b.moments).max())
    assert rod.energy(q, h, u_rest, K, loads) > e_b + 1e-5  # it did go down


COLD_START = """
import json, time
from morphorod_core import Shoot, ShootParams, kernels
shoot = Shoot(ShootParams.paper_constant(), n_elements=8)
shoot.advance(600.0)
print(json.dumps({"enabled": bool(kernels.ENABLED),
                  "compiling": not kernels._background.done.is_set()}), flush=True)
deadline = time.monotonic() + 300.0
while kernels._background.process is None and time.monotonic() < deadline:
    time.sleep(0.05)  # the compiler starts once the lock is taken
kernels._background.process.kill()  # a compiler that dies: the numpy code goes on
assert not kernels.wait_for_background(300.0)
shoot.advance(600.0)
print(json.dumps({"enabled": kernels.ENABLED, "t": shoot.t}))
"""


def test_a_cold_start_runs_numpy_at_once_while_a_background_process_compiles(tmp_path):
    """An empty numba cache: the first advance returns on the numpy code while a background
    process compiles, one log line says so; if the compiler dies the numpy code goes on."""
    env = {k: v for k, v in os.environ.items() if k != "MORPHOROD_KERNELS"}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")
    run = subprocess.run([sys.executable, "-c", COLD_START], env=env, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    first, after = map(json.loads, run.stdout.splitlines())
    assert first == {"enabled": False, "compiling": True}
    lines = [line for line in run.stderr.splitlines() if "kernels" in line]
    assert lines[0] == ("morphorod: compiling the numba kernels in the background (first start "
                        "only, 15-30 s of CPU); the numpy code runs meanwhile"), run.stderr
    assert len(lines) == 2 and "unavailable" in lines[1] and "exited -9" in lines[1], lines
    assert after == {"enabled": False, "t": 1200.0}


def test_the_shoot_switches_to_the_compiled_kernels_when_the_background_compile_ends(
        monkeypatch):
    """A first start's ENABLED is false (numpy) while another process compiles (holds the
    lock), then true once this one loaded the kernels: the same trajectory to round-off."""
    kernels.load(wait=True)  # the cache is filled (at once where ./dev warmed it)
    if not kernels.ENABLED:
        pytest.skip("the compiled kernels are unavailable here")
    calls = []
    real = kernels.newton
    monkeypatch.setattr(kernels, "newton", lambda *args: calls.append(1) or real(*args))
    reference = Shoot(ShootParams.paper_constant(), n_elements=8)
    for dt in (600.0, 60.0, 540.0):  # the same steps, compiled throughout
        reference.advance(dt)
    shoot = Shoot(ShootParams.paper_constant(), n_elements=8)
    with kernels._compile_lock():  # as if another process were compiling
        background = kernels._Background()
        monkeypatch.setattr(kernels, "ENABLED", background)
        shoot.advance(600.0)
        calls.clear()
        shoot.advance(60.0)
        assert not kernels.ENABLED and not calls  # the numpy code
    assert background.done.wait(300.0) and background.ready.is_set()
    assert kernels.ENABLED is True and background.process is None  # loaded, not compiled
    shoot.advance(540.0)
    assert calls  # the compiled Newton solve
    assert np.allclose(shoot.tip, reference.tip, rtol=0, atol=1e-12)


def test_the_compiling_process_accepts_a_package_imported_by_an_unnormalized_path():
    """A script that puts ``scripts/..`` on sys.path imports the package with an un-normalized
    ``__file__``; the compiling process (which imports it from the normalized root) must still
    recognize it as the same file, else a cold start stays on numpy without saying why."""
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parent.parent
    code = ("import sys, types; sys.path.insert(0, sys.argv[1]); "
            "from morphorod_core import kernels; "
            "assert '..' in kernels.__file__, kernels.__file__; "
            "kernels._Background._compile(types.SimpleNamespace(process=None), None)")
    done = subprocess.run([sys.executable, "-c", code, str(repo / "test" / "..")],
                          capture_output=True, text=True, timeout=600,
                          env=dict(__import__("os").environ))
    assert done.returncode == 0, done.stderr[-2000:]
