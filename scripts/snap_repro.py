"""Issue 7 item 13, the exact reproduction: a growing shoot at 9.5 plant days and one 90 s step.

Before the fix the retry restarted a load continuation from the straight state and the tip
jumped 1.26 m (hanging z ≈ −0.48 m → almost upright). Prints the step's tip displacement, the
snap-through flag and the tip before and after.  Usage: ./dev py scripts/snap_repro.py
"""

import time

import numpy as np

from morphorod_core import Shoot, ShootParams

start = time.perf_counter()
shoot = Shoot(ShootParams.paper_growing())
shoot.advance(820800.0)
before = shoot.tip
info = shoot.step(90.0)
print(f"t = {shoot.t:.0f} s, {shoot.n_elements} elements, {time.perf_counter() - start:.0f} s wall")
print(f"tip before {np.round(before, 4)} after {np.round(shoot.tip, 4)}")
print(f"tip_displacement = {info.tip_displacement:.4f} m, snap_through = {info.snap_through}")
