"""The library's error types: what a caller (the node, the CLI, a script) catches and reports.

Every failure of a step surfaces as a :class:`MorphorodError` and leaves the shoot exactly as it
was before the step (the last good state). Bad input is a ``ValueError`` naming the parameter.
"""

from __future__ import annotations


class MorphorodError(RuntimeError):
    """Base of the errors a :class:`~morphorod_core.shoot.Shoot` raises with its state kept."""


class SolverError(MorphorodError):
    """The equilibrium solve did not converge; the caller's state is left unchanged."""

    def __init__(self, message: str, iterations: int = 0, residual: float = float("nan")):
        super().__init__(message)
        self.iterations = iterations
        self.residual = residual


class StepError(MorphorodError):
    """A step failed for another reason (refinement, a non-finite state, an internal error);
    the shoot keeps its last good state. ``__cause__`` holds the original exception."""


class StateFileError(MorphorodError, ValueError):
    """A state file cannot be read or written: ``path`` and ``reason`` (in words); the message
    names the path once. Nothing was written, or the shoot was not changed."""

    def __init__(self, path: str, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path = path
        self.reason = reason


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by an interrupt (Ctrl-C, or SIGTERM turned into one by the CLI): still a
    ``KeyboardInterrupt`` for whoever does not catch it, but ``record`` holds what was computed
    (:func:`morphorod_core.scenarios.simulate`), so that the caller can keep it."""

    def __init__(self, record):
        super().__init__(record.stopped)
        self.record = record
