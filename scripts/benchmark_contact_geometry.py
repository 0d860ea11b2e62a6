#!/usr/bin/env python3
"""Benchmark of the contact geometry (docs/model.md §12, mechanics/contact_geometry.py), every
figure measured in this run, best of k (the machine may be shared: the load average is printed):

  1. the narrow phase ``segment_segment``: µs per call, numpy against its compiled twin
     (kernels/contact.py), M = 128, 1024, 8192 segment pairs;
  2. the broad phase ``self_pairs`` (k-d tree) against the O(N²) brute force that tests every
     pair of element midpoints (chunked numpy, the same pairs: checked), N = 128, 1024, 8192 on a
     shoot twining in a helix whose turns nearly touch;
  3. ``contact.find`` with C capsules (stakes and balls around the helix; "pairs" of them
     within the barrier's reach) for N = 128, 1024: numpy, ``segment_segment`` compiled but
     called once per capsule (the code before ``capsule_distances``), and every element against
     every capsule in one compiled loop (``capsule_distances``).

    ./dev py scripts/benchmark_contact_geometry.py
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from morphorod_core import kernels  # noqa: E402
from morphorod_core.mechanics import contact, contact_geometry as cg  # noqa: E402


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def best_us(fn, k: int = 5, budget: float = 0.05) -> float:
    """Best of k of the mean µs per call over enough calls to fill ``budget`` s."""
    fn()
    t0 = time.perf_counter()
    fn()
    reps = max(1, int(budget / max(time.perf_counter() - t0, 1e-7)))
    best = np.inf
    for _ in range(k):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - t0) / reps)
    return best * 1e6


class use_kernels:
    """Context manager: the compiled kernels on or off."""

    def __init__(self, on: bool):
        self.on = on

    def __enter__(self):
        self.saved, kernels.ENABLED = kernels.ENABLED, self.on

    def __exit__(self, *exc):
        kernels.ENABLED = self.saved


def narrow_phase() -> None:
    print(f"1. segment_segment, µs per call ({load()})")
    print(f"{'M':>6} {'numpy':>10} {'kernel':>10} {'numpy/kernel':>13}")
    rng = np.random.default_rng(0)
    for m in (128, 1024, 8192):
        ends = [rng.standard_normal((m, 3)) for _ in range(4)]
        ends[3][::4] = ends[2][::4]  # spheres among them
        ends[3][1::4] = ends[2][1::4] + ends[1][1::4] - ends[0][1::4]  # parallel
        with use_kernels(False):
            t_np = best_us(lambda: cg.segment_segment(*ends))
        with use_kernels(True):
            t_k = best_us(lambda: cg.segment_segment(*ends))
        print(f"{m:6d} {t_np:10.1f} {t_k:10.1f} {t_np / t_k:13.1f}")


def helix(n: int, length: float = 0.3, radius: float = 4e-3, pitch: float = 1.5e-3):
    """Nodes (n+1, 3) of a shoot of ``length`` twining in a helix (turns ``pitch`` apart)."""
    turn = np.hypot(2 * np.pi * radius, pitch)
    phase = np.linspace(0.0, length / turn * 2 * np.pi, n + 1)
    return np.column_stack([radius * np.cos(phase), radius * np.sin(phase),
                            pitch * phase / (2 * np.pi)])


def brute_pairs(x, h, reach, s_mid, exclude, rows: int = 256):
    """self_pairs by testing every pair i < j of midpoints (O(N²), in blocks of ``rows``)."""
    n = h.shape[0]
    mid = 0.5 * (x[:-1] + x[1:])
    out = []
    for lo in range(0, n, rows):
        i = np.arange(lo, min(lo + rows, n))[:, None]
        j = np.arange(n)[None, :]
        sep = np.sqrt(np.sum((mid[i] - mid[None, :]) ** 2, axis=2))
        arc = s_mid[j] - s_mid[i] - 0.5 * (h[i] + h[j])
        keep = ((sep <= 0.5 * (h[i] + h[j]) + reach[i] + reach[j]) & (j > i + 1)
                & (arc >= exclude[i] + exclude[j]))
        ii, jj = np.nonzero(keep)
        out.append(np.stack([ii + lo, jj], axis=1))
    return np.concatenate(out).astype(np.int64)


def broad_phase() -> None:
    print(f"\n2. self_pairs (k-d tree) against all O(N²) midpoint pairs, µs per call ({load()})")
    print(f"{'N':>6} {'pairs':>7} {'k-d tree':>11} {'brute O(N²)':>12} {'brute/tree':>11}")
    r, dhat = 5e-4, 5e-4
    for n in (128, 1024, 8192):
        x = helix(n)
        h = np.linalg.norm(np.diff(x, axis=0), axis=1)
        s_node = np.concatenate([[0.0], np.cumsum(h)])
        s_mid = 0.5 * (s_node[:-1] + s_node[1:])
        reach = np.full(n, 2 * r + dhat)  # as contact.find
        exclude = np.full(n, 2 * r + 0.5 * dhat)
        tree = cg.self_pairs(x, h, reach, s_mid, exclude)
        brute = brute_pairs(x, h, reach, s_mid, exclude)
        same = {tuple(p) for p in tree.tolist()} == {tuple(p) for p in brute.tolist()}
        assert same, "the k-d tree and the brute force found different pairs"
        t_tree = best_us(lambda: cg.self_pairs(x, h, reach, s_mid, exclude))
        t_brute = best_us(lambda: brute_pairs(x, h, reach, s_mid, exclude),
                          k=2 if n > 2000 else 5, budget=0.0)
        print(f"{n:6d} {tree.shape[0]:7d} {t_tree:11.1f} {t_brute:12.1f} {t_brute / t_tree:11.1f}")


def per_capsule(p0, p1, capsules):
    """contact.find's capsule distances as before capsule_distances: segment_segment (compiled
    when the kernels are on) once per capsule."""
    out = np.empty((3, capsules.shape[0], p0.shape[0]))
    for k, cap in enumerate(capsules):
        out[:, k] = cg.segment_segment(p0, p1, np.broadcast_to(cap[:3], p0.shape),
                                       np.broadcast_to(cap[3:6], p0.shape))
    return out[0], out[1], out[2]


def capsules() -> None:
    print(f"\n3. contact.find with C capsules (no planes, no self), µs per call ({load()})")
    print(f"{'N':>6} {'C':>4} {'pairs':>6} {'numpy':>10} {'per capsule':>12} {'all at once':>12} "
          f"{'numpy/all':>10} {'per capsule/all':>16}")
    rng = np.random.default_rng(1)
    real = contact.capsule_distances
    for n in (128, 1024):
        x = helix(n)
        h = np.linalg.norm(np.diff(x, axis=0), axis=1)
        for c in (1, 8, 64):
            foot = np.column_stack([rng.uniform(-2e-2, 2e-2, (c, 2)), np.zeros(c)])
            caps = np.column_stack([foot, foot + [0.0, 0.0, 2e-2], np.full(c, 1e-3)])  # stakes
            caps[1::4, 3:6] = caps[1::4, :3] + [0.0, 0.0, 5e-3]  # and balls on the ground
            caps[1::4, 2] = caps[1::4, 5]
            scene = contact.Scene(np.zeros((0, 6)), caps, False, np.full(n, 5e-4), 5e-4, 1e-3)
            with use_kernels(False):
                t_np = best_us(lambda: contact.find(scene, x, h), k=7, budget=0.1)
                count = contact.find(scene, x, h).count
            with use_kernels(True):
                t_all = best_us(lambda: contact.find(scene, x, h), k=7, budget=0.1)
                contact.capsule_distances = per_capsule
                try:
                    t_one = best_us(lambda: contact.find(scene, x, h), k=7, budget=0.1)
                finally:
                    contact.capsule_distances = real
            print(f"{n:6d} {c:4d} {count:6d} {t_np:10.1f} {t_one:12.1f} {t_all:12.1f} "
                  f"{t_np / t_all:10.1f} {t_one / t_all:16.1f}")


def main() -> None:
    if not kernels.ENABLED:
        sys.exit("the compiled kernels are off (numba missing or MORPHOROD_KERNELS=numpy)")
    kernels.load(wait=True)
    narrow_phase()
    broad_phase()
    capsules()


if __name__ == "__main__":
    main()
