"""How fast the shoot node answers while its physics is busy, against the same node idle.

Starts ``shoot_node`` twice as a separate process: at the default ``time_step`` (a tick is a few
sub-steps: idle most of the time) and with ``time_step`` 0.01 s at 3600x (36 000 sub-steps per
tick: the physics never rests). For each, prints the worst and median round trip of
get_parameters, set_parameters, pause, step, reset and save_state (services discovered first),
the tip messages per second, and the time from SIGTERM to exit. The busy/idle ratio is the
figure: the machine's load changes both alike.

    ./dev py scripts/node_responsiveness.py [--elements 128] [--rounds 5]
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))

from geometry_msgs.msg import PointStamped  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from ros_helpers import NodeProcess, RosGraph, fresh_domain, fresh_namespace, ros_env  # noqa: E402


def measure(extra: list[str], elements: int, rounds: int) -> dict[str, object]:
    domain, ns = fresh_domain(), fresh_namespace("resp")
    graph = RosGraph(domain)
    state = Path(tempfile.mkdtemp()) / "state.npz"
    argv = [sys.executable, "-m", "morphorod_ros.shoot_node", "--ros-args",
            "-p", f"n_elements:={elements}", "-p", "rate:=10.0", "-p", "time_scale:=3600.0",
            "-p", f"state_file:={state}", *extra, "-r", f"__ns:={ns}"]
    try:
        with NodeProcess(argv, ros_env(domain)) as proc:
            tester = graph.node()
            tips = []
            tester.create_subscription(PointStamped, f"{ns}/tip", tips.append, 50)
            graph.spin_until(lambda: tips, 60, "the first tip")
            fq = f"{ns}/shoot"
            calls = {
                "get_parameters": (GetParameters, "get_parameters",
                                   lambda: GetParameters.Request(names=["time_step"])),
                "set_parameters": (SetParameters, "set_parameters", lambda: SetParameters.Request(
                    parameters=[Parameter("growth_time", value=36000.0).to_parameter_msg()])),
                "pause": (SetBool, "pause", lambda: SetBool.Request(data=True)),
                "step": (Trigger, "step", Trigger.Request),
                "reset": (Trigger, "reset", Trigger.Request),
                "save_state": (Trigger, "save_state", Trigger.Request),
                "resume": (SetBool, "pause", lambda: SetBool.Request(data=False)),
            }
            clients = {k: tester.create_client(t, f"{fq}/{n}") for k, (t, n, _) in calls.items()}
            for client in clients.values():
                graph.spin_until(client.service_is_ready, 30, client.srv_name)
            took: dict[str, list[float]] = {k: [] for k in calls}
            for _ in range(rounds):
                for key, (_, _, request) in calls.items():
                    start = time.monotonic()
                    future = clients[key].call_async(request())
                    graph.spin_until(future.done, 30, key)
                    took[key].append(time.monotonic() - start)
            n0, t0 = len(tips), time.monotonic()
            graph.spin_until(lambda: time.monotonic() - t0 > 3.0, 10, "3 s of tips")
            tip_rate = (len(tips) - n0) / (time.monotonic() - t0)
            start = time.monotonic()
            code = proc.stop(signal.SIGTERM, timeout=30)
            stop = time.monotonic() - start
    finally:
        graph.close()
    return {"took": took, "tip_rate": tip_rate, "stop": stop, "code": code}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--elements", type=int, default=128)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    runs = {"idle": measure([], args.elements, args.rounds),
            "busy": measure(["-p", "time_step:=0.01"], args.elements, args.rounds)}
    print(f"shoot_node responsiveness, {args.elements} elements, 3600x at 10 Hz, "
          f"{args.rounds} rounds, {os.cpu_count()} CPU(s); busy = time_step 0.01 s "
          "(36 000 sub-steps per tick)")
    print(f"{'call':16s} {'idle max':>9s} {'busy max':>9s} {'busy median':>12s} {'ratio':>6s}")
    for key in runs["idle"]["took"]:
        idle, busy = runs["idle"]["took"][key], runs["busy"]["took"][key]
        print(f"{key:16s} {max(idle) * 1e3:7.1f}ms {max(busy) * 1e3:7.1f}ms "
              f"{statistics.median(busy) * 1e3:10.1f}ms {max(busy) / max(idle):6.2f}")
    for name, run in runs.items():
        print(f"{name}: tip messages {run['tip_rate']:.1f}/s, SIGTERM to exit {run['stop']:.2f} s "
              f"(exit code {run['code']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
