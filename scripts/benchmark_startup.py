#!/usr/bin/env python3
"""Benchmark the first start: wall time to the first result, cold (empty numba cache) and warm.

    ./dev py scripts/benchmark_startup.py            # library and node, cold then warm
    ./dev py scripts/benchmark_startup.py --library  # the library only (no ROS)

Each figure is a fresh process, as a user meets it:

* library: ``python -c "Shoot().advance(600)"``, from the process start to ``advance`` returning;
* node: ``shoot_node --ros-args --params-file config/shoot.yaml`` in a private DDS domain, from
  the process start to the first ``tip`` message received here.

*Cold* points ``NUMBA_CACHE_DIR`` at a fresh temporary directory (what the first start after an
install or an edit of ``kernels.py`` finds); *warm* reuses one that a first run filled. Cold, the
process starts on the numpy code and compiles in the background (``kernels.load``); the time
until the compiled kernels are in use is printed too. The ratio cold / warm is measured in the
same run; the absolute figures depend on the machine's load (printed). To time another tree
(e.g. a commit before the background compile), copy this script into it and run it there with
``PYTHONPATH=<tree>``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LIBRARY = """
import time, sys
from morphorod_core import Shoot, kernels
shoot = Shoot()
shoot.advance(600.0)
first = time.time()
print("first", first, "compiled", bool(kernels.ENABLED), flush=True)
if "--switch" in sys.argv:
    wait = getattr(kernels, "wait_for_background", None)  # older code compiled in Shoot()
    if wait is not None:
        wait(600.0)
    print("switched", time.time(), bool(kernels.ENABLED), flush=True)
"""


def library(env: dict[str, str], switch: bool) -> tuple[float, float | None]:
    """Seconds from the process start to the first advance, and to the compiled kernels."""
    start = time.time()
    out = subprocess.run([sys.executable, "-c", LIBRARY] + (["--switch"] if switch else []),
                         env=env, cwd=ROOT, capture_output=True, text=True, timeout=900)
    if out.returncode:
        sys.exit(f"library run failed: {out.stderr.strip()}")
    fields = {line.split()[0]: line.split() for line in out.stdout.splitlines()}
    switched = float(fields["switched"][1]) - start if "switched" in fields else None
    return float(fields["first"][1]) - start, switched


def node(env: dict[str, str], domain: int) -> float:
    """Seconds from starting the node process to its first tip message arriving here."""
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.executors import SingleThreadedExecutor

    ns = f"/startup{os.getpid()}"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        listener = rclpy.create_node("startup_listener", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(listener)
        tips: list[float] = []
        listener.create_subscription(PointStamped, f"{ns}/tip",
                                     lambda _m: tips.append(time.time()), 10)
        exe = Path(sys.executable).parent / "shoot_node"
        argv = ([str(exe)] if exe.exists() else [sys.executable, "-m", "morphorod_ros.shoot_node"])
        start = time.time()
        proc = subprocess.Popen(argv + ["--ros-args", "--params-file", "config/shoot.yaml",
                                        "-r", f"__ns:={ns}"],
                                env=dict(env, ROS_DOMAIN_ID=str(domain),
                                         ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"), cwd=ROOT,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            while not tips and proc.poll() is None and time.time() - start < 600:
                executor.spin_once(timeout_sec=0.05)
        finally:
            proc.terminate()
            _, err = proc.communicate(timeout=30)
        if not tips:
            sys.exit(f"the node published no tip: {err.strip()}")
        return tips[0] - start
    finally:
        rclpy.shutdown(context=context)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--library", action="store_true", help="the library only (no ROS)")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    cache = tempfile.mkdtemp(prefix="morphorod-startup-")
    base = {k: v for k, v in os.environ.items() if k != "MORPHOROD_KERNELS"}
    try:
        rows = []
        env = dict(base, NUMBA_CACHE_DIR=cache)
        domain = 1 + os.getpid() % 229  # Fast DDS: ids above 232 do not work on Linux
        # cold: an empty cache; awaiting the switch also fills it for the warm runs
        rows.append(("library: Shoot().advance(600)", "cold", *library(env, switch=True)))
        if not args.library:
            shutil.rmtree(cache)
            os.mkdir(cache)
            rows.append(("node: first tip", "cold", node(env, domain), None))
            library(env, switch=True)  # waits for the node's compiler (the lock), then loads
        rows.append(("library: Shoot().advance(600)", "warm", *library(env, switch=False)))
        if not args.library:
            rows.append(("node: first tip", "warm", node(env, domain), None))
        warm = {what: t for what, label, t, _ in rows if label == "warm"}
        print(f"{'first result':32s} {'cache':5s} {'wall s':>7s} {'/ warm':>7s}  compiled in use")
        for what, label, t, switched in rows:
            extra = f"after {switched:.1f} s" if switched is not None else \
                ("at once" if label == "warm" else "-")
            print(f"{what:32s} {label:5s} {t:7.2f} {t / warm[what]:7.2f}  {extra}")
    finally:
        shutil.rmtree(cache, ignore_errors=True)


if __name__ == "__main__":
    main()
