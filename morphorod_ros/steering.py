"""The lamp-steering law of ``light_steer``, pure (numpy only): tip samples in, lamp position out.

Phototropism turns the apex toward a point lamp, against gravitropism and proprioception and
through the shoot's reaction delay and memory (docs/model.md §6): the tip answers a lamp move
only after ~``response_time`` of plant time. A plain integral law on the raw tip error winds up
during that delay, and a lamp that comes close to the tip flips the light direction as the tip
passes it, which drives the shoot to nutate ("flutter"): the loop never settles. This law,
``lamp = target + offset`` with ``d offset/dt = gain · filtered error``:

* integrates the tip error low-pass filtered over ``response_time``, with the gain scheduled on
  it: at most ``1 / (GAIN_MARGIN · response_time)``;
* keeps the lamp in a bounded workspace: ``|lamp − target| ≤ max_offset``, ``z ≥ floor`` (if
  given: not under a table) and at least ``standoff`` from the tip (so the light direction
  never flips as the tip passes the lamp), with clamping anti-windup (the integrator state is
  the clamped offset, so a bound stops integration in its direction instead of winding up);
* says when the target is out of reach: the lamp held at a bound while the filtered error stays
  above ``tolerance`` for ``STALL_TIMES · response_time``; the lamp then stays where it is.

:func:`steering_feasibility` says before the start whether a shoot can be steered at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

#: The integral time is at least this many response times (delay + memory of the shoot).
GAIN_MARGIN = 1.25
#: Out of reach after the lamp sat at a bound, with the error above tolerance, this long
#: (in response times).
STALL_TIMES = 8.0
#: The loop settles in about this many integral times (1/gain): the lamp moves the tip by only
#: a fraction of its own move (~0.2 in test_steering's set-up, which settles in ~4 h at the
#: default gain). A growing shoot that lengthens by more than the tolerance meanwhile is
#: refused: the equilibrium it would track moves faster than the loop.
SETTLING_TIMES = 10.0


@dataclass
class SteeringStatus:
    """After a sample: the filtered error (m), the lamp at a bound, the target judged out of
    reach, and for how long the lamp has been held at a bound (s of plant time)."""

    error: float
    saturated: bool
    out_of_reach: bool
    stalled_for: float


class LampSteering:
    """Integral steering of a point lamp so that the shoot's tip reaches ``target`` (m).

    ``update(t, tip)`` with plant time ``t`` (s) and the tip (m) returns the lamp position;
    time going back (reset, load) restarts the loop."""

    def __init__(self, target, gain: float = 1.0 / 1800.0, response_time: float = 1440.0,
                 max_offset: float = 0.5, standoff: float = 0.02, floor: float = -math.inf,
                 tolerance: float = 0.005):
        self.target = np.asarray(target, float).reshape(3)
        for name, value in (("gain", gain), ("response_time", response_time),
                            ("max_offset", max_offset), ("standoff", standoff),
                            ("tolerance", tolerance)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        self.gain_requested = float(gain)
        self.response_time = float(response_time)
        self.max_offset, self.standoff = float(max_offset), float(standoff)
        self.floor, self.tolerance = float(floor), float(tolerance)
        self.restart()

    @property
    def gain(self) -> float:
        """The gain in use (1/s): the requested one, scheduled down to the response time."""
        return min(self.gain_requested, 1.0 / (GAIN_MARGIN * self.response_time))

    def restart(self) -> None:
        """Back to the lamp at the target (offset 0, inside the workspace)."""
        self.offset = np.zeros(3)
        self.offset[2] = max(0.0, self.floor - self.target[2])
        self.filtered: np.ndarray | None = None
        self.last_t: float | None = None
        self.stalled_for = 0.0
        self.status = SteeringStatus(math.inf, False, False, 0.0)

    def lamp(self) -> np.ndarray:
        return self.target + self.offset

    def clamp(self, offset, tip) -> np.ndarray:
        """The workspace: ``|offset| ≤ max_offset``, lamp ``z ≥ floor``, lamp at least
        ``standoff`` from ``tip`` (pushed out along tip → lamp)."""
        offset = np.array(offset, float)
        norm = float(np.linalg.norm(offset))
        if norm > self.max_offset:
            offset *= self.max_offset / norm
        lamp = self.target + offset
        away = lamp - tip
        distance = float(np.linalg.norm(away))
        if distance < self.standoff:
            direction = away / distance if distance > 1e-12 else \
                np.append(np.zeros(2), 1.0)
            lamp = tip + self.standoff * direction
        lamp[2] = max(lamp[2], self.floor)
        return lamp - self.target

    def update(self, t: float, tip) -> np.ndarray:
        """One tip sample at plant time ``t`` → the lamp position (m)."""
        tip = np.asarray(tip, float).reshape(3)
        if self.last_t is not None and t < self.last_t:
            self.restart()
        error = self.target - tip
        dt = 0.0 if self.last_t is None else t - self.last_t
        if self.filtered is None:
            self.filtered = error.copy()
        else:
            self.filtered += (1.0 - math.exp(-dt / self.response_time)) * (error - self.filtered)
        self.last_t = t
        size = float(np.linalg.norm(self.filtered))
        if self.status.out_of_reach and size > self.tolerance:
            return self.lamp()  # held: no drift while it cannot get there
        wanted = self.offset + self.gain * self.filtered * dt
        clamped = self.clamp(wanted, tip)
        saturated = bool(np.linalg.norm(clamped - wanted) > 1e-9)
        self.offset = clamped  # clamping anti-windup: the state never leaves the workspace
        self.stalled_for = self.stalled_for + dt if saturated and size > self.tolerance else 0.0
        self.status = SteeringStatus(size, saturated,
                                     self.stalled_for >= STALL_TIMES * self.response_time,
                                     self.stalled_for)
        return self.lamp()


def response_time(params: Mapping) -> float:
    """The shoot's phototropic response time (s): reaction delay + memory (docs/model.md §6)."""
    return float(params["phototropism.reaction_time"]) + float(params["phototropism.memory_time"])


def steering_feasibility(params: Mapping, target, gain: float = 1.0 / 1800.0,
                         tolerance: float = 0.005, base=(0.0, 0.0, 0.0)) -> str | None:
    """Why a shoot with these (node) parameters cannot be steered to ``target`` by the loop
    with this (requested) ``gain``, or None.

    Needs ``phototropism.sensitivity``, ``lamp.intensity``, ``length``, ``reduced_model``,
    ``growth_zone_length``, ``growth_time`` and the phototropic delay and memory."""
    target = np.asarray(target, float).reshape(3)
    if float(params["phototropism.sensitivity"]) <= 0.0:
        return "phototropism.sensitivity is 0: the lamp cannot turn the shoot"
    if float(params["lamp.intensity"]) <= 0.0:
        return "lamp.intensity is 0: the movable lamp is off"
    reach = float(np.linalg.norm(target - np.asarray(base, float)))
    length = float(params["length"])
    if reach > length:
        return (f"the target is {reach * 100:.1f} cm from the base, beyond the shoot's length "
                f"{length * 100:.1f} cm")
    if not params["reduced_model"]:
        speed = float(params["growth_zone_length"]) / float(params["growth_time"])  # m/s
        used = min(gain, 1.0 / (GAIN_MARGIN * response_time(params)))
        settle = SETTLING_TIMES / used
        if speed * settle > tolerance:
            return (f"the shoot grows ({speed * 3.6e5:.2f} cm/h at the tip) by "
                    f"{speed * settle * 1000:.0f} mm while the loop settles "
                    f"({settle / 3600:.1f} h), more than the {tolerance * 1000:g} mm tolerance: "
                    "a fixed target is passed as it lengthens; steer a shoot of fixed length "
                    "(reduced_model true, e.g. preset paper_constant) or with slower growth")
    return None
