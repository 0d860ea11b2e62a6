#!/usr/bin/env python3
"""Benchmark of the point lamps (issue 11): what 16 lamps add to a step at N = 128.

Two shoots from the same start, the far light only and the far light plus ``--lamps`` lit point
lamps (docs/model.md §6), are stepped alternately in blocks of ``--block`` steps; each block's
CPU time per step (process time, less disturbed by a busy machine than wall time) is kept and
the best of ``--repeats`` blocks compared, so both sides see the same machine. Also times the
point-source stimulus alone (light vector and stimulus for the N elements). Prints the ratio
and whether the target (<= 10 % more per step) holds; every figure comes from this invocation.

    ./dev py scripts/benchmark_lamps.py
    ./dev py scripts/benchmark_lamps.py --elements 128 --lamps 16 --repeats 9
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from morphorod_core import Shoot, ShootParams, kernels  # noqa: E402
from morphorod_core.biology.phototropism import light_vector, point_phototropic_stimulus  # noqa: E402


def block_time(shoot: Shoot, steps: int) -> float:
    """CPU seconds per step over ``steps`` steps."""
    start = time.process_time()
    for _ in range(steps):
        shoot.step()
    return (time.process_time() - start) / steps


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--elements", type=int, default=128)
    ap.add_argument("--lamps", type=int, default=16)
    ap.add_argument("--block", type=int, default=20, help="steps per timed block")
    ap.add_argument("--repeats", type=int, default=15, help="blocks per side (best kept)")
    args = ap.parse_args()

    params = ShootParams.paper_constant(**{"oscillator.sensitivity": 0.0})
    ring = np.linspace(0.0, 2 * np.pi, args.lamps, endpoint=False)
    lamps = np.stack([0.1 * np.cos(ring), 0.1 * np.sin(ring), np.full(args.lamps, 0.08)], 1)
    far, lit = Shoot(params, args.elements), Shoot(params, args.elements)
    for shoot in (far, lit):
        shoot.set_light((1.0, 0.0, 0.3))
    lit.set_lights(lamps, 0.01)
    for shoot in (far, lit):  # warm-up: kernels, caches, the history filled
        block_time(shoot, 3)
    t_far, t_lit = [], []
    for k in range(args.repeats):  # alternate the order so neither side always goes first
        pair = [(far, t_far), (lit, t_lit)]
        for shoot, out in (pair if k % 2 == 0 else pair[::-1]):
            out.append(block_time(shoot, args.block))
    best_far, best_lit = min(t_far), min(t_lit)

    n = lit.n_elements
    x = lit.positions
    R = np.tile(np.eye(3), (n, 1, 1))
    reps = 200
    start = time.process_time()
    for _ in range(reps):
        lit._light_stimulus(R, x)  # what the step calls (compiled unless MORPHOROD_KERNELS=numpy)
    stim = (time.process_time() - start) / reps
    mid = 0.5 * (x[:-1] + x[1:])
    start = time.process_time()
    for _ in range(reps):
        point_phototropic_stimulus(light_vector(mid, lit.light, 1.0, lamps,
                                                np.full(args.lamps, 0.01), 5e-4), R)
    stim_numpy = (time.process_time() - start) / reps

    ratio = best_lit / best_far
    print(f"N = {n} elements, {args.lamps} lamps, best of {args.repeats} blocks of "
          f"{args.block} steps (CPU time)")
    print(f"  far light only:      {best_far * 1e3:8.3f} ms/step")
    print(f"  far light + lamps:   {best_lit * 1e3:8.3f} ms/step")
    print(f"  ratio lamps/far:     {ratio:8.3f}  (target <= 1.10: "
          f"{'holds' if ratio <= 1.10 else 'MISSED'})")
    print(f"  stimulus alone:      {stim * 1e6:8.1f} us per evaluation "
          f"({100 * stim / best_far:.1f} % of a step; kernels "
          f"{'on' if kernels.ENABLED else 'off'}), numpy {stim_numpy * 1e6:.1f} us")
    return 0 if ratio <= 1.10 else 1


if __name__ == "__main__":
    sys.exit(main())
