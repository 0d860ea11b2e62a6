#!/usr/bin/env python3
"""Benchmark the shoot node: sustained tick rate vs time_scale, CPU use, per-tick latency.

    ./dev py scripts/benchmark_node.py                      # default config, time_scale 600..
    ./dev py scripts/benchmark_node.py --scales 3600 7200 --duration 10

For every time_scale the node is started as its own process with config/shoot.yaml (the
default config: rate 10 Hz, 128 elements) plus ``time_scale``, in a private DDS domain. This
process subscribes to ``tip`` and ``diagnostics`` and measures, after a warm-up:

* achieved tick rate (tip messages per wall second) and real-time factor (plant seconds of the
  tip stamps per wall second); a time_scale is *sustained* if both reach 95 % of the target;
* CPU use of the node process: (user + system time from /proc) / wall time, 1.0 = one core;
* per-tick latency: from the start of the tick callback to the last publish call returning
  (the node's ``tick_latency_max`` and mean compute/publish times from its diagnostics), and
  the jitter of the tip arrival intervals seen here.

It stops at the first time_scale that is not sustained (unless --all) and prints the highest
sustained one. First it times one tick's publishing in this process (``--publish-only``: just
that), the message objects against the serialized messages the node sends, alternating. Figures depend on the machine and on the plant's age (elements are added as the
shoot grows): the element count at the end of each window is printed.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import rclpy  # noqa: E402
import rclpy.node  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (all its threads), from /proc/<pid>/stat."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def node_executable() -> list[str]:
    exe = Path(sys.executable).parent / "shoot_node"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "morphorod_ros.shoot_node"]


def aged_state(hours: float, n_elements: int, path: Path) -> int:
    """Write the state of a default shoot grown for ``hours`` plant hours; its element count."""
    from morphorod_core.parameters import ShootParams
    from morphorod_core.shoot import Shoot

    shoot = Shoot(ShootParams(), n_elements=n_elements or 128)
    shoot.advance(hours * 3600.0)
    shoot.save(path)
    return shoot.n_elements


def measure(time_scale: float, args, domain: int) -> dict:
    ns = f"/bench{os.getpid()}_{int(time_scale)}"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    argv = node_executable() + ["--ros-args", "--params-file", str(args.params_file),
                                "-p", f"time_scale:={float(time_scale)}", "-r", f"__ns:={ns}",
                                "--log-level", "warn"]
    if args.rate:
        argv += ["-p", f"rate:={float(args.rate)}"]
    if args.n_elements:
        argv += ["-p", f"n_elements:={args.n_elements}"]
    if args.state:
        argv += ["-p", f"state_file:={args.state}"]
    context = rclpy.Context()
    context.init(domain_id=domain)
    executor = SingleThreadedExecutor(context=context)
    node = rclpy.node.Node("benchmark", context=context)
    executor.add_node(node)
    tips: list[tuple[float, float]] = []
    diags: list[dict] = []
    node.create_subscription(PointStamped, f"{ns}/tip", lambda m: tips.append(
        (time.perf_counter(), m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)), 50)
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.append(
        {kv.key: kv.value for kv in m.status[0].values})
        if m.status[0].name == f"{ns}/shoot" else None, 10)
    log = open(os.devnull, "w")
    proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while not tips:
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError(f"no tip from the node (exit code {proc.poll()})")
            executor.spin_once(timeout_sec=0.05)
        if args.state:
            client = node.create_client(Trigger, f"{ns}/shoot/load_state")
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    raise RuntimeError("no load_state service")
                executor.spin_once(timeout_sec=0.05)
            future = client.call_async(Trigger.Request())
            while not future.done():
                executor.spin_once(timeout_sec=0.05)
            if not future.result().success:
                raise RuntimeError(future.result().message)

        def spin_for(seconds):
            end = time.perf_counter() + seconds
            while time.perf_counter() < end:
                executor.spin_once(timeout_sec=0.01)

        spin_for(args.warmup)
        first = len(tips)
        first_diag = len(diags)
        wall0, cpu0 = time.perf_counter(), cpu_seconds(proc.pid)
        spin_for(args.duration)
        wall1, cpu1 = time.perf_counter(), cpu_seconds(proc.pid)
        window = [t for t in tips[first:] if t[0] <= wall1]
        window_diags = diags[first_diag:] or diags[-1:]
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            code = proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
        log.close()
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    if len(window) < 2:
        raise RuntimeError("fewer than two tips in the window")
    span = window[-1][0] - window[0][0]
    rate = (len(window) - 1) / span
    rtf = (window[-1][1] - window[0][1]) / span
    intervals = [b[0] - a[0] for a, b in zip(window, window[1:])]

    def diag(key, fn=max):
        values = [float(d[key]) for d in window_diags if key in d]
        return fn(values) if values else float("nan")

    return {
        "time_scale": time_scale, "tick_rate": rate, "rtf": rtf,
        "cpu": (cpu1 - cpu0) / (wall1 - wall0),
        "latency_max": diag("tick_latency_max"),
        "compute_mean": diag("tick_compute_time", statistics.mean),
        "publish_mean": diag("publish_wall_time", statistics.mean),
        "publish_cpu": diag("publish_cpu_time", statistics.mean),
        "step_mean": diag("step_wall_time", statistics.mean),
        "jitter": statistics.pstdev(intervals) if len(intervals) > 1 else 0.0,
        "n_elements": int(diag("n_elements")),
        "exit_code": code,
    }


def publishing_cost(n_elements: int, repeats: int, domain: int) -> None:
    """Per-tick publishing cost in this process: the message objects vs the serialized bytes.

    One tick publishes the centerline (PoseArray), the tip and the marker, each to a topic with a
    matched subscriber, from a default shoot of ``n_elements`` grown one plant hour. Both ways
    are timed alternately, best and median of ``repeats`` ticks each.
    """
    from geometry_msgs.msg import PoseArray
    from visualization_msgs.msg import Marker

    from morphorod_core.parameters import ShootParams
    from morphorod_core.shoot import Shoot
    from morphorod_ros import ros_conversions as conv

    shoot = Shoot(ShootParams(), n_elements=n_elements)
    shoot.advance(3600.0)
    context = rclpy.Context()
    context.init(domain_id=domain)
    node = rclpy.node.Node("publish_benchmark", context=context)
    pubs = {}
    for kind, topic in ((PoseArray, "centerline"), (PointStamped, "tip"),
                        (Marker, "centerline_marker")):
        pubs[topic] = node.create_publisher(kind, topic, 10)
        node.create_subscription(kind, topic, lambda msg: None, 10)
    width = 2.0 * shoot.params["radius"]

    def objects():
        stamp = conv.plant_time_to_msg(shoot.t)
        positions = shoot.positions
        pubs["centerline"].publish(conv.pose_array(positions, shoot.quaternions, "world", stamp))
        pubs["tip"].publish(conv.point_stamped(positions[-1], "world", stamp))
        pubs["centerline_marker"].publish(conv.centerline_marker(positions, "world", stamp,
                                                                 width=width))

    def serialized():
        stamp = conv.plant_time_to_msg(shoot.t)
        positions = shoot.positions
        pubs["centerline"].publish(conv.pose_array_cdr(positions, shoot.quaternions, "world",
                                                       stamp))
        pubs["tip"].publish(conv.point_stamped(positions[-1], "world", stamp))
        pubs["centerline_marker"].publish(conv.centerline_marker_cdr(positions, "world", stamp,
                                                                     width=width))

    times = {objects: [], serialized: []}
    try:
        for fn in (objects, serialized):  # warm-up: templates, DDS matching
            for _ in range(20):
                fn()
        for _ in range(repeats):
            for fn in (objects, serialized):
                t0 = time.perf_counter()
                fn()
                times[fn].append(time.perf_counter() - t0)
    finally:
        node.destroy_node()
        context.try_shutdown()
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"publishing per tick (PoseArray + tip + marker), N = {shoot.n_elements}, {repeats} "
          f"ticks each, alternating (load average {load}):")
    for fn, label in ((objects, "message objects (before)"), (serialized, "serialized (now)")):
        print(f"  {label:<26} best {min(times[fn]) * 1e3:7.3f} ms   median "
              f"{statistics.median(times[fn]) * 1e3:7.3f} ms")
    print(f"  target <= 2 ms per tick; speed-up (median) "
          f"{statistics.median(times[objects]) / statistics.median(times[serialized]):.0f}x")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scales", type=float, nargs="+",
                        default=[600, 1800, 3600, 7200, 14400, 28800, 57600, 115200])
    parser.add_argument("--duration", type=float, default=6.0, help="measured seconds per scale")
    parser.add_argument("--warmup", type=float, default=2.0, help="seconds before measuring")
    parser.add_argument("--params-file", type=Path, default=ROOT / "config" / "shoot.yaml",
                        help="parameters of the node (default: config/shoot.yaml)")
    parser.add_argument("--rate", type=float, default=0.0, help="override rate (Hz)")
    parser.add_argument("--n-elements", type=int, default=0, help="override n_elements")
    parser.add_argument("--all", action="store_true", help="go on after a failing scale")
    parser.add_argument("--age", type=float, default=0.0,
                        help="start from a shoot grown this many plant hours (via ~/load_state)")
    parser.add_argument("--publish-only", action="store_true",
                        help="only the in-process publishing cost, no node runs")
    args = parser.parse_args(argv)
    domain = 1 + (os.getpid() * 31) % 229
    publishing_cost(args.n_elements or 128, 300, domain)
    if args.publish_only:
        return 0
    args.state = None
    age_text = ""
    if args.age > 0:
        import tempfile
        args.state = str(Path(tempfile.mkdtemp(prefix="morphorod_bench_")) / "aged.npz")
        elements = aged_state(args.age, args.n_elements, Path(args.state))
        age_text = f", plant aged {args.age:g} h ({elements} elements)"
    print(f"shoot_node benchmark: {args.params_file.name}{age_text}, {os.cpu_count()} CPU(s), window "
          f"{args.duration:g} s after {args.warmup:g} s warm-up, domain {domain}")
    header = (f"{'time_scale':>10} {'ticks/s':>8} {'RTF':>9} {'RTF/ts':>7} {'CPU':>6} "
              f"{'step ms':>8} {'compute ms':>10} {'publish ms':>10} {'pub CPU ms':>10} "
              f"{'latency max ms':>14} "
              f"{'jitter ms':>9} {'elements':>8}  sustained")
    print(header)
    best = None
    target_rate = None
    for scale in args.scales:
        r = measure(scale, args, domain)
        if target_rate is None:
            target_rate = args.rate or 10.0
        ok = r["tick_rate"] >= 0.95 * target_rate and r["rtf"] >= 0.95 * scale
        print(f"{scale:>10g} {r['tick_rate']:>8.2f} {r['rtf']:>9.1f} {r['rtf'] / scale:>7.3f} "
              f"{r['cpu']:>6.2f} {r['step_mean'] * 1e3:>8.2f} {r['compute_mean'] * 1e3:>10.2f} "
              f"{r['publish_mean'] * 1e3:>10.2f} {r['publish_cpu'] * 1e3:>10.2f} "
              f"{r['latency_max'] * 1e3:>14.2f} "
              f"{r['jitter'] * 1e3:>9.2f} {r['n_elements']:>8}  {'yes' if ok else 'NO'}"
              + ("" if r["exit_code"] == 0 else f"  (exit code {r['exit_code']})"), flush=True)
        if ok:
            best = scale
        elif not args.all:
            break
    print(f"highest sustained time_scale: {best:g}" if best else "no time_scale sustained")
    return 0


if __name__ == "__main__":
    sys.exit(main())
