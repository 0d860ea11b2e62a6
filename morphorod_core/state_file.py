"""State files (``.npz``): writing a shoot's state, reading it back with validation.

The file holds the dict of arrays of ``Shoot._state_arrays()`` (``state.state_arrays``) plus
``format`` and the parameters as JSON; reading checks every field (:func:`_check_state`) and
hands the dict to ``Shoot._restore`` (``state.restore``).
"""

from __future__ import annotations

import json

import numpy as np

from . import kernels
from .biology.phototropism import normalize_lamps
from .parameters import MAX_ELEMENTS, MAX_TIME, ShootParams
from .state import HISTORIES as _HISTORIES, TROPISMS as _TROPISMS

# 2: nodes stored as σ = ℓ0 − S (key "sigma") instead of S; 3: memories, statoliths and
# histories only for the elements from the first growing one on (graded mesh). 2 still loads.
_FORMAT = "morphorod-shoot-3"
_READS = ("morphorod-shoot-2", _FORMAT)


def save(shoot, path) -> None:
    """Write the complete state of ``shoot`` (fields, histories, parameters) to an ``.npz`` file."""
    arrays = shoot._state_arrays()
    arrays["format"] = np.array(_FORMAT)
    arrays["params"] = np.array(json.dumps(shoot._params.to_dict()))
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def load(cls, path):
    """A ``cls`` (Shoot) restored from :func:`save`; it continues bit-for-bit like the original."""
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
