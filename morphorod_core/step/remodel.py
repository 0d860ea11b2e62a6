"""Stage *remodel* (docs/model.md §6): the rest curvature u* that differential growth writes.

u* of the growing elements changes by the step averages of the memories, the exact oscillator
integral and the exact integral of the local REGR (backward Euler: end-of-step values,
oscillator sampled at t1). A new curvature source (thickening, a touch response) is a new
term here, with its memory from the sense stage.
"""

from __future__ import annotations

import numpy as np

from ..biology import oscillator
from ..biology.differential_growth import rest_curvature_increment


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
        alpha=0.0 if euler else p["oscillator.sensitivity"], period=p["oscillator.period"],
        sense=p["oscillator.sense"])
    if euler and p["oscillator.sensitivity"]:
        v1 = oscillator.oscillator(t1, p["oscillator.period"], p["oscillator.sense"])
        u_rest[k:, :2] += (p["oscillator.sensitivity"] * G_int / p["radius"])[:, None] * v1
    return u_rest
