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
