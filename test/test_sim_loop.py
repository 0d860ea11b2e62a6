"""The node's physics worker without ROS: pacing, commands between sub-steps, failures."""

import logging
import threading
import time

import pytest

from morphorod_core.shoot import Shoot
from morphorod_ros.sim_loop import MAX_SUBSTEPS, SimulationLoop, tick_plan


class Log:
    def __init__(self):
        self.lines = []

    def __getattr__(self, level):
        return lambda msg, **kw: self.lines.append((level, msg))


def make_loop(rate=20.0, time_scale=3600.0, n=8):
    published = []
    log = Log()
    loop = SimulationLoop(Shoot(n_elements=n), rate, time_scale, published.append, log)
    return loop, published, log


MIN_DEADLINE = 60.0  # as ros_helpers.MIN_DEADLINE (no rclpy here)


def wait(condition, timeout=10.0):
    """Until ``condition()``: whether it happens at all, so never less than MIN_DEADLINE s."""
    deadline = time.monotonic() + max(timeout, MIN_DEADLINE)
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_tick_plan():
    assert tick_plan(600.0, 10.0, 60.0) == (60.0, 1, 60.0)
    assert tick_plan(3600.0, 20.0, 90.0) == (180.0, 2, 90.0)
    with pytest.raises(ValueError, match="sub-steps"):
        tick_plan(1e6, 1e-300, 90.0)
    with pytest.raises(ValueError, match="sub-steps"):
        tick_plan(3600.0, 10.0, 360.0 / (10 * MAX_SUBSTEPS))
    with pytest.raises(ValueError, match="not a usable plant time"):
        tick_plan(600.0, 5e-324, 60.0)


def test_ticks_publish_exact_plant_times_and_commands_run_between_sub_steps():
    loop, published, _ = make_loop()
    loop.start()
    try:
        wait(lambda: len(published) >= 6, 30)
        # a tick of 180 s = 2 sub-steps of 90 s; one that overran its budget (the first, when
        # numba loads its kernels) was published half-way
        diffs = {round(b.t - a.t, 6) for a, b in zip(published, published[1:])}
        assert diffs <= {90.0, 180.0} and 180.0 in diffs, diffs
        seen = []
        command = loop.call(lambda lp: seen.append(threading.current_thread().name) or 7, 2.0)
        assert command.done.is_set() and command.value == 7
        assert seen == ["morphorod-physics"]  # the worker runs it, not the caller
        command = loop.call(lambda lp: 1 / 0, 2.0)
        assert isinstance(command.error, ZeroDivisionError)  # reported, the worker lives on
        n = len(published)
        wait(lambda: len(published) > n)
    finally:
        assert loop.stop()


def test_a_command_waits_for_the_step_in_progress(monkeypatch):
    loop, published, _ = make_loop()
    real = Shoot.step
    gate = threading.Event()
    started = threading.Event()

    def step(self, dt=None):
        started.set()
        gate.wait(10)
        return real(self, dt)

    monkeypatch.setattr(Shoot, "step", step)
    loop.start()
    try:
        assert started.wait(10)
        command = loop.call(lambda lp: lp.set_paused(True), 0.3)
        assert not command.done.is_set()  # the step goes on ...
        t_before = loop.stable.t
        gate.set()
        assert command.wait(10)  # ... and the pause follows it
        assert loop.paused and loop.shoot.t > t_before
        assert published[-1].t == loop.shoot.t  # the paused state was published
    finally:
        gate.set()
        assert loop.stop()


def test_an_exception_puts_back_the_last_published_state(monkeypatch):
    loop, published, log = make_loop()
    real = Shoot.step

    def step(self, dt=None):
        real(self, dt)
        raise KeyError("half-way")

    loop.start()
    try:
        wait(lambda: published)
        monkeypatch.setattr(Shoot, "step", step)
        wait(lambda: loop.paused)
        assert "KeyError" in loop.failure.message and loop.failure.iterations is None
        assert loop.shoot.t == loop.stable.t == published[-1].t
        assert loop.shoot is not loop.stable  # the live shoot is a copy of the published one
        assert any(level == "error" and "half-way" in msg for level, msg in log.lines)
        monkeypatch.undo()
        loop.call(lambda lp: lp.set_paused(False), 2.0)
        assert loop.failure is None
        n = len(published)
        wait(lambda: len(published) > n)
    finally:
        assert loop.stop()


def test_falling_behind_is_logged_with_the_real_time_factor():
    loop, published, log = make_loop(rate=50.0, time_scale=1e6, n=24)  # 20000 s per tick
    loop.start()
    try:
        wait(lambda: any(level == "warning" for level, _ in log.lines), 20)
    finally:
        assert loop.stop()
    (msg,) = [m for level, m in log.lines if level == "warning"]
    assert "cannot keep up" in msg and "x real time of 1e+06x requested" in msg


def test_a_rate_out_of_reach_is_said_once(monkeypatch):
    """rate 1000 Hz where a tick costs >= 20 ms: one warning naming the rate (issue 17.11),
    not one every PACE_WARNING_PERIOD."""
    real = Shoot.step

    def step(self, dt=None):
        time.sleep(0.02)
        return real(self, dt)

    monkeypatch.setattr(Shoot, "step", step)
    monkeypatch.setattr("morphorod_ros.sim_loop.PACE_WARNING_PERIOD", 0.1)
    loop, published, log = make_loop(rate=1000.0, time_scale=60.0, n=8)  # 0.06 s per tick
    loop.start()
    try:
        wait(lambda: any(level == "warning" for level, _ in log.lines), 20)
        n = len(published)
        wait(lambda: len(published) > n + 20, 20)  # more checks of the pace
    finally:
        assert loop.stop()
    warnings = [m for level, m in log.lines if level == "warning"]
    assert len(warnings) == 1 and "rate 1000 Hz is out of reach" in warnings[0], warnings


def test_a_step_below_min_step_is_refused_by_the_tick_plan():
    with pytest.raises(ValueError, match="MIN_STEP"):
        tick_plan(1e-9, 1000.0, 90.0)


def test_works_with_a_standard_logger():
    loop = SimulationLoop(Shoot(n_elements=4), 10.0, 600.0, lambda s: None,
                          logging.getLogger("morphorod.test"))
    assert loop.call(lambda lp: lp.shoot.t, 1.0).value == 0.0  # not started: runs in the caller


def test_time_lost_to_one_slow_step_is_made_up(monkeypatch):
    """Issue 8 B: a snap-through step of 0.1–0.5 s used to cost its ticks' plant time for good
    (paper_growing at 7200x held 0.93 of the rate); the next ticks now start at once until the
    schedule is caught up (CATCH_UP), so one slow step leaves no lasting deficit."""
    loop = SimulationLoop(Shoot(n_elements=8), 20.0, 3600.0, lambda s: None, Log())
    _, n_sub, _ = tick_plan(3600.0, 20.0, loop.shoot.params["time_step"])
    real = Shoot.step
    calls = []

    def step(self, dt=None):
        calls.append(1)
        if len(calls) == 12 * n_sub:
            time.sleep(0.6)  # one slow step: 12 ticks' worth of wall time
        return real(self, dt)

    waits = []  # steps done when the worker waited for the schedule
    real_wait = loop._wait
    monkeypatch.setattr(loop, "_wait", lambda timeout: waits.append(len(calls)) or
                        real_wait(timeout))
    monkeypatch.setattr(Shoot, "step", step)
    loop.start()
    try:
        wait(lambda: len(calls) > 30 * n_sub, 30)
    finally:
        assert loop.stop()
    # the ~12 ticks lost are made up back to back: no wait for the schedule during the next 10
    # (a loaded machine only waits less); without the catch-up the next tick waited a period
    # (the real-time factor this keeps is scripts/node_responsiveness.py's to measure)
    after = [w for w in waits if 12 * n_sub <= w < 22 * n_sub]
    assert not after, (after, 12 * n_sub)
