"""How long inverse kinematics takes on random robots, and whether ``max_time`` bounds it.

    OMP_NUM_THREADS=1 python benchmarks/ik_time_bounds.py [cases] [seed] [max_time_s]

Draws ``cases`` (default 150) robots, states and target base kinematics the way the randomised
campaign does (``ctr_fmu.validation.campaign.draw_state`` / ``draw_q_b``, seeded), solves the
forward problem at the target's base kinematics and then ``inverse_kinematics`` to its tip from the
drawn state, with ``max_time`` (default 30 s). Prints the cases solved, the targets reached, the
total, median, p90 and largest wall time, and every case slower than ``max_time``
(docs/reliability.md, "Time bounds").
"""

import sys
import time

import numpy as np

import ctr_fmu
from ctr_fmu.validation.campaign import draw_q_b, draw_state


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    cases = int(argv[0]) if argv else 150
    seed = int(argv[1]) if len(argv) > 1 else 1
    max_time = float(argv[2]) if len(argv) > 2 else 30.0
    rng = np.random.default_rng(seed)

    def uniform(lo, hi):
        return float(rng.uniform(lo, hi))

    def choice(options):
        return options[int(rng.integers(len(options)))]

    times, reached, late = [], 0, []
    for k in range(cases):
        robot, q_b, force, frame = draw_state(uniform, choice)
        q_target = draw_q_b(robot, uniform)
        target = ctr_fmu.forward(robot, q_target, force, frame=frame)
        if not target.converged:
            continue
        t0 = time.perf_counter()
        sol = ctr_fmu.inverse_kinematics(robot, target.tip_position, force, guess=q_b, frame=frame, max_time=max_time)
        times.append(time.perf_counter() - t0)
        reached += sol.converged
        if times[-1] > max_time:
            late.append(f"case {k}: {times[-1]:.2f} s ({sol.message})")
    t = np.array(times)
    print(f"{t.size} cases solved, {reached} targets reached; wall time total {t.sum():.1f} s, median {np.median(t):.3f} s, "
          f"p90 {np.percentile(t, 90):.2f} s, max {t.max():.2f} s (max_time {max_time:g} s)")
    for line in late:
        print("  over max_time:", line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
