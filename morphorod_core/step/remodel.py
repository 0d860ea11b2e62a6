"""Stage *remodel* (docs/model.md §6): the rest curvature u* that differential growth writes.

u* of the growing elements changes by the step averages of the memories, the exact oscillator
integral and the exact integral of the local REGR (backward Euler: end-of-step values,
oscillator sampled at t1). A new curvature source (thickening, a touch response) is a new
term here, with its memory from the sense stage.
"""

from __future__ import annotations

import math

import numpy as np

from ..biology import oscillator
from ..biology.differential_growth import rest_curvature_increment
from ..parameters import SPECS


def rest_curvature(params, state, mean: dict, dt: float) -> np.ndarray:
    """u* at the end of the step (N, 3); ``mean``: the memories' step averages (sense)."""
    p = params
    euler = p["time_scheme"] == "backward_euler"
    t0, t1 = state.t, state.t + dt
    sigma, k = state.sigma, state.first_active
    sigma_mid = 0.5 * (sigma[k:-1] + sigma[k + 1:])
    G_int = state.kin.regr_integral_sigma(sigma_mid, t0, t1)
    u_rest = state.u_rest.copy()
    u_rest[k:] += rest_curvature_increment(
        G_int, p["radius"], t0, t1,
        w_grav=mean["gravitropism"], w_prop=mean["proprioception"],
        w_light=mean["phototropism"], beta=p["gravitropism.sensitivity"],
        eta=p["proprioception.sensitivity"], beta_light=p["phototropism.sensitivity"],
        w_touch=mean["touch"], beta_touch=p["touch.sensitivity"],
        alpha=0.0 if euler else p["oscillator.sensitivity"], period=p["oscillator.period"],
        sense=p["oscillator.sense"])
    if euler and p["oscillator.sensitivity"]:
        v1 = oscillator.oscillator(t1, p["oscillator.period"], p["oscillator.sense"])
        u_rest[k:, :2] += (p["oscillator.sensitivity"] * G_int / p["radius"])[:, None] * v1
    return u_rest


def initial_rest_curvature(params, n: int, fn=None) -> np.ndarray:
    """u*(0) on each of the n initial elements (§6): the parameter ``rest_curvature``, or
    ``fn(S)`` at the element midpoints S. ``ValueError`` if it is not finite, above 1e3 1/m, or
    turns an element by more than 1 rad (the mesh cannot hold it)."""
    p = params
    if fn is None:
        u = np.tile(np.asarray(p["rest_curvature"], float), (n, 1))
    else:
        if any(p["rest_curvature"]):
            raise ValueError("parameter 'rest_curvature': give the initial rest curvature "
                             "either as the parameter or as a function, not both")
        sigma = np.linspace(p["length"], 0.0, n + 1)  # the initial nodes (driver.start)
        S = p["length"] - 0.5 * (sigma[:-1] + sigma[1:])
        try:
            u = np.array(fn(S), dtype=float)
        except Exception as exc:  # noqa: BLE001 - the user's function: one clear message
            raise ValueError(f"rest_curvature function failed: {type(exc).__name__}: "
                             f"{exc}") from None
        if u.shape != (n, 3) or not np.all(np.isfinite(u)):
            raise ValueError(f"rest_curvature function must give finite (n, 3) = ({n}, 3) "
                             f"curvatures (1/m) for the element midpoints, got {u.shape}")
        if np.max(np.linalg.norm(u, axis=1)) > SPECS["rest_curvature"].high:
            raise ValueError(f"rest_curvature function: |u*| must be <= "
                             f"{SPECS['rest_curvature'].high:g} 1/m")
    turn = np.linalg.norm(u, axis=1) * p["length"] / n
    if np.max(turn) > 1.0:
        worst = float(np.max(np.linalg.norm(u, axis=1)))
        raise ValueError(f"parameter 'rest_curvature': |u*| = {worst:g} 1/m turns an initial "
                         f"element by {np.max(turn):.3g} rad (at most 1): use n_elements >= "
                         f"{math.ceil(worst * p['length'])}")
    return u
