"""Fixtures shared by the ROS tests."""

import pytest


@pytest.fixture
def graph():
    """An initialized rclpy context in a fresh DDS domain, closed after the test."""
    from ros_helpers import RosGraph

    g = RosGraph()
    yield g
    g.close()
