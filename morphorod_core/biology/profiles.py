"""The REGR profiles of the growth zone (docs/model.md §4): the shape F, its integral Φ and the
clock-time function T of each, in closed form (uniform, linear, bell) or tabulated (a callable),
and the numerical helpers the kinematics shares (``growth.py``).
"""

from __future__ import annotations

import math
import warnings
from typing import Any, Callable, Mapping

import numpy as np

__all__ = ["Profile", "UniformProfile", "LinearProfile", "BellProfile", "TabulatedProfile",
           "make_profile", "PROFILES"]

_EPS = np.finfo(float).eps

# 32-point Gauss–Legendre rule on [0, 1]: Φ(x) = x ∫_0^1 F(x τ) dτ keeps relative precision at
# small x (no cancellation), and with the same rule for the normalization Φ(1⁻) = 1 exactly.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(32)
_GL_NODES = 0.5 * (_GL_NODES + 1.0)
_GL_WEIGHTS = 0.5 * _GL_WEIGHTS


def _f64(a) -> np.ndarray:
    return np.asarray(a, dtype=float)


def _out(a: np.ndarray):
    """Return 0-d results as numpy scalars, arrays unchanged."""
    return a[()] if a.ndim == 0 else a


def _exprel(z: np.ndarray) -> np.ndarray:
    """expm1(z)/z with the limit 1 at z = 0."""
    z = _f64(z)
    small = np.abs(z) < 1e-5
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        big = np.expm1(z) / np.where(small, 1.0, z)
    return np.where(small, 1.0 + z / 2.0 + z * z / 6.0, big)


def _log1prel(z: np.ndarray) -> np.ndarray:
    """log1p(z)/z with the limit 1 at z = 0 (nan for z ≤ −1)."""
    z = _f64(z)
    small = np.abs(z) < 1e-5
    with np.errstate(invalid="ignore", divide="ignore"):
        big = np.log1p(z) / np.where(small, 1.0, z)
    return np.where(small, 1.0 - z / 2.0 + z * z / 3.0, big)


# ============================================================================ REGR profiles (§4)
class Profile:
    """Shape F of the REGR over the growth zone (§4, paper eq. 2.11), x = distance from the tip / ℓg.

    Public methods are vectorized and handle the zone boundary: ``F`` is 0 outside the zone
    (x ≥ 1), ``Phi`` is 1 there, ``T(x) = x − 1`` for x ≥ 1 and ``T(0) = −∞`` when the tip point
    never leaves the zone. Subclasses implement the ``_zone`` versions for 0 < x < 1 (y < 0).
    """

    name = "profile"
    #: normalized F(0): the stretch of the tip point grows as exp(tip_rate θ)
    tip_rate = 1.0
    #: T(0): −∞ for every profile whose Φ vanishes at least linearly at the tip
    T_tip = -math.inf

    def F(self, x):
        """Normalized REGR profile F(x) for 0 ≤ x < 1, 0 outside the zone (x ≥ 1)."""
        x = _f64(x)
        out = np.zeros(x.shape)
        z = x < 1.0
        if np.any(z):
            out[z] = self._F_zone(np.maximum(x[z], 0.0))
        return _out(out)

    def Phi(self, x):
        """Φ(x) = ∫_0^min(x,1) F: relative speed dx/dθ of a point at tip distance x."""
        x = _f64(x)
        out = np.ones(x.shape)
        z = x < 1.0
        if np.any(z):
            out[z] = self._Phi_zone(np.maximum(x[z], 0.0))
        return _out(out)

    def T(self, x):
        """Clock-time function T(x) = −∫_x^1 dx′/Φ(x′) (x < 1), x − 1 (x ≥ 1); increasing."""
        x = _f64(x)
        out = np.array(x - 1.0, dtype=float)
        z = (x < 1.0) & (x > 0.0)
        if np.any(z):
            out[z] = self._T_zone(x[z])
        out[x == 0.0] = self.T_tip
        return _out(out)

    def T_inv(self, y):
        """Inverse of :meth:`T`: x with T(x) = y; keeps relative precision as x → 0."""
        y = _f64(y)
        out = np.array(1.0 + y, dtype=float)
        z = y < 0.0
        if np.any(z):
            out[z] = self._T_inv_zone(y[z])
        return _out(out)

    # subclass hooks, arguments are 1-D arrays strictly inside the zone
    def _F_zone(self, x):  # pragma: no cover - abstract
        raise NotImplementedError

    def _Phi_zone(self, x):  # pragma: no cover - abstract
        raise NotImplementedError

    def _T_zone(self, x):  # pragma: no cover - abstract
        raise NotImplementedError

    def _T_inv_zone(self, y):  # pragma: no cover - abstract
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class UniformProfile(Profile):
    """F ≡ 1, the default of §4: T = ln x, so zone points move as x0 e^θ (exponential stretch)."""

    name = "uniform"
    tip_rate = 1.0

    def _F_zone(self, x):
        return np.ones_like(x)

    def _Phi_zone(self, x):
        return x

    def _T_zone(self, x):
        return np.log(x)

    def _T_inv_zone(self, y):
        return np.exp(y)


class LinearProfile(Profile):
    """F = 2(1 − x), peak at the tip: Φ = x(2 − x), T = ½ ln(x/(2 − x)), T⁻¹ = 2e^{2y}/(1 + e^{2y})."""

    name = "linear"
    tip_rate = 2.0

    def _F_zone(self, x):
        return 2.0 * (1.0 - x)

    def _Phi_zone(self, x):
        return x * (2.0 - x)

    def _T_zone(self, x):
        return 0.5 * (np.log(x) - np.log(2.0 - x))

    def _T_inv_zone(self, y):
        e = np.exp(2.0 * y)  # y < 0: no overflow; underflow gives the tip x = 0
        return 2.0 * e / (1.0 + e)


class BellProfile(Profile):
    """F = 6x(1 − x), peak mid-zone: Φ = x²(3 − 2x), T = (2/9) ln(x/(3 − 2x)) − 1/(3x) + 1/3.

    The inverse is a Newton iteration in u = 1/x on the convex, decreasing
    ``g(u) = 1/3 − u/3 − (2/9) ln(3u − 2)``, started left of the root so it converges monotonically.
    """

    name = "bell"
    tip_rate = 0.0  # no growth at the very tip: its stretch stays 1

    def _F_zone(self, x):
        return 6.0 * x * (1.0 - x)

    def _Phi_zone(self, x):
        return x * x * (3.0 - 2.0 * x)

    def _T_zone(self, x):
        return (2.0 / 9.0) * (np.log(x) - np.log(3.0 - 2.0 * x)) - 1.0 / (3.0 * x) + 1.0 / 3.0

    def _T_inv_zone(self, y):
        out = np.zeros(y.shape)
        fin = np.isfinite(y)
        if not np.any(fin):
            return out
        yy = y[fin]
        u_lin = 1.0 - 3.0 * yy  # root of g without its log term: right of the root
        u = np.maximum(1.0, u_lin - (2.0 / 3.0) * np.log(3.0 * u_lin - 2.0))  # left of the root
        for _ in range(60):
            r = 1.0 / 3.0 - u / 3.0 - (2.0 / 9.0) * np.log(3.0 * u - 2.0) - yy
            dg = -1.0 / 3.0 - (2.0 / 3.0) / (3.0 * u - 2.0)
            step = r / dg
            u = u - step
            if np.all(np.abs(step) <= 2.0 * _EPS * u):
                break
        out[fin] = 1.0 / u
        return out


class TabulatedProfile(Profile):
    """Any user REGR profile F ≥ 0 on [0, 1] (smooth), normalized numerically (§4, eq. 2.11).

    Φ by a 32-point Gauss rule on [0, x]; T tabulated in ξ = ln x on panels of width 0.25 down to
    x = 1e-15 as Chebyshev antiderivatives of dT/dξ = x/Φ (accurate to round-off for smooth F),
    with the power-law tail Φ ≈ A x^p below; T⁻¹ by bracketed Newton inside the located panel.
    """

    _PANEL = 0.25
    _X_LOW = 1e-15
    _DEG = 24

    def __init__(self, func: Callable, name: str = "custom"):
        if not callable(func):
            raise ValueError(f"growth profile must be a name or a callable F(x), got {func!r}")
        self.name = str(name)
        self._func = func
        raw = self._raw(_GL_NODES)
        self._norm = float(np.dot(_GL_WEIGHTS, raw))
        probe = self._raw(np.linspace(0.0, 1.0, 1001))
        if not (np.all(np.isfinite(probe)) and np.all(np.isfinite(raw))):
            raise ValueError("growth profile F must be finite on [0, 1]")
        if np.any(probe < 0.0) or np.any(raw < 0.0):
            raise ValueError("growth profile F must be >= 0 on [0, 1] (growth only, §4)")
        if not self._norm > 0.0:
            raise ValueError("growth profile F must have a positive integral over [0, 1]")
        self.tip_rate = float(self._raw(np.zeros(1))[0]) / self._norm
        self._build_table()

    def _raw(self, x: np.ndarray) -> np.ndarray:
        x = _f64(x)
        try:
            v = np.asarray(self._func(x), dtype=float)
            v = np.broadcast_to(v, x.shape)
        except Exception:  # not vectorized: fall back to one call per point (build time only)
            v = np.vectorize(lambda a: float(self._func(float(a))), otypes=[float])(x)
        return np.array(v, dtype=float)

    def _F_zone(self, x):
        return self._raw(x) / self._norm

    def _Phi_zone(self, x):
        pts = x[..., None] * _GL_NODES
        vals = self._raw(pts.ravel()).reshape(pts.shape)
        return x * (vals @ _GL_WEIGHTS) / self._norm

    def _g(self, xi: np.ndarray) -> np.ndarray:
        """dT/dξ = x/Φ(x) at ξ = ln x."""
        x = np.exp(xi)
        return x / self._Phi_zone(x)

    def _build_table(self) -> None:
        h = self._PANEL
        K = int(math.ceil(-math.log(self._X_LOW) / h))
        self._K = K
        self._xi_low = -K * h
        n = self._DEG + 1
        u = np.cos(np.pi * (np.arange(n) + 0.5) / n)  # Chebyshev points of the first kind
        left = self._xi_low + h * np.arange(K)
        xi = left[:, None] + 0.5 * h * (u[None, :] + 1.0)
        g = self._g(xi.ravel()).reshape(K, n)
        if not (np.all(np.isfinite(g)) and np.all(g > 0.0)):
            raise ValueError("growth profile: Φ(x) must be positive for x > 0 (F not zero near "
                             "the tip over a whole interval)")
        # Chebyshev coefficients per panel (discrete cosine transform), shape (n, K)
        m = np.arange(n)
        Cmat = (2.0 / n) * np.cos(np.outer(m, np.pi * (np.arange(n) + 0.5) / n))
        Cmat[0] *= 0.5
        coef = Cmat @ g.T
        tail = np.max(np.abs(coef[-3:]), axis=0) / np.maximum(np.abs(coef[0]), 1e-300)
        if np.max(tail) > 1e-11:
            warnings.warn("growth profile: F is not smooth enough for a round-off accurate T "
                          f"table (Chebyshev tail {np.max(tail):.1e})", RuntimeWarning,
                          stacklevel=3)
        self._coef = coef
        # R_k(u) = ∫_1^u g(ξ(u′)) (h/2) du′ ≤ 0, so T = T_right[k] + R_k(u)
        self._anti = np.polynomial.chebyshev.chebint(coef, m=1, lbnd=1.0, scl=0.5 * h, axis=0)
        I = -np.polynomial.chebyshev.chebval(-1.0, self._anti)  # panel integrals, (K,)
        T_right = np.zeros(K)
        T_right[:-1] = -np.cumsum(I[::-1])[:-1][::-1]
        self._T_right = T_right
        self._T_left = T_right - I
        self._I = I
        # tail below x_low: Φ ≈ A x^p (p = 1 if F(0) > 0); T = T_lo + g_lo L exprel(qL), q = 1 − p
        x_lo = math.exp(self._xi_low)
        ph = self._Phi_zone(np.array([x_lo, x_lo / math.e]))
        p = float(np.log(ph[0] / ph[1]))
        if abs(p - round(p)) < 1e-6:  # F ~ x^k at the tip (the usual case): exact exponent
            p = float(round(p))
        self._q = 1.0 - p
        self._T_lo = float(self._T_left[0])
        self._g_lo = float(x_lo / ph[0])
        self.T_tip = -math.inf if self._q <= 0.0 else self._T_lo - self._g_lo / self._q

    def _T_zone(self, x):
        xi = np.log(x)
        out = np.empty(x.shape)
        low = xi < self._xi_low
        if np.any(low):
            L = xi[low] - self._xi_low
            with np.errstate(over="ignore", invalid="ignore"):
                out[low] = self._T_lo + self._g_lo * L * _exprel(self._q * L)
        hi = ~low
        if np.any(hi):
            k = np.clip(((xi[hi] - self._xi_low) / self._PANEL).astype(int), 0, self._K - 1)
            u = 2.0 * (xi[hi] - self._xi_low - k * self._PANEL) / self._PANEL - 1.0
            out[hi] = self._T_right[k] + np.polynomial.chebyshev.chebval(
                u, self._anti[:, k], tensor=False)
        return out

    def _T_inv_zone(self, y):
        out = np.zeros(y.shape)
        low = y < self._T_lo
        if np.any(low):
            Y = (y[low] - self._T_lo) / self._g_lo
            with np.errstate(invalid="ignore", over="ignore"):
                L = Y * _log1prel(self._q * Y)
                xl = np.exp(self._xi_low + L)
            out[low] = np.where(np.isfinite(xl), xl, 0.0)
        hi = ~low
        if np.any(hi):
            yy = y[hi]
            k = np.clip(np.searchsorted(self._T_right, yy, side="left"), 0, self._K - 1)
            a = np.full(yy.shape, -1.0)
            b = np.ones(yy.shape)
            u = np.clip(-1.0 + 2.0 * (yy - self._T_left[k]) / self._I[k], -1.0, 1.0)
            anti, coef = self._anti[:, k], self._coef[:, k]
            for _ in range(50):
                r = self._T_right[k] + np.polynomial.chebyshev.chebval(u, anti, tensor=False) - yy
                a = np.where(r < 0.0, u, a)
                b = np.where(r > 0.0, u, b)
                d = np.polynomial.chebyshev.chebval(u, coef, tensor=False) * (0.5 * self._PANEL)
                un = u - r / d
                bad = ~((un > a) & (un < b))
                un = np.where(bad, 0.5 * (a + b), un)
                done = np.all(np.abs(un - u) <= 4.0 * _EPS)
                u = un
                if done:
                    break
            out[hi] = np.exp(self._xi_low + (k + 0.5 * (u + 1.0)) * self._PANEL)
        return out

    def __repr__(self) -> str:
        return f"TabulatedProfile({self._func!r}, name={self.name!r})"


#: the named profiles of the parameter ``growth_profile`` (§4)
PROFILES: Mapping[str, type] = {"uniform": UniformProfile, "linear": LinearProfile,
                                "bell": BellProfile}


def make_profile(profile: str | Callable | Profile = "uniform") -> Profile:
    """A :class:`Profile` from a name of ``growth_profile`` (§4), a callable F(x) or a Profile."""
    if isinstance(profile, Profile):
        return profile
    if isinstance(profile, str):
        try:
            return PROFILES[profile]()
        except KeyError:
            raise ValueError(f"unknown growth profile {profile!r}; choose one of "
                             f"{', '.join(PROFILES)} or pass a callable F(x)") from None
    if callable(profile):
        return TabulatedProfile(profile)
    raise ValueError(f"growth profile must be a name or a callable F(x), got {profile!r}")
