"""Fixtures shared by the ROS tests."""

import signal

import pytest


@pytest.fixture(autouse=True)
def _stop_signals_restored():
    """A test that runs a node's main() in this process leaves SIGINT/SIGTERM ignored (its
    shutdown does, on purpose); put them back so later tests and their children see the
    defaults (an ignored SIGINT is inherited by every child process)."""
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, handler in saved.items():
        if signal.getsignal(sig) != handler and handler is not None:
            signal.signal(sig, handler)


@pytest.fixture
def graph():
    """An initialized rclpy context in a fresh DDS domain, closed after the test."""
    from ros_helpers import RosGraph

    g = RosGraph()
    yield g
    g.close()


_LOWEST = {"gap": None, "radius": None}


@pytest.fixture(autouse=True, scope="session")
def _record_lowest_contact_gap():
    """Record the smallest gap (relative to the radius) of every contact solve in this test
    process (docs/model.md §12: never below −1 %), reported at the end of the run."""
    try:
        from morphorod_core.mechanics import equilibrium
    except ImportError:  # pragma: no cover
        yield
        return
    original = equilibrium.check_penetration

    def recording(scene, found):
        r = float(scene.radii.min())
        if found.count and (_LOWEST["gap"] is None or found.min_gap / r < _LOWEST["gap"]):
            _LOWEST["gap"], _LOWEST["radius"] = found.min_gap / r, r
        return original(scene, found)

    equilibrium.check_penetration = recording
    yield
    equilibrium.check_penetration = original


def pytest_terminal_summary(terminalreporter):
    if _LOWEST["gap"] is not None:
        terminalreporter.write_line(
            f"contact: the smallest gap of any contact solve in this run was "
            f"{_LOWEST['gap']:+.4f} × the radius (r = {_LOWEST['radius']:g} m; bound −0.01)")
