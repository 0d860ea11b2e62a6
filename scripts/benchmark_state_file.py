"""Hostile state files (issue 17, item 4): the wall time and peak RSS of ``Shoot.load`` on a
1.5 MB npz holding a 1.5 GB member of zeros, against loading the valid file it came from.

    ./dev py scripts/benchmark_state_file.py [--member hist.vertical.values] [--gb 1.5]
    PYTHONPATH=/path/to/old/checkout ./dev py scripts/benchmark_state_file.py   # "before"

Each load runs in a fresh child process (its own peak RSS, from ``wait4``); the files go to a
temporary directory that is removed afterwards.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import zipfile

import numpy as np
from numpy.lib import format as npy_format

CHILD = """
import os, resource, sys, time
import morphorod_core
from morphorod_core import Shoot
print("child: morphorod_core from", os.path.dirname(morphorod_core.__file__))
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
start = time.perf_counter()
try:
    Shoot.load(sys.argv[1])
    outcome = "loaded"
except BaseException as exc:
    outcome = f"{type(exc).__name__}: {str(exc)[:150]}"
took = time.perf_counter() - start
grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024.0
print(f"{took:.4f}\\t{grown:.1f}\\t{outcome}")
"""


def hostile_copy(good: str, bad: str, member: str, gigabytes: float) -> None:
    """``good`` with ``member`` replaced by a deflated zero array of about ``gigabytes`` GB
    (same trailing shape, so only its length is wrong), written in chunks."""
    with np.load(good) as data:
        arrays = {k: data[k] for k in data.files}
    row = arrays[member][:1]
    rows = int(gigabytes * 1e9 / max(row.nbytes, 1))
    shape = (rows,) + row.shape[1:]
    with zipfile.ZipFile(bad, "w", zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
        for name, value in arrays.items():
            if name != member:
                zf.writestr(name + ".npy", _npy(value))
                continue
            with zf.open(name + ".npy", "w", force_zip64=True) as fh:
                npy_format.write_array_header_1_0(fh, {"descr": npy_format.dtype_to_descr(
                    row.dtype), "fortran_order": False, "shape": shape})
                chunk = bytes(64 << 20)
                left = rows * row.nbytes
                while left > 0:
                    fh.write(chunk[:min(left, len(chunk))])
                    left -= len(chunk)


def _npy(array) -> bytes:
    import io
    fh = io.BytesIO()
    np.save(fh, array, allow_pickle=False)
    return fh.getvalue()


def measure(path: str) -> tuple[float, float, float, str]:
    """(wall s, peak RSS MiB, its growth during the load MiB, outcome) of Shoot.load(path) in
    a fresh process (imports first)."""
    proc = subprocess.Popen([sys.executable, "-c", CHILD, path], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=dict(os.environ),
                            cwd=os.path.dirname(path))  # not the checkout: PYTHONPATH decides
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    print("  " + out.splitlines()[0] if out else "  (no output)")
    line = next((ln for ln in out.splitlines() if "\t" in ln),
                "nan\tnan\t" + out.strip()[-150:])
    seconds, grown, outcome = line.split("\t", 2)
    return float(seconds), usage.ru_maxrss / 1024.0, float(grown), outcome


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--member", default="hist.vertical.values")
    parser.add_argument("--gb", type=float, default=1.5)
    args = parser.parse_args()
    from morphorod_core import Shoot, ShootParams
    import morphorod_core
    with tempfile.TemporaryDirectory() as tmp:
        good, bad = os.path.join(tmp, "good.npz"), os.path.join(tmp, "bad.npz")
        shoot = Shoot(ShootParams.paper_growing(), n_elements=24)
        shoot.advance(6 * 3600.0)
        shoot.save(good)
        t0 = time.perf_counter()
        hostile_copy(good, bad, args.member, args.gb)
        print(f"morphorod_core from {os.path.dirname(morphorod_core.__file__)}")
        print(f"hostile file: {os.path.getsize(bad) / 1e6:.2f} MB on disk, member "
              f"'{args.member}' of {args.gb:g} GB zeros (built in {time.perf_counter() - t0:.1f} s)")
        for label, path in (("valid file", good), ("hostile file", bad)):
            seconds, rss, grown, outcome = measure(path)
            print(f"{label:13s} load {seconds * 1e3:10.1f} ms   peak RSS {rss:8.1f} MiB "
                  f"(+{grown:.1f} MiB during the load)   {outcome}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
