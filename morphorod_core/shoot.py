"""The growing shoot: state, the staggered time step, the mesh, runtime changes, save/load.

One step from t_n to t_{n+1} (docs/design.md, docs/model.md §6): growth map and
stiffness at t_{n+1} (§4, §5) → delayed stimuli from the histories → memory variables (kernel
convolution) → rest curvature (§6) → equilibrium (§3) → statoliths (§7) → histories. The coupled
step is block-triangular, so it is solved in that order; with the default ``time_scheme =
high_order`` (cubic delay reads, Gauss–Legendre memory convolution, RK4 statoliths) the observed
order in time is about 3.2, ``backward_euler`` is the reference's first-order scheme
(docs/model.md §10, "the time scheme").
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import time
from typing import Any

import numpy as np

from . import kernels, lignification, memory, oscillator, relax, statoliths
from . import rod as rod_mod
from .differential_growth import rest_curvature_increment
from .gravitropism import gravitropic_stimulus
from .growth import GrowthKinematics
from .history import DelayHistory
from .errors import MorphorodError, SolverError, StepError
from .mesh import coarsen_mature, split_long_elements_sigma
from .parameters import MAX_ELEMENTS, MAX_TIME, MIN_STEP, SPECS, ShootParams
from .phototropism import (light_vector, normalize_lamps, normalize_light, phototropic_stimulus,
                           point_phototropic_stimulus)
from .proprioception import proprioceptive_stimulus
from .rod import (RodLoads, RodState, SolveInfo, centerline, element_frames,
                  solve_equilibrium, straight_state)
from .rotations import (quat_conj, quat_exp, quat_from_two_vectors, quat_log, quat_mul)

_Z = np.array([0.0, 0.0, 1.0])
_SIGMA_MIN = 1e-290  # smallest σ (m) a refinement may create: spacings stay normal floats


@functools.lru_cache(maxsize=64)
def _relax_weights(dt: float, tau: float) -> tuple[float, float, float]:
    """Cached weights of :func:`memory.relax` (the step and memory times rarely change)."""
    return tuple(float(x) for x in memory.relax_weights(dt, tau))
_TROPISMS = ("gravitropism", "proprioception", "phototropism")
_HISTORIES = _TROPISMS + ("vertical",)  # plus the vertical seen by each element (statoliths)
# 3-point Gauss–Legendre rule on [0, 1] (order 6) for the step integrals of the memory variables
_GL_NODES = 0.5 + np.array([-1.0, 0.0, 1.0]) * math.sqrt(15.0) / 10.0
_GL_WEIGHTS = np.array([5.0, 8.0, 5.0]) / 18.0


def _memory_step(w0, hist: DelayHistory, start: float, dt: float, tau: float):
    """Memory variable at the end of the step and its step average (§6), fourth order.

    ``τ ẇ = −w + s(t − delay)``: the delayed stimulus is read from the history by cubic
    interpolation at Gauss points, the convolution ``w1 = e^{−dt/τ} w0 + ∫ e^{−(t1−t)/τ} s/τ dt``
    by Gauss–Legendre, and the step average from the exact identity ``∫w = ∫s − τ (w1 − w0)``.
    """
    # one batched read: the three Gauss points, then the step's ends
    s = hist.at_many([start + c * dt for c in _GL_NODES] + [start, start + dt], order=3)
    mean_s = _GL_WEIGHTS[0] * s[0] + _GL_WEIGHTS[1] * s[1] + _GL_WEIGHTS[2] * s[2]
    if tau == 0.0:
        return s[4], mean_s
    a = dt / tau
    if a > 2.0:  # kernel too sharp for the rule: exact integrator for a linear stimulus
        E, wa, wb = _relax_weights(dt, tau)
        w1 = E * w0 + wa * s[3] + wb * s[4]
    else:
        k = _GL_WEIGHTS * a * np.exp(-a * (1.0 - _GL_NODES))
        w1 = math.exp(-a) * w0 + k[0] * s[0] + k[1] * s[1] + k[2] * s[2]
    return w1, mean_s + (tau / dt) * (w0 - w1)


def _lagrange_weights(nodes, t: float) -> np.ndarray:
    """Weights of the Lagrange interpolant through ``nodes`` (at most a handful) at ``t``."""
    nodes = np.asarray(nodes, float)
    w = np.ones(nodes.shape[0])
    for i in range(nodes.shape[0]):  # over the few time nodes, not over material points
        for j in range(nodes.shape[0]):
            if i != j:
                w[i] *= (t - nodes[j]) / (nodes[i] - nodes[j])
    return w
# 2: nodes stored as σ = ℓ0 − S (key "sigma") instead of S; 3: memories, statoliths and
# histories only for the elements from the first growing one on (graded mesh). 2 still loads.
_FORMAT = "morphorod-shoot-3"
_READS = ("morphorod-shoot-2", _FORMAT)


class Shoot:
    """A growing shoot (docs/model.md §2–§7) advanced in plant time; all quantities SI, world z up.

    ``Shoot(ShootParams.paper_constant(), n_elements=128)`` builds the initial equilibrium;
    ``advance(3600)`` runs one plant hour; ``positions``/``quaternions`` give the centreline
    (nodes, base to tip) and the director frames as (x, y, z, w) quaternions.
    """

    def __init__(self, params: ShootParams | None = None, n_elements: int = 128):
        if params is None:
            params = ShootParams()
        if not isinstance(params, ShootParams):
            raise TypeError(f"params must be ShootParams, got {type(params).__name__}")
        if isinstance(n_elements, bool) or not isinstance(n_elements, (int, np.integer)) \
                or not 2 <= n_elements <= 100_000:
            raise ValueError(f"n_elements must be an integer in [2, 100000], got {n_elements!r}")
        self._params = params
        self._n_initial = int(n_elements)
        self._light: np.ndarray | None = None
        self._lamps = normalize_lamps(None)  # (positions, intensities, on), §6
        self._inputs_cache = None  # (params, σ, (h, K, loads)) of the reduced model
        kernels.load()  # once per process: the first step then runs at full speed
        self._init_state()

    # ------------------------------------------------------------------ construction / reset
    def _init_state(self) -> None:
        p = self._params
        n = self._n_initial
        self._t = 0.0
        self._steps = 0
        self._kin = GrowthKinematics(p["length"], p["growth_zone_length"], p["growth_time"],
                                     profile=p["growth_profile"], reduced=p["reduced_model"])
        # material points are indexed by σ = ℓ0 − S, the material distance from the tip (full
        # precision at the tip for arbitrarily long runs, growth.py); nodes base first, σ
        # decreasing from ℓ0 to 0
        self._sigma = np.linspace(p["length"], 0.0, n + 1)
        base = np.asarray(p["base_direction"], float)
        self._q0 = quat_from_two_vectors(_Z, base / np.linalg.norm(base))
        self._u_rest = np.zeros((n, 3))
        self._w = {name: np.zeros((n, 2)) for name in _TROPISMS}
        h, K, loads = self._mechanics_inputs(self._sigma, 0.0, 0)
        self._rod, self._last_solve = self._continuation_solve(
            straight_state(n, self._q0), h, np.zeros((n, 3)), K, loads)
        self._rod = self._stable_start(self._rod, h, K, loads)
        self._prev: tuple[float, RodState] | None = None
        self._refresh_geometry(h)
        e0 = statoliths.vertical_in_directors(self._frames[1])
        if self._params["statolith_initial"] == "axial":  # h(0) = d3, as the reference code
            self._statoliths = np.tile(_Z, (n, 1))
        else:  # h(0) = e, at rest for a constant past (§7)
            self._statoliths = e0
        stim = self._stimuli(self._statoliths, self._frames[0] / h[:, None], self._frames[1],
                             self._positions)
        self._hist = {name: DelayHistory(0.0, stim[name], self._params[f"{name}.reaction_time"])
                      for name in _TROPISMS}
        self._hist["vertical"] = DelayHistory(0.0, e0, 3.5 * self._params["time_step"])
        self._drop_mature()

    def reset(self) -> None:
        """Back to the initial state of the current parameters (t = 0, straight rest shape)."""
        self._init_state()

    # ------------------------------------------------------------------ physics inputs
    def _mechanics_inputs(self, sigma: np.ndarray, t: float, k: int):
        """Element lengths, stiffnesses (§3, §5) and dead loads (§3) at time t (nodes σ; the
        elements before ``k`` are mature).

        Growing elements take E at their midpoint. A mature element, possibly merged from many
        (mesh.py), takes the law at its own material points: the harmonic mean of E by 3-point
        Gauss in arc length (series springs: the element's compliance ∫ ds / EI), with the exact
        exit times of mature points ``kin.mature_exit_time(s)``.
        """
        p = self._params
        cached = self._inputs_cache
        if cached is not None and cached[0] is p and cached[1] is sigma:
            return cached[2]  # reduced model: nothing depends on time
        out = self._mechanics_inputs_at(sigma, t, k)
        self._inputs_cache = (p, sigma, out) if p["reduced_model"] else None
        return out

    def _mechanics_inputs_at(self, sigma: np.ndarray, t: float, k: int):
        p = self._params
        h = self._kin.element_lengths_sigma(sigma, t)
        if p["reduced_model"]:
            E = np.full(h.shape, p["youngs_modulus"])
        else:
            law = (p["youngs_modulus"], p["youngs_modulus_mature"], p["lignification_time"])
            sigma_mid = 0.5 * (sigma[k:-1] + sigma[k + 1:])
            E = np.empty(h.shape)
            E[k:] = lignification.youngs_modulus(self._kin.exit_time_sigma(sigma_mid), t, *law)
            if k:
                s0 = np.concatenate([[0.0], np.cumsum(h[:k - 1])])
                s_gauss = s0[:, None] + h[:k, None] * _GL_NODES[None, :]
                E_g = lignification.youngs_modulus(self._kin.mature_exit_time(s_gauss), t, *law)
                E[:k] = 1.0 / ((1.0 / E_g) @ _GL_WEIGHTS)
        EI = E * p.second_moment
        K = np.stack([EI, EI, EI * p.torsion_ratio], axis=1)
        f = np.asarray(p["perturbation.load"], float) - p.weight_per_length * _Z
        loads = RodLoads(np.broadcast_to(f, (h.shape[0], 3)),
                         np.asarray(p["perturbation.tip_force"], float))
        return h, K, loads

    def _stimuli(self, h_stat: np.ndarray, u: np.ndarray, R: np.ndarray, nodes=None) -> dict:
        """Current (undelayed) stimuli of §6 in each element's director frame, (N, 2) each;
        ``nodes``: callable or array giving the node positions (needed only with lamps)."""
        return {"gravitropism": gravitropic_stimulus(h_stat, self._params["gravity"] > 0.0),
                "proprioception": proprioceptive_stimulus(u),
                "phototropism": self._light_stimulus(R, nodes)}

    def _light_stimulus(self, R: np.ndarray, nodes) -> np.ndarray:
        """Phototropic stimulus (§6) of the active elements (the last ``len(R)``): far light and
        point lamps, each element perceiving the light vector at its midpoint."""
        p = self._params
        pos, inten, on = self._lamps
        far_e, half = p["phototropism.far_irradiance"], p["phototropism.half_saturation"]
        if not np.any(on & (inten > 0.0)):
            if far_e == 1.0 and half == 0.0:  # today's far-light law, bit for bit
                return phototropic_stimulus(self._light, R)
            v = light_vector(np.zeros((R.shape[0], 3)), self._light, far_e)
            return point_phototropic_stimulus(v, R, half)
        x = nodes() if callable(nodes) else nodes
        n = R.shape[0]
        lit = on & (inten > 0.0)
        if kernels.ENABLED:  # the compiled twin of the three lines below
            far = np.zeros(3) if self._light is None else far_e * self._light
            out = np.empty((n, 2))
            kernels.lamp_stimulus(np.ascontiguousarray(x), np.ascontiguousarray(R), far,
                                  np.ascontiguousarray(pos[lit]), inten[lit], p["radius"],
                                  half, out)
            return out
        mid = 0.5 * (x[-n - 1:-1] + x[-n:])
        v = light_vector(mid, self._light, far_e, pos[lit], inten[lit], p["radius"])
        return point_phototropic_stimulus(v, R, half)

    def _solve(self, guess: RodState, h, u_rest, K, loads, check_stability=False):
        p = self._params
        return solve_equilibrium(guess, h, u_rest, K, loads, tol=p["solver.tolerance"],
                                 max_iter=p["solver.max_iterations"],
                                 check_stability=check_stability)

    def _stable_start(self, rod, h, K, loads):
        """The initial equilibrium checked on the energy's Hessian (relax.py); a saddle (the
        straight rod past self-weight buckling, §3) is left down the energy to a stable one.
        Skipped when the weight is below Greenhill's first buckling load (q ℓ³ / EI < 7.8):
        then no unstable equilibrium exists near the straight start. At every element count:
        the banded Hessian makes the check O(N) (5 s at 2,048 elements, 45° heavy cantilever)."""
        p = self._params
        q_l3 = p.weight_per_length * p["length"] ** 3 / float(np.min(K[:, :2]))
        if q_l3 < 7.0:
            return rod
        try:
            stable, _ = relax.stable_equilibrium(rod, h, np.zeros((h.shape[0], 3)), K, loads,
                                                 tol=p["solver.tolerance"],
                                                 max_iter=p["solver.max_iterations"])
        except SolverError:
            return rod  # no stable one found: keep the solve's (documented limit)
        stable.frames = None
        return stable

    def _continuation_solve(self, guess, h, u_rest, K, loads, levels: int = 6):
        """Initial equilibrium from the straight rod; on failure ramp the loads (continuation).

        The stability check matters here: past self-weight buckling (§3) Newton from the straight
        guess finds the near-straight saddle. Later steps track the branch continuously.
        """
        try:
            return self._solve(guess, h, u_rest, K, loads, check_stability=True)
        except SolverError:
            if levels == 0:
                raise
        state, info = guess, None
        for lam in np.linspace(0.0, 1.0, 9)[1:]:
            scaled = RodLoads(loads.f * lam, loads.P * lam)
            state, info = self._continuation_solve(state, h, u_rest, K, scaled, levels - 1)
        return state, info

    # ------------------------------------------------------------------ the time step
    def _guess(self, t1: float) -> RodState:
        """Extrapolation in time of the last equilibria (docs/model.md §3: warm start): quadratic
        through the last three on the same mesh (about 20 % fewer Newton iterations than
        linear), linear through two and on the energy's valley floor, none across a jump (a
        frame turned more than 0.2 rad in the last step: extrapolating a snap-through would
        overshoot)."""
        cur = self._rod
        if self._prev is None or self._prev[1].quaternions.shape != cur.quaternions.shape:
            return cur.copy()
        t_prev, prev, older = self._prev
        # (not on the energy's valley floor: its nearly free mode swings, and a quadratic
        # through the swing overshoots: day 9 of paper_growing 8.7 -> 20 ms a step)
        if older is not None and older[1].quaternions.shape == cur.quaternions.shape \
                and not self._last_solve.energy_minimum:
            q, m, status = _extrapolate_quadratic(older, (t_prev, prev), (self._t, cur), t1,
                                                  _EXTRAPOLATION_TURN)
            if status == 0:
                return RodState(q, m)
            if status == 1:
                return cur.copy()
        elif _max_turn(prev.quaternions, cur.quaternions) > _EXTRAPOLATION_TURN:
            return cur.copy()
        ratio = (t1 - self._t) / (self._t - t_prev)
        if kernels.ENABLED:  # the compiled twin of the lines below
            return RodState(*kernels.extrapolate(prev.quaternions, cur.quaternions, prev.moments,
                                                 cur.moments, ratio))
        dq = quat_log(quat_mul(quat_conj(prev.quaternions), cur.quaternions))
        q = quat_mul(cur.quaternions, quat_exp(ratio * dq))
        q[0] = cur.quaternions[0]
        return RodState(q, cur.moments + ratio * (cur.moments - prev.moments))

    def _minimize(self, h, u_rest, K, loads, t_start):
        """The energy minimum reached from the last state by Levenberg–Marquardt
        (relax.minimize_energy), polished by the box scheme's Newton when that converges. Where
        the box scheme has no equilibrium near the minimum (its O(h²) non-variational part in a
        nearly free mode) the minimum itself is kept, with its box residual reported."""
        x, iterations, _ = relax.minimize_energy(self._rod, h, u_rest, K, loads)
        stable, lam, _ = relax.is_stable(x.quaternions, h, u_rest, K, loads)
        if not stable:
            raise SolverError(f"the energy minimization ended on a saddle (λ_min = {lam:.3e})",
                              iterations, lam)
        return self._polished(x, iterations, h, u_rest, K, loads, t_start,
                              self._params["solver.max_iterations"])

    def _down_the_energy(self, h, u_rest, K, loads):
        """(RodState, SolveInfo) reached down the energy from the last state: Levenberg–Marquardt
        (:meth:`_minimize`, which settles in nearly free valleys too), else the implicit gradient
        flow (relax.descend), slower but another route down. Raises SolverError."""
        p = self._params
        t_start = time.perf_counter()
        try:
            return self._minimize(h, u_rest, K, loads, t_start)
        except SolverError:
            rod, flow_steps, norm = relax.descend(self._rod, h, u_rest, K, loads,
                                                  tol=p["solver.tolerance"],
                                                  max_iter=p["solver.max_iterations"])
            return rod, SolveInfo(flow_steps, norm, True, time.perf_counter() - t_start)

    def _polished(self, x, iterations, h, u_rest, K, loads, t_start, max_iter):
        """The box scheme's equilibrium from the energy minimum ``x`` if its Newton converges
        within ``max_iter`` iterations nearby (frames within 0.1 rad), else ``x`` itself, kept
        as the energy's minimum with its box residual (SolveInfo.energy_minimum)."""
        if max_iter > 0:
            try:
                polished, info = solve_equilibrium(x, h, u_rest, K, loads,
                                                   tol=self._params["solver.tolerance"],
                                                   max_iter=max_iter)
                if _max_turn(polished.quaternions, x.quaternions) < 0.1:
                    return polished, SolveInfo(iterations + info.iterations, info.residual, True,
                                               time.perf_counter() - t_start)
            except SolverError:
                pass
        return x, SolveInfo(iterations, self._box_residual(x, h, u_rest, K, loads), True,
                            time.perf_counter() - t_start, energy_minimum=True)

    def _energy_step(self, t1, h, u_rest, K, loads):
        """(RodState, SolveInfo) of Newton on the energy from the warm start (relax.newton_energy),
        or (None, None) if that fails (the box scheme's cascade then runs). Every
        ``_BOX_RETRY``-th step the box scheme's Newton is tried from the result, and taken when
        it converges nearby: the shoot is out of the valley."""
        t_start = time.perf_counter()
        try:
            x, iterations, _ = relax.newton_energy(self._guess(t1), h, u_rest, K, loads,
                                                   tol=self._params["solver.energy_tolerance"])
        except SolverError:
            return None, None
        retry = self._steps % _BOX_RETRY == 0
        return self._polished(x, iterations, h, u_rest, K, loads, t_start,
                              min(10, self._params["solver.max_iterations"]) if retry else 0)

    def _box_residual(self, x, h, u_rest, K, loads) -> float:
        """Largest scaled residual of the box scheme (rod.residual) at ``x``."""
        m_ref = float(np.min(K[:, 0])) / float(np.sum(h))
        return float(np.max(np.abs(rod_mod.residual(x, h, u_rest, K, rod_mod.contact_force_mid(
            h, loads), m_ref)[0])))

    def _advance_once(self, dt: float, snap: bool = False) -> dict:
        """One staggered step of length dt; returns the new state without committing it."""
        p = self._params
        t0, t1 = self._t, self._t + dt
        sigma = self._sigma
        k = self._first_active  # elements before k are mature: no growth, no biology fields
        sigma_mid = 0.5 * (sigma[k:-1] + sigma[k + 1:])
        h1, K, loads = self._mechanics_inputs(sigma, t1, k)

        # delayed stimuli and memory variables (§6): fourth-order step (cubic history reads,
        # Gauss–Legendre convolution, exact step averages), or the reference's backward Euler
        # (time_scheme = backward_euler: first order, end-of-step values, for comparison)
        euler = p["time_scheme"] == "backward_euler"
        w_new, mean = {}, {}
        for name in _TROPISMS:
            delay, tau = p[f"{name}.reaction_time"], p[f"{name}.memory_time"]
            if euler:
                s1 = self._hist[name].at(t1 - delay)
                w_new[name] = mean[name] = (tau * self._w[name] + dt * s1) / (tau + dt)
            else:
                w_new[name], mean[name] = _memory_step(self._w[name], self._hist[name],
                                                       t0 - delay, dt, tau)

        # rest curvature (§6): step averages of the memories, exact REGR and oscillator integrals
        # (backward Euler: end-of-step values, oscillator sampled at t1)
        G_int = self._kin.regr_integral_sigma(sigma_mid, t0, t1)
        u_rest = self._u_rest.copy()
        u_rest[k:] += rest_curvature_increment(
            G_int, p["radius"], t0, t1,
            w_grav=mean["gravitropism"], w_prop=mean["proprioception"],
            w_light=mean["phototropism"], beta=p["gravitropism.sensitivity"],
            eta=p["proprioception.sensitivity"], beta_light=p["phototropism.sensitivity"],
            alpha=0.0 if euler else p["oscillator.sensitivity"], period=p["oscillator.period"],
            sense=p["oscillator.sense"])
        if euler and p["oscillator.sensitivity"]:
            v1 = oscillator.oscillator(t1, p["oscillator.period"], p["oscillator.sense"])
            u_rest[k:, :2] += (p["oscillator.sensitivity"] * G_int / p["radius"])[:, None] * v1

        # equilibrium (§3); ``snap``: the branch was lost (a fold), look for a stable one afresh
        if snap:  # go down the energy from where the shoot was (relax.py)
            try:
                rod, info = self._down_the_energy(h1, u_rest, K, loads)
            except SolverError:
                # last resort: a load continuation from straight, which may land on a far
                # branch; the step reports the jump (tip_displacement)
                rod, info = self._continuation_solve(straight_state(h1.shape[0], self._q0),
                                                     h1, u_rest, K, loads)
        else:
            rod, info = None, None
            if self._last_solve.energy_minimum:
                # the last step ended on the energy's minimum where the box scheme has no
                # equilibrium (a nearly free valley): stay on the energy until the box scheme
                # converges again, instead of failing its Newton every step
                rod, info = self._energy_step(t1, h1, u_rest, K, loads)
            if rod is None:
                rod, info = self._solve(self._guess(t1), h1, u_rest, K, loads)
            if _max_turn(self._rod.quaternions, rod.quaternions) > _JUMP:
                # a big move in one step: Newton may have jumped across a fold to a far branch;
                # the shoot goes where the energy leads from where it was (overdamped, §3)
                relaxed, relaxed_info = self._down_the_energy(h1, u_rest, K, loads)
                snap = True  # reported as a snap-through either way: the shoot jumped
                if _max_turn(relaxed.quaternions, rod.quaternions) > 0.1:
                    rod, info = relaxed, relaxed_info

        # statoliths (§7): RK4 under the vertical interpolated (cubic in time) through the last
        # steps; for a stiff ratio dt/τa the exact update with the midpoint vertical
        frames = rod.frames if rod.frames is not None else element_frames(rod.quaternions)
        R0, R1 = self._frames[1][k:], frames[1][k:]
        e1 = statoliths.vertical_in_directors(R1)
        tau_a = p["statolith_time"]
        if p["gravity"] == 0.0:
            h_stat = self._statoliths.copy()  # no vertical to relax to (§7)
        elif tau_a == 0.0:
            h_stat = e1  # direct sensing, h ≡ e
        elif euler:  # vertical at the end of the step, as an implicit step would see it
            h_stat = statoliths.relax_statoliths(self._statoliths, e1, dt, tau_a)
        elif dt > 8.0 * tau_a:
            e_mid = statoliths.vertical_in_directors(R0) + e1
            e_mid /= np.linalg.norm(e_mid, axis=1, keepdims=True)
            h_stat = statoliths.relax_statoliths(self._statoliths, e_mid, dt, tau_a)
        else:
            past = self._hist["vertical"]
            times = list(past.times[-3:]) + [t1]
            samples = [past.at(tk) for tk in times[:-1]] + [e1]
            if kernels.ENABLED:  # the compiled twin of the numpy lines below
                h_stat = kernels.relax_statoliths_lagrange(
                    self._statoliths, np.array(times), np.stack(samples), t0, dt, tau_a, 0.25)
            else:
                def vertical(t):
                    w = _lagrange_weights(times, t)
                    e = sum(wk * ek for wk, ek in zip(w, samples))
                    return e / np.linalg.norm(e, axis=1, keepdims=True)

                h_stat = statoliths.relax_statoliths_moving(self._statoliths, vertical, t0, dt,
                                                            tau_a)
        u1 = frames[0][k:] / h1[k:, None]
        nodes: list = []  # the new node positions, computed only if a lamp needs them

        def positions():
            if not nodes:
                nodes.append(centerline(rod.quaternions, h1, frames=frames))
            return nodes[0]

        stimuli = self._stimuli(h_stat, u1, R1, positions)
        stimuli["vertical"] = e1
        return dict(t=t1, rod=rod, info=info, snapped=snap, u_rest=u_rest, w=w_new, statoliths=h_stat,
                    stimuli=stimuli, h=h1, frames=frames, positions=nodes[0] if nodes else None)

    def _commit(self, new: dict) -> None:
        self._prev = (self._t, self._rod, None if self._prev is None else self._prev[:2])
        self._t = new["t"]
        self._rod = new["rod"]
        self._last_solve = new["info"]
        self._u_rest = new["u_rest"]
        self._w = new["w"]
        self._statoliths = new["statoliths"]
        dt = new["t"] - self._prev[0]
        for name in _HISTORIES:
            self._hist[name].push(new["t"], new["stimuli"][name])
        if 3.5 * dt > self._hist["vertical"].horizon:  # keep the last three steps' verticals
            self._hist["vertical"].set_horizon(3.5 * dt)
        self._steps += 1
        refined = self._refine()
        self._drop_mature()
        if self._coarsen() or refined:
            self._refresh_geometry(None)
        else:
            self._refresh_geometry(new["h"], new["frames"], new["positions"])

    def step(self, dt: float | None = None) -> SolveInfo:
        """Advance by one step (default ``time_step``); returns what the equilibrium solve did.

        A step that would stretch an element past twice ``max_element_length`` is split so the
        refinement keeps up with fast growth. A failed equilibrium solve is retried in 8
        sub-steps, then by descending the energy from the last state (the branch ended at a
        fold: snap-through, §3). Any failure raises a :class:`MorphorodError`
        (:class:`SolverError`, or :class:`StepError` wrapping any other exception) and leaves the
        shoot exactly as it was before the call.
        """
        dt = self._params["time_step"] if dt is None else dt
        if isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating)) \
                or not math.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"time step must be a positive finite number of seconds, got {dt!r}")
        dt = float(dt)
        if dt < MIN_STEP:
            raise StepError(f"step of {dt!r} s is below the shortest meaningful step, "
                            f"MIN_STEP = {MIN_STEP:g} s (shorter ones lose the plant clock's "
                            "digits); the state is unchanged")
        if not self._t + dt <= MAX_TIME:
            raise ValueError(f"time step of {dt:g} s would take plant time past the limit of "
                             f"{MAX_TIME:g} s (10 years)")
        checkpoint = self._checkpoint()
        tip0 = self._positions[-1].copy()
        try:
            n_sub = self._growth_substeps(dt)
            snapped = False
            for _ in range(n_sub):
                snapped |= self._step_once(dt / n_sub)
            if not (np.all(np.isfinite(self._positions)) and np.all(np.isfinite(self._u_rest))
                    and np.all(np.isfinite(self._statoliths))):
                raise StepError("the step produced a non-finite state")
        except BaseException as exc:
            self._rollback(checkpoint)
            if isinstance(exc, MorphorodError) or not isinstance(exc, Exception):
                raise
            raise StepError(f"step of {dt:g} s at t = {self._t:g} s failed ({type(exc).__name__}: "
                            f"{exc}); the state is unchanged") from exc
        self._last_solve = dataclasses.replace(
            self._last_solve, snap_through=snapped,
            tip_displacement=float(np.linalg.norm(self._positions[-1] - tip0)))
        return self._last_solve

    def _growth_substeps(self, dt: float) -> int:
        """Sub-steps so that no element grows past 2 ``max_element_length`` before refinement."""
        p = self._params
        if p["reduced_model"]:
            return 1
        t1 = self._t + dt
        max_len = p["max_element_length"]
        # only growing elements get longer; merged mature ones are long on purpose (mesh.py)
        start = self._first_active if self._graded else 0
        h1 = self._kin.element_lengths_sigma(self._sigma[start:], t1)
        est = start + int(np.sum(np.ceil(h1 / max_len)))
        if est > MAX_ELEMENTS:
            raise StepError(f"growth to t = {t1:g} s needs about {est} elements of at most "
                            f"max_element_length = {max_len:g} m (limit {MAX_ELEMENTS}): shorten "
                            "the step, raise max_element_length or slow the growth clock")
        length1 = float(self._kin.length(t1))
        near_tip = self._kin.material_coordinate_sigma(
            np.array([max(length1 - 0.25 * max_len, 0.0)]), t1)
        if not near_tip[0] > _SIGMA_MIN:
            raise StepError(f"the growth clock at t = {t1:g} s (θ = {float(self._kin.theta(t1)):.4g}"
                            " growth times) has outgrown float material coordinates: the growth "
                            "zone's material points are closer than 1e-290 m to the tip in σ")
        longest = float(np.max(h1))
        if longest <= 2.0 * max_len:
            return 1
        ratio = float(np.max(h1 / self._h[start:]))
        return max(1, math.ceil(math.log(ratio) / math.log(2.0)))

    def _step_once(self, dt: float) -> bool:
        """One step with the retries of :meth:`step`; raises with the state rolled back.
        Returns whether the shoot snapped through (left its branch down the energy)."""
        try:
            new = self._advance_once(dt)
            self._commit(new)
            return new["snapped"]
        except SolverError:
            pass
        checkpoint = self._checkpoint()
        try:
            snapped = False
            for _ in range(8):
                new = self._advance_once(dt / 8.0)
                self._commit(new)
                snapped |= new["snapped"]
            return snapped
        except SolverError as exc:
            self._rollback(checkpoint)
            first = exc
        try:  # the equilibrium branch ended (a fold: the shoot snaps through, §3)
            self._commit(self._advance_once(dt, snap=True))
            return True
        except SolverError:
            self._rollback(checkpoint)
            raise SolverError(f"step of {dt:g} s at t = {self._t:g} s failed even when split "
                              f"into 8 and by descending the energy from the last state: {first}",
                              first.iterations, first.residual) from None

    def _checkpoint(self) -> tuple:
        """O(1) token of the whole state (every field is replaced, never written in place)."""
        return (self._t, self._steps, self._sigma, self._rod, self._prev, self._last_solve,
                self._u_rest, self._w, self._statoliths, self._h, self._frames, self._positions,
                {name: hist.checkpoint() for name, hist in self._hist.items()})

    def _rollback(self, token: tuple) -> None:
        (self._t, self._steps, self._sigma, self._rod, self._prev, self._last_solve,
         self._u_rest, self._w, self._statoliths, self._h, self._frames, self._positions,
         hist) = token
        for name, tok in hist.items():
            self._hist[name].rollback(tok)

    def advance(self, duration: float) -> int:
        """Advance plant time by ``duration`` s in steps of at most ``time_step``; returns the count.

        A failing step raises (see :meth:`step`); the steps before it stay done.
        """
        if isinstance(duration, bool) \
                or not isinstance(duration, (int, float, np.integer, np.floating)) \
                or not math.isfinite(duration) or duration < 0.0:
            raise ValueError(f"duration must be a finite number of seconds >= 0, got {duration!r}")
        target = self._t + float(duration)
        if not target <= MAX_TIME:
            raise ValueError(f"duration {float(duration):g} s would take plant time past the "
                             f"limit of {MAX_TIME:g} s (10 years)")
        dt = self._params["time_step"]
        count = 0
        while target - self._t > 1e-9 * max(1.0, dt):
            n_left = math.ceil((target - self._t) / dt - 1e-9)
            self.step((target - self._t) / n_left)
            count += 1
        return count

    # ------------------------------------------------------------------ the mesh (§4, mesh.py)
    @property
    def _first_active(self) -> int:
        """Index of the first element that still grows (its tip-side node is in the zone):
        memories, statoliths and histories are kept from here on (they act only through G)."""
        return self._sigma.shape[0] - 1 - self._statoliths.shape[0]

    @property
    def _graded(self) -> bool:
        return self._params["mesh.grading"] > 1.0 and not self._params["reduced_model"]

    def _refine(self) -> bool:
        """Split elements longer than ``max_element_length``; carry every field and history.

        On the graded mesh only the growing elements are checked (merged mature ones are long
        on purpose); on the refined mesh every element is, as the initial mesh may be coarse.
        """
        if self._params["reduced_model"]:
            return False
        k = self._first_active
        start = k if self._graded else 0
        split = split_long_elements_sigma(self._kin, self._sigma[start:], self._t,
                                          self._params["max_element_length"])
        if split is None:
            return False
        sigma_new = np.concatenate([self._sigma[:start], split.nodes])
        if sigma_new.shape[0] - 1 > MAX_ELEMENTS:
            raise StepError(f"refinement needs {sigma_new.shape[0] - 1} elements (limit "
                            f"{MAX_ELEMENTS}): raise max_element_length")
        head = np.arange(start)
        node_lo = np.concatenate([head, split.node_left + start])
        node_hi = np.concatenate([head, split.node_right + start])
        node_w = np.concatenate([np.zeros(start), split.node_weight])
        k_new = start + int(np.count_nonzero(split.element_parent < k - start))
        q = self._rod.quaternions
        # node frames: geodesic interpolation between the bracketing old nodes
        rel = quat_log(quat_mul(quat_conj(q[node_lo]), q[node_hi]))
        q_new = quat_mul(q[node_lo], quat_exp(node_w[:, None] * rel))
        m_new = (1.0 - node_w)[:, None] * self._rod.moments[node_lo] \
            + node_w[:, None] * self._rod.moments[node_hi]
        # element fields: linear interpolation in material coordinate between old midpoints
        # (bracketed in −σ, increasing base to tip like S, negation exact)
        mid_old = -0.5 * (self._sigma[:-1] + self._sigma[1:])
        mid_new = -0.5 * (sigma_new[:-1] + sigma_new[1:])

        def interp(a, i_old, i_new):
            lo, hi, w = _bracket(mid_old[i_old:], mid_new[i_new:])
            return (1.0 - w)[:, None] * a[lo] + w[:, None] * a[hi]

        self._u_rest = np.concatenate([self._u_rest[:start],
                                       interp(self._u_rest[start:], start, start)])
        self._w = {name: interp(v, k, k_new) for name, v in self._w.items()}
        hs = interp(self._statoliths, k, k_new)
        self._statoliths = hs / np.linalg.norm(hs, axis=1, keepdims=True)
        lo, hi, w = _bracket(mid_old[k:], mid_new[k_new:])
        for hist in self._hist.values():
            hist.remap_points(lo, hi, w)
        self._sigma = sigma_new
        self._rod = RodState(q_new, m_new)
        self._prev = None  # node count changed: no extrapolation across a refinement
        return True

    def _drop_mature(self) -> None:
        """Forget memories, statoliths and histories of elements that left the growth zone for
        good (their tip-side node is out; exit is monotone in time): with G = 0 they can no
        longer change the rest curvature (§6)."""
        k = self._first_active
        if self._params["reduced_model"]:
            return
        growing = self._kin.in_zone_sigma(self._sigma[k + 1:], self._t)
        drop = int(np.argmax(growing))  # the tip node (σ = 0) is always in the zone
        if drop == 0:
            return
        self._w = {name: v[drop:] for name, v in self._w.items()}
        self._statoliths = self._statoliths[drop:]
        n = self._statoliths.shape[0]
        keep = np.arange(drop, drop + n)
        for hist in self._hist.values():
            hist.remap_points(keep, keep, np.zeros(n))

    def _coarsen(self) -> bool:
        """Merge mature elements up to the graded length (mesh.py); the rest rotation of each
        merged element is the composition of its parts, the frames and moments of the kept
        nodes (and of the previous step, for the warm start) are kept as they are."""
        if not self._graded:
            return False
        p = self._params
        k = self._first_active
        if k < 2:
            return False
        h = self._kin.element_lengths_sigma(self._sigma[:k + 1], self._t)  # frozen in time
        s_nodes = np.concatenate([[0.0], np.cumsum(h)])
        q = self._rod.quaternions
        turn = np.linalg.norm(quat_log(quat_mul(quat_conj(q[:k]), q[1:k + 1])), axis=1)
        if self._bisect_bent(s_nodes, turn, 2.0 * p["mesh.max_rotation"]):
            return True
        c = coarsen_mature(s_nodes, self._u_rest[:k], k, p["max_element_length"],
                           p["mesh.grading"], p["mesh.max_length"], p["mesh.fine_length"],
                           p["mesh.shape_tolerance"], p["mesh.max_rotation"], turn)
        if c is None:
            return False
        keep = np.concatenate([c.keep, np.arange(k + 1, self._sigma.shape[0])])
        self._sigma = self._sigma[keep]
        self._u_rest = np.concatenate([c.rest_curvature, self._u_rest[k:]])
        self._rod = RodState(self._rod.quaternions[keep], self._rod.moments[keep])
        if self._prev is not None:
            def kept(past):
                t_past, state = past
                if state.quaternions.shape[0] != keep[-1] + 1:
                    return None
                return t_past, RodState(state.quaternions[keep], state.moments[keep])
            prev = kept(self._prev[:2])
            older = None if prev is None or self._prev[2] is None else kept(self._prev[2])
            self._prev = None if prev is None else (*prev, older)
        return True

    def _bisect_bent(self, s_nodes: np.ndarray, turn: np.ndarray, limit: float) -> bool:
        """Halve the mature elements that the load bent beyond ``limit`` (rad): each half keeps
        the element's u*, which subdivides its rest helix exactly; frames are interpolated
        geodesically, moments linearly, the new node's σ is the material point at mid-length."""
        long_ = np.diff(s_nodes) > self._params["max_element_length"]
        bent = np.flatnonzero((turn > limit) & long_)
        if bent.size == 0:
            return False
        s_mid = 0.5 * (s_nodes[bent] + s_nodes[bent + 1])
        sigma_mid = np.clip(self._kin.material_coordinate_sigma(s_mid, self._t),
                            self._sigma[bent + 1], self._sigma[bent])
        q, m = self._rod.quaternions, self._rod.moments
        rel = quat_log(quat_mul(quat_conj(q[bent]), q[bent + 1]))
        q_mid = quat_mul(q[bent], quat_exp(0.5 * rel))
        m_mid = 0.5 * (m[bent] + m[bent + 1])
        at = bent + 1  # insert before the element's upper node
        self._sigma = np.insert(self._sigma, at, sigma_mid)
        self._rod = RodState(np.insert(q, at, q_mid, axis=0), np.insert(m, at, m_mid, axis=0))
        self._u_rest = np.insert(self._u_rest, at, self._u_rest[bent], axis=0)
        self._prev = None
        return True

    def subdivided(self, levels: int = 1) -> "Shoot":
        """A copy of this shoot whose mature elements are halved ``levels`` times while longer
        than max_element_length (each piece keeps u*, which subdivides the rest helix exactly;
        stiffness at the pieces' own material points), put at the energy's minimum reached
        from this state
        (relax.minimize_energy). ``levels=0`` only minimizes. For checking how well the graded
        mesh resolves the mature part: compare the tips of ``subdivided(0)`` and
        ``subdivided(2)`` (scripts/benchmark_growing.py). Raises SolverError."""
        if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) \
                or not 0 <= levels <= 8:
            raise ValueError(f"levels must be an integer in [0, 8], got {levels!r}")
        new = copy.deepcopy(self)
        for _ in range(int(levels)):
            k = new._first_active
            if k < 1:
                break
            h = new._kin.element_lengths_sigma(new._sigma[:k + 1], new._t)
            new._bisect_bent(np.concatenate([[0.0], np.cumsum(h)]), np.full(k, np.inf), 0.0)
        h, K, loads = new._mechanics_inputs(new._sigma, new._t, new._first_active)
        x, iterations, _ = relax.minimize_energy(new._rod, h, new._u_rest, K, loads)
        new._rod, new._prev = x, None
        new._last_solve = SolveInfo(iterations, new._box_residual(x, h, new._u_rest, K, loads),
                                    True, 0.0, energy_minimum=True)
        new._refresh_geometry(h)
        return new

    # ------------------------------------------------------------------ geometry cache
    def _refresh_geometry(self, h, frames=None, positions=None) -> None:
        """Cache element lengths, element frames (φ, R_mid) and node positions of the state
        (``positions``: already computed from these ``h`` and ``frames``)."""
        if h is None:
            h = self._kin.element_lengths_sigma(self._sigma, self._t)
        self._h = h
        self._frames = element_frames(self._rod.quaternions) if frames is None else frames
        self._positions = (centerline(self._rod.quaternions, h, frames=self._frames)
                           if positions is None or frames is None else positions)

    # ------------------------------------------------------------------ public properties
    @property
    def params(self) -> ShootParams:
        """The current parameters (runtime changes included; replaced, never mutated)."""
        return self._params

    @property
    def t(self) -> float:
        """Plant time in s since the start of the run."""
        return self._t

    @property
    def steps(self) -> int:
        """Number of accepted time steps since the start (or the loaded state)."""
        return self._steps

    @property
    def length(self) -> float:
        """Current length ℓ(t) in m (§4)."""
        return float(self._kin.length(self._t))

    @property
    def n_elements(self) -> int:
        """Current number of rod elements (growth refinement can add elements)."""
        return self._sigma.shape[0] - 1

    @property
    def initial_elements(self) -> int:
        """Number of elements at t = 0 (what :meth:`reset` starts from again)."""
        return self._n_initial

    @property
    def positions(self) -> np.ndarray:
        """Node positions (N+1, 3) in m, base first."""
        return self._positions.copy()

    @property
    def quaternions(self) -> np.ndarray:
        """Node director frames (N+1, 4) as (x, y, z, w): local x, y, z = d1, d2, d3."""
        return self._rod.quaternions.copy()

    @property
    def tip(self) -> np.ndarray:
        """Apex position (3,) in m, world frame (a copy)."""
        return self._positions[-1].copy()

    @property
    def material_coordinates(self) -> np.ndarray:
        """Material coordinate S of each node (N+1,), m (§2): ``ℓ0 − σ`` of the stored material
        tip distances σ (the nodes closest to the tip of a long run round to ℓ0 in S)."""
        return self._kin.length0 - self._sigma

    @property
    def arclength(self) -> np.ndarray:
        """Current arc length s of each node (N+1,), m (§2)."""
        return np.concatenate([[0.0], np.cumsum(self._h)])

    @property
    def curvature(self) -> np.ndarray:
        """Darboux vector u per element (N, 3) in the director frame, 1/m (§2)."""
        return self._frames[0] / self._h[:, None]

    @property
    def rest_curvature(self) -> np.ndarray:
        """Rest (spontaneous) Darboux vector u* per element (N, 3), 1/m (§6)."""
        return self._u_rest.copy()

    @property
    def statoliths(self) -> np.ndarray:
        """Statolith normal h per element (N, 3), director components (§7); NaN for mature
        elements (before :attr:`first_growing_element`), where it can no longer act."""
        return self._pad(self._statoliths)

    @property
    def memory(self) -> dict:
        """Memory variables w (gravitropism), ŵ (proprioception), wL (phototropism), (N, 2);
        NaN for mature elements, where they are no longer kept."""
        return {k: self._pad(v) for k, v in self._w.items()}

    @property
    def first_growing_element(self) -> int:
        """Index of the first element whose tip-side node is still in the growth zone (§4):
        the biology (memories, statoliths, delay histories) is kept from here to the tip."""
        return self._first_active

    def _pad(self, active: np.ndarray) -> np.ndarray:
        out = np.full((self.n_elements,) + active.shape[1:], np.nan)
        out[self._first_active:] = active
        return out

    @property
    def light(self) -> np.ndarray | None:
        """Unit world vector toward the far light, or None in darkness (§6)."""
        return None if self._light is None else self._light.copy()

    @property
    def last_solve(self) -> SolveInfo:
        """What the latest equilibrium solve did (Newton iterations, residual, wall time)."""
        return self._last_solve

    # ------------------------------------------------------------------ runtime changes
    def set_light(self, direction) -> None:
        """Direction (world frame) toward a far light; None = darkness. Acts from the next step."""
        self._light = normalize_light(direction)

    @property
    def lamps(self) -> dict:
        """Point lamps (§6): ``positions`` (K, 3) m, ``intensities`` (K,) W/sr, ``on`` (K,)."""
        pos, inten, on = self._lamps
        return {"positions": pos.copy(), "intensities": inten.copy(), "on": on.copy()}

    def set_lights(self, positions=None, intensities=1.0, on=None) -> None:
        """Point lamps (docs/model.md §6): positions (K, 3) in m (world), intensities (one or K,
        W/sr, >= 0), on (K booleans, default all on); ``None`` removes them. The far light
        (:meth:`set_light`) stays. Acts from the next step; ``ValueError`` and no change if bad."""
        self._lamps = normalize_lamps(positions, intensities, on)

    def update_params(self, **changes: Any) -> ShootParams:
        """Validate and apply runtime parameter changes; ``ValueError`` and no change if any is bad."""
        for name in changes:
            spec = SPECS.get(name)
            if spec is not None and not spec.runtime:
                raise ValueError(f"parameter '{name}' fixes the initial configuration and cannot "
                                 "change during a run: build a new Shoot (or reset with new params)")
        new = self._params.replace(**changes)
        if new["growth_time"] != self._params["growth_time"]:
            self._kin.set_growth_time(self._t, new["growth_time"])
        for name in _TROPISMS:
            self._hist[name].set_horizon(new[f"{name}.reaction_time"])
        self._params = new
        return new

    def reset_with(self, params: ShootParams, n_elements: int | None = None) -> None:
        """Restart from t = 0 with new parameters (any of them, including read-only ones)."""
        if not isinstance(params, ShootParams):
            raise TypeError("params must be ShootParams")
        old = (self._params, self._n_initial)
        self._params = params
        if n_elements is not None:
            self._n_initial = int(n_elements)
        try:
            self._init_state()
        except Exception:
            self._params, self._n_initial = old
            raise

    # ------------------------------------------------------------------ save / load
    def _state_arrays(self) -> dict:
        d = {
            "t": np.float64(self._t), "steps": np.int64(self._steps),
            "n_initial": np.int64(self._n_initial),
            "sigma": self._sigma, "q": self._rod.quaternions, "m": self._rod.moments,
            "u_rest": self._u_rest, "statoliths": self._statoliths,
            "light": np.zeros(0) if self._light is None else self._light,
            "lamps.positions": self._lamps[0], "lamps.intensities": self._lamps[1],
            "lamps.on": self._lamps[2],
            "has_prev": np.bool_(self._prev is not None),
            "last_solve": np.array([self._last_solve.iterations, self._last_solve.residual,
                                    float(self._last_solve.converged),
                                    self._last_solve.wall_time,
                                    self._last_solve.tip_displacement,
                                    float(self._last_solve.snap_through),
                                    float(self._last_solve.energy_minimum)]),
        }
        if self._prev is not None:
            d["prev_t"] = np.float64(self._prev[0])
            d["prev_q"] = self._prev[1].quaternions
            d["prev_m"] = self._prev[1].moments
            if self._prev[2] is not None:
                d["prev2_t"] = np.float64(self._prev[2][0])
                d["prev2_q"] = self._prev[2][1].quaternions
                d["prev2_m"] = self._prev[2][1].moments
        for name in _TROPISMS:
            d[f"w.{name}"] = self._w[name]
        for name in _HISTORIES:
            for k, v in self._hist[name].state_dict().items():
                d[f"hist.{name}.{k}"] = v
        for k, v in self._kin.state_dict().items():
            d[f"kin.{k}"] = v
        return {k: np.array(v, copy=True) for k, v in d.items()}

    def _restore(self, d: dict) -> None:
        self._t = float(d["t"])
        self._steps = int(d["steps"])
        self._n_initial = int(d["n_initial"])
        self._sigma = np.array(d["sigma"])
        self._rod = RodState(np.array(d["q"]), np.array(d["m"]))
        self._u_rest = np.array(d["u_rest"])
        self._statoliths = np.array(d["statoliths"])
        self._light = None if d["light"].size == 0 else np.array(d["light"])
        self._lamps = (normalize_lamps(d["lamps.positions"], d["lamps.intensities"], d["lamps.on"])
                       if "lamps.positions" in d else normalize_lamps(None))
        older = ((float(d["prev2_t"]), RodState(np.array(d["prev2_q"]), np.array(d["prev2_m"])))
                 if "prev2_t" in d else None)
        self._prev = ((float(d["prev_t"]), RodState(np.array(d["prev_q"]), np.array(d["prev_m"])),
                       older) if bool(d["has_prev"]) else None)
        ls = d["last_solve"]
        extra = (float(ls[4]), bool(ls[5])) if ls.shape[0] >= 6 else ()
        extra += (bool(ls[6]),) if ls.shape[0] >= 7 else ()
        self._last_solve = SolveInfo(int(ls[0]), float(ls[1]), bool(ls[2]), float(ls[3]), *extra)
        self._w = {name: np.array(d[f"w.{name}"]) for name in _TROPISMS}
        n_el, n_active = self._sigma.shape[0] - 1, self._statoliths.shape[0]
        if not (1 <= n_active <= n_el and self._u_rest.shape[0] == n_el
                and all(w.shape[0] == n_active for w in self._w.values())):
            raise ValueError(f"state file: inconsistent mesh ({n_el} elements, statoliths for "
                             f"{n_active}, rest curvature for {self._u_rest.shape[0]})")
        self._hist = {}
        for name in _HISTORIES:
            prefix = f"hist.{name}."
            sub = {k[len(prefix):]: np.array(v) for k, v in d.items() if k.startswith(prefix)}
            self._hist[name] = DelayHistory.from_state_dict(sub)
        kin = {k[4:]: np.array(v) for k, v in d.items() if k.startswith("kin.")}
        self._kin = GrowthKinematics.from_state_dict(kin)
        p = self._params
        base = np.asarray(p["base_direction"], float)
        self._q0 = quat_from_two_vectors(_Z, base / np.linalg.norm(base))
        self._refresh_geometry(None)

    def save(self, path) -> None:
        """Write the complete state (fields, histories, parameters) to an ``.npz`` file."""
        arrays = self._state_arrays()
        arrays["format"] = np.array(_FORMAT)
        arrays["params"] = np.array(json.dumps(self._params.to_dict()))
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)

    @classmethod
    def load(cls, path) -> "Shoot":
        """A shoot restored from :meth:`save`; it continues bit-for-bit like the original."""
        with np.load(path, allow_pickle=False) as data:
            d = {k: data[k] for k in data.files}
        fmt = str(d.get("format", ""))
        if fmt not in _READS:
            if fmt.startswith("morphorod-shoot-"):
                raise ValueError(f"{path}: state file format {fmt!r} is no longer supported (this "
                                 f"version reads {_FORMAT!r}, which stores material points by "
                                 "their distance from the tip σ = ℓ0 − S): re-run and save again")
            raise ValueError(f"{path}: not a morphorod state file (format {_FORMAT})")
        try:
            values = json.loads(str(d["params"]))
            if not isinstance(values, dict):
                raise ValueError("the parameters are not a table")
            params = ShootParams({k: tuple(v) if isinstance(v, list) else v
                                  for k, v in values.items()})
            _check_state(d, params)
            shoot = cls.__new__(cls)
            shoot._params = params
            shoot._inputs_cache = None
            shoot._restore(d)
        except KeyError as exc:
            raise ValueError(f"{path}: corrupt state file: missing {exc}") from None
        except Exception as exc:  # noqa: BLE001 - every failure is the file's: one clear message
            raise ValueError(f"{path}: corrupt state file: {exc}") from None
        kernels.load()
        return shoot


def _check_state(d: dict, params: ShootParams) -> None:
    """Refuse a state whose values a run cannot have produced (ValueError naming the field)."""
    def arr(key, shape, unit=False, what="finite"):
        a = np.asarray(d[key])
        if not np.issubdtype(a.dtype, np.number) or a.shape != shape:
            raise ValueError(f"'{key}' must be a numeric array of shape {shape}, got "
                             f"{a.dtype} {a.shape}")
        a = a.astype(float)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"'{key}' must be {what}: it holds NaN or inf")
        if unit and a.size and np.max(np.abs(np.linalg.norm(a, axis=-1) - 1.0)) > 1e-6:
            raise ValueError(f"'{key}' must hold unit vectors")
        return a

    t = float(arr("t", ()))
    if not 0.0 <= t <= MAX_TIME:
        raise ValueError(f"'t' must be a plant time in [0, {MAX_TIME:g}] s, got {t!r}")
    if int(arr("steps", ())) < 0:
        raise ValueError("'steps' must be >= 0")
    if not 2 <= int(arr("n_initial", ())) <= 100_000:
        raise ValueError("'n_initial' must be an element count in [2, 100000]")
    sigma = np.asarray(d["sigma"])
    n = sigma.shape[0] - 1 if sigma.ndim == 1 else -1
    if not 2 <= n <= MAX_ELEMENTS:
        raise ValueError(f"'sigma' must hold 3 to {MAX_ELEMENTS + 1} node coordinates")
    sigma = arr("sigma", (n + 1,))
    if np.any(np.diff(sigma) >= 0.0) or sigma[-1] != 0.0 or sigma[0] > params["length"] \
            or sigma[0] <= 0.0:
        raise ValueError("'sigma' must decrease strictly from the base (<= length) to 0 at the tip")
    arr("q", (n + 1, 4), unit=True)
    arr("m", (n + 1, 3))
    arr("u_rest", (n, 3))
    stat = np.asarray(d["statoliths"])  # the active (growing) elements at the tip only
    n_active = stat.shape[0] if stat.ndim == 2 else -1
    if not 1 <= n_active <= n:
        raise ValueError(f"'statoliths' must hold 1 to {n} elements")
    arr("statoliths", (n_active, 3), unit=True)
    for name in _TROPISMS:
        arr(f"w.{name}", (n_active, 2))
    light = np.asarray(d["light"])
    if light.size:
        arr("light", (3,), unit=True, what="a finite unit vector (or empty for darkness)")
    if "lamps.positions" in d:
        normalize_lamps(d["lamps.positions"], d["lamps.intensities"], d["lamps.on"])
    if bool(np.asarray(d["has_prev"])):
        if not float(arr("prev_t", ())) < t:
            raise ValueError("'prev_t' must be before 't'")
        arr("prev_q", np.asarray(d["prev_q"]).shape, unit=True)
        arr("prev_m", np.asarray(d["prev_m"]).shape)
        if "prev2_t" in d:
            if not float(arr("prev2_t", ())) < float(np.asarray(d["prev_t"])):
                raise ValueError("'prev2_t' must be before 'prev_t'")
            arr("prev2_q", np.asarray(d["prev2_q"]).shape, unit=True)
            arr("prev2_m", np.asarray(d["prev2_m"]).shape)
    ls = arr("last_solve", np.asarray(d["last_solve"]).shape)
    if ls.ndim != 1 or ls.size < 4:
        raise ValueError("'last_solve' must hold at least 4 numbers")
    for name in _HISTORIES:
        times = np.asarray(d[f"hist.{name}.times"])
        values = np.asarray(d[f"hist.{name}.values"])
        if times.ndim != 1 or values.ndim != 3 or values.shape[:2] != (times.size, n_active):
            raise ValueError(f"'hist.{name}' must hold samples for the {n_active} active "
                             "elements")
        arr(f"hist.{name}.times", times.shape)
        arr(f"hist.{name}.values", values.shape)
        if not float(np.asarray(d[f"hist.{name}.times"])[-1]) == t:
            raise ValueError(f"'hist.{name}' must end at t = {t:g} s")


_BOX_RETRY = 8  # steps on the energy (a kept minimum) between tries of the box scheme
_EXTRAPOLATION_TURN = 0.2  # rad: a frame turning more than this in a step is not extrapolated
_JUMP = 0.5  # rad: a node frame turning more than this in one step triggers the fold check


def _extrapolate_quadratic(a, b, c, t1: float, max_rotation: float):
    """The quadratic (Lagrange) through the states (t, RodState) a, b, c at t1: frames in the
    body-frame rotations relative to c, d(t) with d(t_c) = 0, q = q_c exp(d(t1)) (base kept),
    moments componentwise. Returns (q, m, status): status 1 (no result) if a frame turned more
    than ``max_rotation`` from b to c, 2 from a to b."""
    (ta, sa), (tb, sb), (tc, sc) = a, b, c
    la = (t1 - tb) * (t1 - tc) / ((ta - tb) * (ta - tc))
    lb = (t1 - ta) * (t1 - tc) / ((tb - ta) * (tb - tc))
    lc = (t1 - ta) * (t1 - tb) / ((tc - ta) * (tc - tb))
    if kernels.ENABLED:  # the compiled twin of the lines below
        return kernels.extrapolate_quadratic(sa.quaternions, sb.quaternions, sc.quaternions,
                                             sa.moments, sb.moments, sc.moments, la, lb, lc,
                                             max_rotation)
    qc_inv = quat_conj(sc.quaternions)
    db = quat_log(quat_mul(qc_inv, sb.quaternions))
    if np.max(np.linalg.norm(db, axis=1)) > max_rotation:
        return None, None, 1
    if _max_turn(sa.quaternions, sb.quaternions) > max_rotation:
        return None, None, 2
    d = la * quat_log(quat_mul(qc_inv, sa.quaternions)) + lb * db
    q = quat_mul(sc.quaternions, quat_exp(d))
    q[0] = sc.quaternions[0]
    return q, la * sa.moments + lb * sb.moments + lc * sc.moments, 0


def _max_turn(qa: np.ndarray, qb: np.ndarray) -> float:
    """Largest rotation angle (rad) between corresponding node frames of two states."""
    if qa.shape != qb.shape:
        return 0.0
    if kernels.ENABLED:  # the compiled twin of the line below
        return kernels.max_turn(qa, qb)
    return float(np.max(np.linalg.norm(quat_log(quat_mul(quat_conj(qa), qb)), axis=1)))


def _bracket(x_old: np.ndarray, x_new: np.ndarray):
    """Indices and weights for linear interpolation of x_new within sorted x_old (clamped ends)."""
    hi = np.clip(np.searchsorted(x_old, x_new, side="right"), 1, x_old.shape[0] - 1)
    lo = hi - 1
    span = x_old[hi] - x_old[lo]
    w = np.clip((x_new - x_old[lo]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    return lo, hi, w
