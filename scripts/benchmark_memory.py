#!/usr/bin/env python3
"""Where a long run's memory goes (issue 17 item 12): RSS, the allocator's share, live objects.

    nice ./dev py scripts/benchmark_memory.py --days 10
    nice ./dev py scripts/benchmark_memory.py --days 3 --top 15

Measured here (2 cores at load 8-15, 128 elements, 90 s a plant day with tracemalloc on): in
10 days RSS 186.0 -> 196.6 MB, after malloc_trim 184.8 -> 188.9 MB (so 6.5 MB of the rise is
the allocator's retained free pages), traced live objects 0.66 -> 1.52 MB, following the
element count (94 -> 160, and down on day 5 when the graded mesh merged): no history or cache
grows with the steps. The ~3 MB of trimmed growth beyond the traced objects is native memory
(numba/LLVM, LAPACK workspaces) this script does not attribute.

Runs ``paper_growing`` (library, darkness) for ``--days`` plant days and prints one line per
day: RSS; RSS after glibc's ``malloc_trim(0)`` (what stays once the allocator returns its free
pages: the rest of RSS is the heap's high-water mark, not growth); the bytes live Python and
numpy objects hold (``tracemalloc``, which sees numpy's buffers too); the element count and the
shoot's own history (memory kernels, delay buffers) in bytes. At the end, the allocation sites
whose live size grew most between the first and the last day (tracemalloc snapshots), so a
growing cache or history shows by file and line. Figures come from this invocation only.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import time
import tracemalloc

import numpy as np

from morphorod_core import Shoot, ShootParams

DAY = 86400.0
#: The measurement's own allocations (snapshots, this script) are left out.
OURS = [tracemalloc.Filter(False, tracemalloc.__file__), tracemalloc.Filter(False, __file__)]


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def trimmed_rss_mb() -> float:
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except OSError:
        pass
    return rss_mb()


def held_bytes(obj, seen=None, depth=0) -> int:
    """Bytes of the numpy arrays reachable from ``obj`` through attributes, dicts, lists and
    tuples (each array counted once): what the shoot itself holds."""
    seen = set() if seen is None else seen
    if id(obj) in seen or depth > 6:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        return obj.nbytes if obj.base is None else 0
    if isinstance(obj, dict):
        items = obj.values()
    elif isinstance(obj, (list, tuple, set, frozenset)) or type(obj).__name__ == "deque":
        items = obj
    elif hasattr(obj, "__dict__") or hasattr(obj, "__slots__"):
        items = list(vars(obj).values()) if hasattr(obj, "__dict__") else [
            getattr(obj, s, None) for s in getattr(obj, "__slots__", ())]
    else:
        return 0
    return sum(held_bytes(v, seen, depth + 1) for v in items)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=float, default=10.0)
    ap.add_argument("--elements", type=int, default=128)
    ap.add_argument("--top", type=int, default=10, help="growing allocation sites to print")
    args = ap.parse_args(argv)

    shoot = Shoot(ShootParams.paper_growing(), n_elements=args.elements)
    shoot.advance(3600.0)  # compile and warm every path before the baseline
    tracemalloc.start(8)
    gc.collect()
    first = None
    print("day  rss_MB  trimmed_MB  traced_MB  elements  shoot_arrays_MB  wall_s", flush=True)
    day = 0
    while day < args.days:
        start = time.perf_counter()
        shoot.advance(DAY)
        day += 1
        gc.collect()
        traced = tracemalloc.get_traced_memory()[0] / 2**20
        print(f"{day:3d}  {rss_mb():6.1f}  {trimmed_rss_mb():10.1f}  {traced:9.2f}  "
              f"{shoot.n_elements:8d}  {held_bytes(shoot) / 2**20:15.2f}  "
              f"{time.perf_counter() - start:6.1f}", flush=True)
        if first is None:
            first = tracemalloc.take_snapshot().filter_traces(OURS)
    last = tracemalloc.take_snapshot().filter_traces(OURS)
    print(f"\nlive allocations that grew most from day 1 to day {day} (tracemalloc):")
    for stat in last.compare_to(first, "traceback")[:args.top]:
        frames = list(stat.traceback)[::-1]  # the allocating line first, then its callers
        print(f"  {stat.size_diff / 2**10:+9.1f} KiB  {stat.count_diff:+7d} blocks  "
              f"{frames[0].filename.rsplit('/', 1)[-1]}:{frames[0].lineno}")
        for f in frames[1:4]:
            print(f"{'':34}from {f.filename.rsplit('/', 1)[-1]}:{f.lineno}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
