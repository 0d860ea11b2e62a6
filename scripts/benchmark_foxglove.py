#!/usr/bin/env python3
"""What the Foxglove view costs per tick, against the ROS messages of the same tick.

    ./dev py scripts/benchmark_foxglove.py            # N = 128, 512, 2048
    ./dev py scripts/benchmark_foxglove.py --n 128 --repeat 200

For each rod size: the wall time to build and encode the ``foxglove.SceneUpdate`` (centreline,
light arrow, base frame) and the ``Point3InFrame``, and the time of the node's own ROS
conversions of that tick (the serialized PoseArray and Marker, the PointStamped), measured
alternately in the same run (best of ``--repeat``, so a busy machine disturbs both alike); the
ratio is the figure. A channel nobody subscribes to costs nothing (not measured).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from morphorod_core.parameters import ShootParams  # noqa: E402
from morphorod_core.shoot import Shoot  # noqa: E402
from morphorod_ros import foxglove_conversions as fc  # noqa: E402
from morphorod_ros import ros_conversions as conv  # noqa: E402


def ros_tick(shoot, positions, quaternions):
    stamp = conv.plant_time_to_msg(shoot.t)
    pose = getattr(conv, "pose_array_cdr", conv.pose_array)
    marker = getattr(conv, "centerline_marker_cdr", conv.centerline_marker)
    pose(positions, quaternions, "world", stamp)
    conv.point_stamped(positions[-1], "world", stamp)
    marker(positions, "world", stamp, width=1e-3)


def foxglove_tick(shoot, positions, quaternions, curvature):
    fc.scene_update(shoot.t, positions, quaternions, curvature, 1e-3, (1.0, 0.0, 0.0),
                    "world").encode()
    fc.tip_point(shoot.t, positions[-1], "world").encode()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[128, 512, 2048])
    parser.add_argument("--repeat", type=int, default=100)
    args = parser.parse_args(argv)
    print(f"{'N':>6} {'ROS msgs (ms)':>14} {'Foxglove (ms)':>14} {'ratio':>7}")
    for n in args.n:
        shoot = Shoot(ShootParams(), n_elements=n)
        shoot.advance(600.0)
        positions, quaternions, curvature = shoot.positions, shoot.quaternions, shoot.curvature
        best = {"ros": float("inf"), "fox": float("inf")}
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            ros_tick(shoot, positions, quaternions)
            t1 = time.perf_counter()
            foxglove_tick(shoot, positions, quaternions, curvature)
            t2 = time.perf_counter()
            best["ros"] = min(best["ros"], t1 - t0)
            best["fox"] = min(best["fox"], t2 - t1)
        print(f"{n:>6} {best['ros'] * 1e3:>14.3f} {best['fox'] * 1e3:>14.3f} "
              f"{best['fox'] / best['ros']:>7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
