#!/usr/bin/env python3
"""Contact's cost on a long run (docs/model.md §12): the 30-day ``upright`` shoot with the ground
and self-contact on against the same shoot with contact off.

Runs ``upright`` to day 30 with contact off, saves the state, then advances two copies of it,
one with ``contact.ground`` and ``contact.self`` on (the shoot stands: nothing touches) and one
without, alternating blocks of steps in one process, and prints ms/step of each at N = the
day-30 mesh and their ratio (the target: contact on but untouched costs at most 10 % more). The
same comparison is printed on a fresh 128-element ``paper_constant`` shoot.

    ./dev py scripts/benchmark_contact_day30.py            # 30 days first (a couple of minutes)
    ./dev py scripts/benchmark_contact_day30.py --days 5
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from morphorod_core import Shoot, ShootParams  # noqa: E402
from morphorod_core.parameters import DAY  # noqa: E402
from morphorod_core.scenarios import scenario  # noqa: E402

CONTACT = {"contact.ground": True, "contact.self": True}


def compare(label: str, off: Shoot, blocks: int = 30, steps: int = 10) -> None:
    """ms/step of ``off`` and of a copy with contact on, alternating blocks (CPU time)."""
    on = copy.deepcopy(off)
    on.update_params(**CONTACT)
    for shoot in (off, on):
        for _ in range(steps):
            shoot.step()
    t_off, t_on = [], []
    for _ in range(blocks):
        for shoot, out in ((off, t_off), (on, t_on)):
            start = time.process_time()
            for _ in range(steps):
                shoot.step()
            out.append(1e3 * (time.process_time() - start) / steps)
    a, b = np.array(t_off), np.array(t_on)
    print(f"{label}: {off.n_elements} elements; contact off {np.median(a):.3f} ms/step "
          f"(best {a.min():.3f}), on {np.median(b):.3f} (best {b.min():.3f}); on/off median "
          f"{np.median(b) / np.median(a):.3f}, best {b.min() / a.min():.3f}; contacts "
          f"{on.last_solve.contacts}, min gap {on.last_solve.min_gap:.3g} m")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--days", type=int, default=30)
    parser.add_argument("--blocks", type=int, default=30)
    args = parser.parse_args()
    compare("paper_constant, fresh", Shoot(ShootParams.paper_constant(), 128), args.blocks)
    sc = scenario("upright")
    shoot = Shoot(sc.params(), sc.n_elements)
    start = time.perf_counter()
    shoot.advance(args.days * DAY)
    print(f"upright to day {args.days} without contact: {time.perf_counter() - start:.0f} s, "
          f"tip z = {shoot.tip[2]:.3f} m")
    compare(f"upright, day {args.days}", shoot, args.blocks)


if __name__ == "__main__":
    main()
