"""Tip-growth kinematics (docs/model.md §4) in closed form, on a growth clock whose rate may change.

A material point is followed through its normalized distance from the tip ``x = (ℓ − s)/ℓg``.
Under the growth law of §4 every point obeys the autonomous ODE ``dx/dθ = Φ(x)`` on the *growth
clock* ``θ(t) = ∫ dt/τg``, where ``Φ(x) = ∫_0^min(x,1) F`` and ``F`` is the REGR profile over the
zone, measured from the tip and normalized to ``∫_0^1 F = 1`` (so ``Φ ≡ 1`` for mature points).
With the clock-time function ``T`` (``T′ = 1/Φ``, ``T(1) = 0``, ``T(x) = x − 1`` for ``x ≥ 1``)
the motion is ``x(S, θ) = T⁻¹(T(x0(S)) + θ)``, ``x0 = (ℓ0 − S)/ℓg``, and everything follows:
length ``ℓ = ℓg x(0, θ)``, map ``s = ℓg (x(0, θ) − x(S, θ))``, stretch ``γ = Φ(x)/Φ(x0)``, exit
clock ``θ* = −T(x0)``, and the exact REGR integral ``∫ G dt = ln Φ(x(θ1)) − ln Φ(x(θ0))``.
Because only θ enters, changing τg at run time (:meth:`GrowthClock.set_growth_time`) keeps the
map continuous and exact.

Precision note: material coordinates ``S`` are floats near ℓ0 at the tip, so material points
closer to the tip than ~``ulp(ℓ0)`` cannot be told apart; with refinement to a fixed current
element length ``h`` this limits S-based runs to about ``τg ln(h / ulp(ℓ0))`` (≈ 32 τg for
ℓ0 = 6.8 cm, h = 1 mm; tip element lengths lose 0.1 % from about 25 τg). Every method therefore
has a twin ``*_sigma`` indexed by ``σ = ℓ0 − S``, the material distance from the tip (the
kinematics needs ``x0 = σ/ℓg`` anyway), which keeps full relative precision down to the float
range: the shoot (``state.ShootState``) stores σ. σ node arrays are given **base first**
(σ strictly decreasing), the order of every node field, so element lengths come out positive.
The mesh on these points (refinement of the zone, coarsening of the mature part) is
:mod:`morphorod_core.mechanics.mesh`.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import numpy as np

from .profiles import (_EPS, PROFILES, BellProfile, LinearProfile, Profile, TabulatedProfile,
                       UniformProfile, _f64, _out, make_profile)

__all__ = [
    "Profile", "UniformProfile", "LinearProfile", "BellProfile", "TabulatedProfile",
    "make_profile", "PROFILES", "GrowthClock", "GrowthKinematics",
]


# ============================================================================ growth clock (§4)
def _check_tau(tau_g) -> float:
    if isinstance(tau_g, bool):
        raise ValueError(f"growth time must be a number of seconds > 0, got {tau_g!r}")
    try:
        tau = float(tau_g)
    except (TypeError, ValueError):
        raise ValueError(f"growth time must be a number of seconds > 0, got {tau_g!r}") from None
    if not (math.isfinite(tau) and tau > 0.0):
        raise ValueError(f"growth time must be finite and > 0 s, got {tau_g!r}")
    return tau


class GrowthClock:
    """Growth clock θ(t) = ∫ dt/τg (§4): piecewise linear in t, one segment per τg setting.

    Before the first breakpoint (t = 0) θ extrapolates with the initial rate, so points that
    start mature get the negative exit times of §4.
    """

    def __init__(self, growth_time: float, t0: float = 0.0):
        self._t = np.array([float(t0)])
        self._theta = np.array([0.0])
        self._tau = np.array([_check_tau(growth_time)])

    @property
    def growth_time(self) -> float:
        """τg in effect from the last breakpoint on."""
        return float(self._tau[-1])

    @property
    def breakpoints(self) -> np.ndarray:
        """Times at which τg was (re)set, the first being the start of the clock."""
        return self._t.copy()

    def set_growth_time(self, t: float, tau_g: float) -> None:
        """From time ``t`` on the clock runs at 1/``tau_g``; θ stays continuous at ``t``.

        ``t`` must not precede the last breakpoint (the past is not rewritten).
        """
        tau = _check_tau(tau_g)
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"set_growth_time: time must be finite, got {t!r}")
        last = float(self._t[-1])
        if t < last:
            raise ValueError(f"set_growth_time: t = {t!r} s precedes the last change at {last!r} s")
        if tau == self._tau[-1]:
            return
        if t == last:
            self._tau[-1] = tau
            return
        theta = float(self._theta[-1] + (t - last) / self._tau[-1])
        self._t = np.append(self._t, t)
        self._theta = np.append(self._theta, theta)
        self._tau = np.append(self._tau, tau)

    def _segment(self, t: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, None)

    def theta(self, t):
        """θ(t), vectorized."""
        t = _f64(t)
        k = self._segment(t)
        return _out(self._theta[k] + (t - self._t[k]) / self._tau[k])

    def time(self, theta):
        """Inverse t(θ), vectorized; ±inf map to ±inf."""
        theta = _f64(theta)
        k = np.clip(np.searchsorted(self._theta, theta, side="right") - 1, 0, None)
        with np.errstate(invalid="ignore"):
            return _out(self._t[k] + (theta - self._theta[k]) * self._tau[k])

    def growth_time_at(self, t):
        """τg in effect at time t (the new value from a breakpoint on)."""
        return _out(self._tau[self._segment(_f64(t))])

    def state_dict(self) -> dict[str, np.ndarray]:
        """Breakpoints, clock values and growth times (float64 arrays: exact round trip)."""
        return {"times": self._t.copy(), "thetas": self._theta.copy(),
                "growth_times": self._tau.copy()}

    @classmethod
    def from_state_dict(cls, state: Mapping[str, Any]) -> "GrowthClock":
        t = np.array(state["times"], dtype=float).reshape(-1)
        th = np.array(state["thetas"], dtype=float).reshape(-1)
        tau = np.array(state["growth_times"], dtype=float).reshape(-1)
        if not (t.size == th.size == tau.size >= 1) or np.any(np.diff(t) <= 0) \
                or not np.all(tau > 0) or not np.all(np.isfinite(np.concatenate([t, th, tau]))):
            raise ValueError("GrowthClock.from_state_dict: inconsistent clock state")
        clock = cls(float(tau[0]), float(t[0]))
        clock._t, clock._theta, clock._tau = t, th, tau
        return clock

    def __repr__(self) -> str:
        return f"GrowthClock(breakpoints={self._t.tolist()}, growth_times={self._tau.tolist()})"


# ============================================================================ kinematics (§4)
class GrowthKinematics:
    """Closed-form material map of tip growth (§4) for any REGR profile and runtime τg.

    All methods are vectorized over material coordinates ``S ∈ [0, ℓ0]`` and broadcast with
    ``t``; the ``*_sigma`` twins take ``σ = ℓ0 − S`` instead (full precision at the tip, see the
    module docstring). ``reduced=True`` is the reduced model (§4, last bullet): length fixed,
    s = S, γ = 1, the whole organ active with G = 1/τg, no exit.
    """

    def __init__(self, length0: float, zone_length: float, growth_time: float,
                 profile: str | Callable | Profile = "uniform", reduced: bool = False,
                 clock: GrowthClock | None = None):
        for name, v in (("length0", length0), ("zone_length", zone_length)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not (math.isfinite(float(v)) and float(v) > 0.0):
                raise ValueError(f"GrowthKinematics: {name} must be finite and > 0 m, got {v!r}")
        self.length0 = float(length0)
        self.zone_length = float(zone_length)
        self.profile = make_profile(profile)
        self.reduced = bool(reduced)
        self.clock = clock if clock is not None else GrowthClock(growth_time)
        l0, lg = self.length0, self.zone_length
        self._T_base = float(self.profile.T(l0 / lg))
        if l0 >= lg:  # base starts mature: s = S up to ℓ0 − ℓg, ℓ = ℓ0 + ℓg θ
            self._s_frozen0 = l0 - lg
            self._length_mature0 = l0
        else:  # base leaves the zone at θc = −T(ℓ0/ℓg); afterwards ℓ = ℓg (1 + T_base + θ)
            self._s_frozen0 = lg * self._T_base
            self._length_mature0 = lg * (1.0 + self._T_base)

    @classmethod
    def from_params(cls, params) -> "GrowthKinematics":
        """From a :class:`~morphorod_core.parameters.ShootParams` (names of the parameter table)."""
        return cls(params["length"], params["growth_zone_length"], params["growth_time"],
                   profile=params["growth_profile"], reduced=params["reduced_model"])

    # ------------------------------------------------------------------ clock
    def theta(self, t):
        """Growth clock θ(t) = ∫ dt/τg (§4)."""
        return self.clock.theta(t)

    @property
    def growth_time(self) -> float:
        """The current τg (last value set)."""
        return self.clock.growth_time

    def set_growth_time(self, t: float, tau_g: float) -> None:
        """Change τg from time ``t`` on; the map stays continuous (only θ enters it)."""
        self.clock.set_growth_time(t, tau_g)

    # ------------------------------------------------------------------ internals
    def _material(self, S) -> np.ndarray:
        S = _f64(S)
        if np.any(~(S >= 0.0)) or np.any(~(S <= self.length0)):
            raise ValueError(f"material coordinates must lie in [0, ℓ0 = {self.length0:g}] m")
        return S

    def _sigma(self, sigma) -> np.ndarray:
        sigma = _f64(sigma)
        if np.any(~(sigma >= 0.0)) or np.any(~(sigma <= self.length0)):
            raise ValueError("material tip distances σ = ℓ0 − S must lie in "
                             f"[0, ℓ0 = {self.length0:g}] m")
        return sigma

    def _sigma_of(self, S) -> np.ndarray:
        """σ = ℓ0 − S of validated material coordinates (the S-based methods' entry point)."""
        return self.length0 - self._material(S)

    def _state(self, sigma, t):
        """Broadcast σ, θ; return σ, θ, x0 = σ/ℓg, T(x0), y = T(x0) + θ."""
        theta = _f64(self.clock.theta(t))
        sigma, theta = np.broadcast_arrays(sigma, theta)
        x0 = sigma / self.zone_length
        T0 = _f64(self.profile.T(x0))
        return sigma, theta, x0, T0, T0 + theta

    def _length_theta(self, theta: np.ndarray) -> np.ndarray:
        yb = self._T_base + theta
        out = self._length_mature0 + self.zone_length * theta
        z = yb < 0.0
        if np.any(z):
            out = np.where(z, self.zone_length * _f64(self.profile.T_inv(np.where(z, yb, -1.0))),
                           out)
        return out

    def _s_and_d(self, sigma, t, S=None):
        """Arc length s and tip distance d = ℓ − s (accurate near the tip), plus the zone mask,
        at validated σ. ``S`` (same shape, the S-based callers) gives the exact s = S of
        initially mature points; otherwise s = ℓ0 − σ there."""
        sigma, theta, x0, T0, y = self._state(sigma, t)
        S = self.length0 - sigma if S is None else np.broadcast_to(S, sigma.shape)
        if self.reduced:
            return np.array(S, dtype=float), sigma.copy(), np.ones(sigma.shape, bool)
        length = self._length_theta(theta)
        zone = y < 0.0
        init_mature = x0 >= 1.0
        x = _f64(self.profile.T_inv(y))
        d_zone = self.zone_length * x
        s_frozen = self._s_frozen0 - self.zone_length * T0  # θ-free: frozen points stay put
        s = np.where(zone, length - d_zone, np.where(init_mature, S, s_frozen))
        d = np.where(zone, d_zone, length - s)
        return s, d, zone

    def _element_lengths(self, sigma, t, S=None) -> np.ndarray:
        s, d, zone = self._s_and_d(sigma, t, S)
        both = zone[:-1] & zone[1:]
        return np.where(both, d[:-1] - d[1:], np.diff(s))

    def _stretch(self, sigma, t):
        sigma, theta, x0, T0, y = self._state(sigma, t)
        if self.reduced:
            return _out(np.ones(sigma.shape))
        x = _f64(self.profile.T_inv(y))
        tip = x0 == 0.0
        with np.errstate(invalid="ignore", divide="ignore"):
            g = _f64(self.profile.Phi(x)) / _f64(self.profile.Phi(x0))
        return _out(np.where(tip, np.exp(self.profile.tip_rate * theta), g))

    def _in_zone(self, sigma, t):
        sigma, theta, x0, T0, y = self._state(sigma, t)
        if self.reduced:
            return _out(np.ones(sigma.shape, bool))
        return _out(y < 0.0)

    def _regr(self, sigma, t):
        sigma, theta, x0, T0, y = self._state(sigma, t)
        tau = _f64(self.clock.growth_time_at(t))
        if self.reduced:
            return _out(np.broadcast_to(1.0 / tau, sigma.shape).copy())
        F = _f64(self.profile.F(_f64(self.profile.T_inv(y))))
        return _out(F / tau)

    def _regr_integral(self, sigma, t0, t1):
        th0 = _f64(self.clock.theta(t0))
        th1 = _f64(self.clock.theta(t1))
        sigma, th0, th1 = np.broadcast_arrays(sigma, th0, th1)
        if self.reduced:
            return _out(th1 - th0)
        x0 = sigma / self.zone_length
        T0 = _f64(self.profile.T(x0))
        if isinstance(self.profile, UniformProfile):  # G = 1/τg while θ < θ*: clock time in zone
            exit_ = -T0
            return _out(np.minimum(th1, exit_) - np.minimum(th0, exit_))
        sign = np.where(th1 >= th0, 1.0, -1.0)  # evaluate forward in time: exact antisymmetry
        xa = _f64(self.profile.T_inv(T0 + np.minimum(th0, th1)))
        xb = _f64(self.profile.T_inv(T0 + np.maximum(th0, th1)))
        with np.errstate(invalid="ignore", divide="ignore"):
            val = sign * np.log(_f64(self.profile.Phi(xb)) / _f64(self.profile.Phi(xa)))
        return _out(np.where(x0 == 0.0, self.profile.tip_rate * (th1 - th0), val))

    def _exit_time(self, sigma):
        if self.reduced:
            return _out(np.full(sigma.shape, math.inf))
        T0 = _f64(self.profile.T(sigma / self.zone_length))
        return self.clock.time(-T0)

    def _inverse_inputs(self, s, t):
        s, theta = np.broadcast_arrays(_f64(s), _f64(self.clock.theta(t)))
        length = self.length0 if self.reduced else self._length_theta(theta)
        if np.any(~(s >= 0.0)) or np.any(~(s <= length * (1 + 4 * _EPS))):
            raise ValueError("material_coordinate: arc lengths must lie in [0, ℓ(t)]")
        return s, length - s, theta

    def _material_from(self, s: np.ndarray, d: np.ndarray, theta: np.ndarray,
                       sigma: bool = False) -> np.ndarray:
        """S (or σ if ``sigma``) of the point at arc length s / tip distance d (both given, d used
        in the zone, so σ keeps its relative precision at the tip)."""
        l0, lg = self.length0, self.zone_length
        if self.reduced:
            return np.clip(d if sigma else s, 0.0, l0)
        zone = d / lg < 1.0
        pf = self.profile
        with np.errstate(invalid="ignore"):
            x0_zone = _f64(pf.T_inv(_f64(pf.T(np.where(zone, d / lg, 0.5))) - theta))
            x0_frozen = _f64(pf.T_inv((self._s_frozen0 - s) / lg))
        init_mature = (l0 >= lg) & (s <= self._s_frozen0)
        if sigma:
            out = np.where(zone, lg * x0_zone, np.where(init_mature, l0 - s, lg * x0_frozen))
        else:
            out = np.where(zone, l0 - lg * x0_zone, np.where(init_mature, s, l0 - lg * x0_frozen))
        return np.clip(out, 0.0, l0)

    # ------------------------------------------------------------------ the map (§4), in S
    def length(self, t):
        """ℓ(t) (§4): exponential/linear laws for the uniform profile, ℓg x(0, θ) in general."""
        theta = _f64(self.clock.theta(t))
        if self.reduced:
            return _out(np.full(theta.shape, self.length0))
        return _out(self._length_theta(theta))

    def arclength(self, S, t):
        """Current arc length s(S, t) = ℓg (x(0, θ) − x(S, θ)) of material points (§4)."""
        S = self._material(S)
        return _out(self._s_and_d(self.length0 - S, t, S)[0])

    def tip_distance(self, S, t):
        """ℓ(t) − s(S, t), with relative precision near the tip (ℓg x in the zone) as far as
        ``ℓ0 − S`` resolves the point (see :meth:`tip_distance_sigma`)."""
        S = self._material(S)
        return _out(self._s_and_d(self.length0 - S, t, S)[1])

    def element_lengths(self, S_nodes, t) -> np.ndarray:
        """Current lengths of the elements between sorted nodes (tip-distance differences in the
        zone, where arc-length differences would lose digits)."""
        S = self._material(np.asarray(S_nodes, float))
        return self._element_lengths(self.length0 - S, t, S)

    def stretch(self, S, t):
        """Growth stretch γ = ∂s/∂S = Φ(x)/Φ(x0) (§2, §4); exp(F(0) θ) at the tip point."""
        return self._stretch(self._sigma_of(S), t)

    def in_zone(self, S, t):
        """Whether the material points are in the growth zone, x < 1 (§4)."""
        return self._in_zone(self._sigma_of(S), t)

    def regr(self, S, t):
        """Local relative elemental growth rate G = F(x)/τg in the zone, 0 outside (1/s, §4, §6)."""
        return self._regr(self._sigma_of(S), t)

    def regr_integral(self, S, t0, t1):
        """Exact ∫_{t0}^{t1} G dt = ln Φ(x(θ1)) − ln Φ(x(θ0)) per material point (§6 input)."""
        return self._regr_integral(self._sigma_of(S), t0, t1)

    def exit_time(self, S):
        """t*(S): when the point leaves the zone, θ* = −T(x0) (§4); negative for points that
        start mature, +inf for the tip (and for every point in the reduced model)."""
        return self._exit_time(self._sigma_of(S))

    def material_coordinate(self, s, t):
        """Inverse map S(s, t) for current arc lengths 0 ≤ s ≤ ℓ(t) (§4)."""
        return _out(self._material_from(*self._inverse_inputs(s, t)))

    # ------------------------------------------------------------------ the map (§4), in σ
    # The same map indexed by σ = ℓ0 − S ∈ [0, ℓ0], the material distance from the tip, which
    # keeps full relative precision at the tip (x0 = σ/ℓg); ``*_sigma(ℓ0 − S)`` equals the
    # S-based method up to the rounding of ℓ0 − S (bit for bit inside the zone).
    def arclength_sigma(self, sigma, t):
        """Current arc length s of the material points at tip distance σ (§4)."""
        return _out(self._s_and_d(self._sigma(sigma), t)[0])

    def tip_distance_sigma(self, sigma, t):
        """ℓ(t) − s of the material points σ, with full relative precision as σ → 0."""
        return _out(self._s_and_d(self._sigma(sigma), t)[1])

    def element_lengths_sigma(self, sigma_nodes, t) -> np.ndarray:
        """Current lengths of the elements between nodes σ given base first (σ decreasing, the
        order of every node field), so the lengths are positive."""
        return self._element_lengths(self._sigma(np.asarray(sigma_nodes, float)), t)

    def stretch_sigma(self, sigma, t):
        """Growth stretch γ of the material points σ (see :meth:`stretch`)."""
        return self._stretch(self._sigma(sigma), t)

    def in_zone_sigma(self, sigma, t):
        """Whether the material points σ are in the growth zone (§4)."""
        return self._in_zone(self._sigma(sigma), t)

    def regr_sigma(self, sigma, t):
        """Local REGR G of the material points σ, 1/s (see :meth:`regr`)."""
        return self._regr(self._sigma(sigma), t)

    def regr_integral_sigma(self, sigma, t0, t1):
        """Exact ∫_{t0}^{t1} G dt of the material points σ (see :meth:`regr_integral`)."""
        return self._regr_integral(self._sigma(sigma), t0, t1)

    def exit_time_sigma(self, sigma):
        """t* of the material points σ (see :meth:`exit_time`); +inf at σ = 0."""
        return self._exit_time(self._sigma(sigma))

    def material_coordinate_sigma(self, s, t):
        """Inverse map σ(s, t) = ℓ0 − S(s, t) for current arc lengths 0 ≤ s ≤ ℓ(t) (§4)."""
        return _out(self._material_from(*self._inverse_inputs(s, t), sigma=True))

    # ------------------------------------------------------------------ for the mesh (mesh.py)
    def positions_sigma(self, sigma, t, S=None):
        """Arc length s, tip distance d = ℓ − s (accurate near the tip) and the zone mask of the
        material points σ at time t; ``S`` (same shape) gives the exact s = S of initially mature
        points (the S-based refinement)."""
        return self._s_and_d(self._sigma(sigma), t, S)

    def material_from_positions(self, s, d, t, sigma: bool = True) -> np.ndarray:
        """σ (or S if not ``sigma``) of the points at arc length s and tip distance d = ℓ − s at
        time t (d is used in the zone, so σ keeps its relative precision at the tip)."""
        s, d = np.broadcast_arrays(_f64(s), _f64(d))
        theta = np.full(s.shape, float(self.clock.theta(t)))
        return self._material_from(s, d, theta, sigma=sigma)

    def mature_exit_time(self, s):
        """t* of mature points (out of the zone) from their current arc length s (§4, §5).

        A mature point is frozen at ``s = s_frozen0 − ℓg T(x0)`` and left the zone at the clock
        ``θ* = −T(x0)``, so ``θ* = (s − s_frozen0)/ℓg``: the zone base moves at ℓg per unit θ.
        Exact, and cheap enough to evaluate at quadrature points inside coarse elements.
        """
        if self.reduced:
            return _out(np.full(_f64(s).shape, math.inf))
        return self.clock.time((_f64(s) - self._s_frozen0) / self.zone_length)

    # ------------------------------------------------------------------ save / load
    def state_dict(self) -> dict[str, Any]:
        """Flat state (scalars, a string and float64 arrays; exact round trip, npz-friendly).

        A user-callable profile is saved by name only: pass it again to :meth:`from_state_dict`.
        """
        state: dict[str, Any] = {"length0": self.length0, "zone_length": self.zone_length,
                                 "profile": self.profile.name, "reduced": self.reduced}
        for k, v in self.clock.state_dict().items():
            state[f"clock.{k}"] = v
        return state

    @classmethod
    def from_state_dict(cls, state: Mapping[str, Any],
                        profile: str | Callable | Profile | None = None) -> "GrowthKinematics":
        name = str(np.asarray(state["profile"]))
        if profile is None:
            if name not in PROFILES:
                raise ValueError(f"growth profile {name!r} is not a named profile: pass the "
                                 "callable again as profile=")
            profile = name
        clock = GrowthClock.from_state_dict(
            {k: state[f"clock.{k}"] for k in ("times", "thetas", "growth_times")})
        return cls(float(np.asarray(state["length0"])), float(np.asarray(state["zone_length"])),
                   clock.growth_time, profile=profile, reduced=bool(np.asarray(state["reduced"])),
                   clock=clock)

    def __repr__(self) -> str:
        return (f"GrowthKinematics(length0={self.length0!r}, zone_length={self.zone_length!r}, "
                f"profile={self.profile.name!r}, reduced={self.reduced!r}, clock={self.clock!r})")

