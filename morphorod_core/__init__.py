"""morphorod_core: a growing plant shoot as a 3D morphoelastic Kirchhoff rod (pure numpy/scipy).

See docs/model.md for the physics; the public API is :class:`ShootParams` and :class:`Shoot`.
"""

from .parameters import PARAMETERS, ShootParams, Spec
from .errors import MorphorodError, SolverError, StateFileError, StepError
from .analysis.recording import load_run
from .mechanics.rod import SolveInfo
from .shoot import Shoot

__all__ = ["PARAMETERS", "Shoot", "ShootParams", "Spec", "SolveInfo", "SolverError",
           "MorphorodError", "StateFileError", "StepError", "load_run"]
from ._version import __version__  # noqa: E402
