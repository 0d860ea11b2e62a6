"""Compiled (numba) versions of the hot loops; the numpy code they mirror stays the oracle.

The per-step cost of a short rod (N ≲ 500) is not arithmetic but the Python and numpy call
overhead of many small array operations. The Newton solve of the rod statics (docs/model.md §3,
``rod._newton``: residual, exact band Jacobian, band LU with partial pivoting as LAPACK's
``dgbtf2``/``dgbtrs``, trust region and backtracking) therefore runs here as one compiled loop
over the elements. The package mirrors the numpy code: ``rod.py`` (with the rotation helpers),
``relax.py``, ``equilibrium.py`` (warm start), ``statoliths.py``, ``phototropism.py``, each beside
the numpy module of that name, and ``test/test_kernels.py`` compares the two to round-off.

numba is optional: without it (or with ``MORPHOROD_KERNELS=numpy`` in the environment)
:data:`ENABLED` is False and the numpy path runs. Compiled code is cached on disk
(``cache=True``), so only the first use on a machine pays the compilation (a few seconds).
"""

from __future__ import annotations

import os
import warnings

import numpy as np

from .equilibrium import extrapolate, extrapolate_quadratic, max_turn
from .phototropism import lamp_stimulus
from .relax import banded_hessian, energy_gradient
from .rod import (NOT_CONVERGED, OK, SINGULAR, band_jacobian, band_lu, band_solve, centerline,
                  newton, numba, residual)
from .statoliths import relax_statoliths_lagrange

__all__ = ["ENABLED", "load", "OK", "NOT_CONVERGED", "SINGULAR", "residual", "band_jacobian",
           "band_lu", "band_solve", "newton", "centerline", "extrapolate", "extrapolate_quadratic",
           "max_turn", "relax_statoliths_lagrange", "lamp_stimulus", "energy_gradient",
           "banded_hessian"]

#: the compiled kernels are used (numba importable and not disabled by MORPHOROD_KERNELS=numpy)
ENABLED = numba is not None and os.environ.get("MORPHOROD_KERNELS", "").lower() != "numpy"

_loaded = False


def load() -> None:
    """Compile or load from the disk cache every kernel now (once per process), with the types
    the shoot calls them with: the cost (~0.1–0.5 s from the cache, seconds to compile) falls
    on building the first shoot, not on its first step (a node's first tick)."""
    global _loaded, ENABLED
    if _loaded or not ENABLED:
        return
    try:
        _call_each()
    except Exception as exc:  # a broken numba/llvmlite install: run the numpy code instead
        ENABLED = False
        warnings.warn(f"morphorod: compiled kernels unavailable ({type(exc).__name__}: {exc}); "
                      "running the numpy code", RuntimeWarning, stacklevel=2)
    _loaded = True


def _call_each() -> None:
    n = 2
    q = np.zeros((n + 1, 4))
    q[:, 3] = 1.0
    m = np.zeros((n + 1, 3))
    h = np.full(n, 0.5)
    zeros = np.zeros((n, 3))
    K = np.ones((n, 3))
    newton(q, m, h, zeros, K, zeros, 1.0, 1e-10, 5, 0.5)
    phi = np.zeros((n, 3))
    Rm = np.zeros((n, 3, 3))
    Rm[:] = np.eye(3)
    centerline(phi, Rm, h, np.zeros(3))
    extrapolate(q, q, m, m, 1.0)
    extrapolate_quadratic(q, q, q, m, m, m, 1.0, 1.0, 1.0, 0.2)
    max_turn(q, q)
    up = np.zeros((n, 3))
    up[:, 2] = 1.0
    relax_statoliths_lagrange(up, np.array([0.0, 1.0]), np.stack([up, up]), 0.0, 1.0, 1.0, 0.25)
    lamp_stimulus(np.zeros((n + 1, 3)), Rm, np.zeros(3), np.ones((1, 3)), np.ones(1), 1e-3, 0.0,
                  np.zeros((n, 2)))
    energy_gradient(q, h, zeros, K, zeros)
    banded_hessian(q, h, zeros, K, zeros, 1e-6)
