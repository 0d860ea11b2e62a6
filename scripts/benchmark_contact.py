#!/usr/bin/env python3
"""What contact (docs/model.md §12) costs per step: on but untouched, and touching.

(a) On but nothing touching against off, the same mesh: ``paper_constant`` at 128 elements
    with the ground 1 m below the base and a capsule 1 m away (and, separately, each of the
    ground, the capsule and self-contact alone), stepped in alternating blocks in one process
    against the contact-off shoot; the trajectories must agree bit for bit (the ladder's
    equilibrium is kept). Target of the issue: on/off <= 1.10.
(b) Touching: a heavy rod of the reduced model (10x density, no tropisms, 128 elements) lying
    on the ground, and the ``ground`` scenario's day-6 state (from scripts/benchmark_ground.py's
    ``--out``, else computed here: six plant days), stepped with contact on against the same
    state and mesh with contact off (which then falls through the ground).
(c) The same at the ``ground`` scenario's day 30 if scripts/benchmark_ground.py saved it.

    ./dev py scripts/benchmark_contact.py                       # a few minutes
    ./dev py scripts/benchmark_contact.py --states /tmp/morphorod_ground --rounds 3
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..")))

from morphorod_core import Shoot, kernels  # noqa: E402
from morphorod_core.errors import MorphorodError  # noqa: E402
from morphorod_core.parameters import DAY  # noqa: E402
from morphorod_core.scenarios import scenario, scenario_params  # noqa: E402

OFF = {"contact.ground": False, "contact.self": False, "contact.capsules": (),
       "contact.planes": ()}
#: A vertical pole 1 m from the base (radius 1 cm): far from a 6.8 cm shoot.
FAR_CAPSULE = (1.0, 0.0, -0.5, 1.0, 0.0, 0.5, 0.01)
HEAVY = {"gravitropism.sensitivity": 0.0, "proprioception.sensitivity": 0.0,
         "oscillator.sensitivity": 0.0, "density": 2e4}


def block(shoot: Shoot, steps: int) -> tuple[float, int, int]:
    """(wall s, Newton iterations, most contact pairs) of ``steps`` steps."""
    iters, pairs, wall = 0, 0, 0.0
    for _ in range(steps):
        start = time.perf_counter()
        info = shoot.step()
        wall += time.perf_counter() - start
        iters += info.iterations
        pairs = max(pairs, info.contacts)
    return wall, iters, pairs


def alternate(shoots: dict, rounds: int, steps: int) -> dict:
    """Step every shoot in turn, ``steps`` steps a block, ``rounds`` times (so drifts in the
    machine's load hit all alike): {name: (ms/step, Newton/step, most pairs, error)}."""
    totals = {k: [0.0, 0, 0, None, 0] for k in shoots}
    for _ in range(rounds):
        for name, shoot in shoots.items():
            if totals[name][3] is not None:
                continue
            try:
                wall, iters, pairs = block(shoot, steps)
            except MorphorodError as exc:  # the block's steps before it are not counted
                totals[name][3] = str(exc)
                continue
            totals[name][0] += wall
            totals[name][1] += iters
            totals[name][2] = max(totals[name][2], pairs)
            totals[name][4] += steps
    return {k: (1e3 * w / max(n, 1), i / max(n, 1), p, e)
            for k, (w, i, p, e, n) in totals.items()}


def untouched(rounds: int, steps: int, n: int) -> None:
    print(f"\n(a) contact on, nothing touching, vs off: paper_constant, {n} elements, "
          f"{rounds} rounds of {steps} steps each, alternating")
    base = scenario_params("paper_constant")
    configs = {
        "off": {},
        "ground 1 m below + far capsule": {"contact.ground": True, "contact.ground_height": -1.0,
                                           "contact.capsules": FAR_CAPSULE},
        "ground 1 m below": {"contact.ground": True, "contact.ground_height": -1.0},
        "far capsule": {"contact.capsules": FAR_CAPSULE},
        "self-contact": {"contact.self": True},
        "ground + capsule + self": {"contact.ground": True, "contact.ground_height": -1.0,
                                    "contact.capsules": FAR_CAPSULE, "contact.self": True},
    }
    shoots = {k: Shoot(base.replace(**v), n) for k, v in configs.items()}
    for shoot in shoots.values():  # compile and warm every path before timing
        shoot.advance(20 * base["time_step"])
    res = alternate(shoots, rounds, steps)
    ref = shoots["off"].positions
    off_ms = res["off"][0]
    print(f"{'configuration':<32} {'ms/step':>8} {'ratio':>6} {'newton':>7} {'pairs':>5}  "
          "same trajectory")
    for k, (ms, it, pairs, err) in res.items():
        same = np.array_equal(shoots[k].positions, ref)
        print(f"{k:<32} {ms:8.2f} {ms / off_ms:6.2f} {it:7.2f} {pairs:5d}  {same}"
              + (f"  ({err})" if err else ""))
    ms = res["ground 1 m below + far capsule"][0]
    print(f"overhead, ground 1 m below + far capsule: {ms / off_ms:.3f} "
          f"({'meets' if ms / off_ms <= 1.10 else 'misses'} the target <= 1.10)")


def pair_on_off(label: str, on: Shoot, rounds: int, steps: int) -> None:
    """The shoot ``on`` (contact on, touching) against a copy with contact off, same state."""
    off = _copy(on)
    off.update_params(**OFF)
    print(f"  {label}: {on.n_elements} elements, length {on.length:.3f} m, "
          f"{on.last_solve.contacts} pairs at the start")
    res = alternate({"contact on": on, "contact off": off}, rounds, steps)
    for k, (ms, it, pairs, err) in res.items():
        print(f"    {k:<12} {ms:8.2f} ms/step  {it:6.2f} Newton/step  {pairs:4d} pairs (most)"
              + (f"  ({err})" if err else ""))
    a, b = res["contact on"][0], res["contact off"][0]
    print(f"    on/off: {a / b:.2f}; after: tip z {on.tip[2]:.4f} m on, {off.tip[2]:.4f} m off")


def _copy(shoot: Shoot) -> Shoot:
    """An independent copy through the state file (bit for bit)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.npz"
        shoot.save(path)
        return Shoot.load(path)


def ground_touching(states: Path) -> tuple[Shoot | None, str]:
    """A touching state of the ``ground`` scenario: day 6 if saved, else the first step that
    touches, reached from the latest saved day before it (or from the start)."""
    day6 = states / "day_06.npz"
    if day6.exists():
        return Shoot.load(day6), f"loaded from {day6}"
    saved = sorted(p for p in states.glob("day_0[0-5].npz"))
    begin = time.perf_counter()
    if saved:
        shoot, origin = Shoot.load(saved[-1]), f"from {saved[-1]}"
    else:
        sc = scenario("ground")
        shoot, origin = Shoot(sc.params(), sc.n_elements), "from the start"
    try:
        while shoot.last_solve.contacts == 0:
            if shoot.t > 7 * DAY:
                return None, "no contact within 7 days"
            shoot.step()
    except MorphorodError as exc:
        return None, f"stopped at day {shoot.t / DAY:.3f} before touching: {exc}"
    return shoot, (f"its first touching step, {origin} in {time.perf_counter() - begin:.0f} s"
                   f"; no day_06.npz in {states}")


def touching(rounds: int, steps: int, n: int, states: Path, scenario_states: bool) -> None:
    print(f"\n(b) touching, contact on vs the same state with contact off, {rounds} rounds of "
          f"{steps} steps")
    heavy = Shoot(scenario_params("paper_constant", **HEAVY, **{"contact.ground": True,
                                                                "contact.self": True}), n)
    heavy.advance(5 * heavy.params["time_step"])
    pair_on_off("heavy rod on the ground (paper_constant, 10x density, no tropisms)", heavy,
                rounds, steps)
    if not scenario_states:
        return
    shoot, where = ground_touching(states)
    if shoot is not None:
        pair_on_off(f"ground scenario, day {shoot.t / DAY:.3f} ({where})", shoot, rounds, steps)
    else:
        print(f"  ground scenario: {where}")
    print("\n(c) ground scenario, day 30")
    day30 = states / "day_30.npz"
    if day30.exists():
        pair_on_off(f"ground scenario, day 30 (loaded from {day30})", Shoot.load(day30),
                    rounds, steps)
        return
    last = sorted(states.glob("day_*.npz"))
    print(f"  not reachable here: {day30} is missing (scripts/benchmark_ground.py --out "
          f"{states} writes it after 30 plant days)")
    if last and last[-1].name > "day_06.npz":
        shoot = Shoot.load(last[-1])
        pair_on_off(f"the latest saved instead, day {shoot.t / DAY:.2f} ({last[-1]})", shoot,
                    rounds, steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=100, help="steps per block in (a)")
    ap.add_argument("--touch-steps", type=int, default=20, help="steps per block in (b), (c)")
    ap.add_argument("--n", type=int, default=128)
    ap.add_argument("--states", default="/tmp/morphorod_ground",
                    help="scripts/benchmark_ground.py's --out")
    ap.add_argument("--only", choices=("a", "b"))
    ap.add_argument("--no-scenario", action="store_true",
                    help="(b) with the heavy rod only: no ground-scenario states")
    args = ap.parse_args()
    kernels.load(wait=True)  # timings of the compiled code, never of a first start's numpy
    if not kernels.ENABLED:
        print("warning: the compiled kernels are unavailable, timing the numpy code",
              flush=True)
    print(f"benchmark_contact: load average {os.getloadavg()[0]:.2f} (2 cores shared)")
    if args.only in (None, "a"):
        untouched(args.rounds, args.steps, args.n)
    if args.only in (None, "b"):
        touching(args.rounds, args.touch_steps, args.n, Path(args.states),
                 not args.no_scenario)


if __name__ == "__main__":
    main()
