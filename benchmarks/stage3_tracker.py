"""The estimator's step times inside the default intervention (issue 14 part 3: no spikes on the
intervention's own stage-3 history).

    OMP_NUM_THREADS=1 python benchmarks/stage3_tracker.py [scenario file]

Runs the scenario (``ctr_fmu.intervention.scenario.run``, navigation, perception and hybrid
control; default ``models/scenario.toml``) with every ``EstimatorTracker.step`` timed, wall and
thread CPU time. The trackers are reported in the order they were created: the intervention's own
(navigation and perception, stages 1-2) and the estimator unit's of the hybrid control loop
(stage 3, noisy readings at 1 kHz model time). For each: steps, median, p90, p99 and max, the
p99 / median ratio, the iterations per step and the steps that did not converge; then the run's
wall time.

A unit's initialisation solve (``Unit.initialize``: the FMU's first outputs, from the unloaded
state, with no earlier estimate to start from) is a tracker step too; it is reported on its own
line and left out of the step statistics, which are those of the loop's ``doStep`` calls. The
kernels are loaded from numba's cache before the run starts (``ensure_compiled``), so that no step
pays for it.
"""

import sys
import tempfile
import time

import numpy as np

from ctr_fmu.cosim.components import Unit
from ctr_fmu.estimation.tracker import EstimatorTracker
from ctr_fmu.intervention import scenario
from ctr_fmu.model.shipped import shipped_models
from ctr_fmu.statics.warmup import ensure_compiled


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    path = argv[0] if argv else shipped_models() / "scenario.toml"
    records = {}  # tracker -> [(wall s, cpu s, iterations, converged, in a unit's initialisation)]
    step = EstimatorTracker.step
    initial_solve = Unit._initial_solve
    initialising = [False]

    def timed(self, q_b, tau_b):
        t0, c0 = time.perf_counter(), time.thread_time()
        est = step(self, q_b, tau_b)
        records.setdefault(id(self), []).append((time.perf_counter() - t0, time.thread_time() - c0, est.iterations,
                                                 est.converged, initialising[0]))
        return est

    def marked(self):
        initialising[0] = True
        try:
            return initial_solve(self)
        finally:
            initialising[0] = False

    EstimatorTracker.step = timed
    Unit._initial_solve = marked
    ensure_compiled()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as out:
        scenario.run(path, out=out, progress=lambda *_: None)
    wall = time.perf_counter() - t0
    for label, rows in zip(("stages 1-2 (the intervention's tracker)", "stage 3 (the estimator unit)"),
                           records.values()):
        a = np.array(rows)
        for row in a[a[:, 4] == 1]:
            print(f"{label}: initialisation solve {1e3 * row[0]:.2f} ms wall, {row[2]:.0f} iterations")
        a = a[a[:, 4] == 0]
        w, c = 1e3 * a[:, 0], 1e3 * a[:, 1]
        print(f"{label}: {len(a)} steps, {int((a[:, 3] == 0).sum())} not converged, iterations median "
              f"{np.median(a[:, 2]):.0f} max {a[:, 2].max():.0f}")
        print(f"  wall ms: median {np.median(w):.3f}  p90 {np.percentile(w, 90):.3f}  p99 {np.percentile(w, 99):.3f}  "
              f"max {w.max():.3f}  p99/median {np.percentile(w, 99) / np.median(w):.2f}")
        print(f"  thread CPU ms: median {np.median(c):.3f}  p99 {np.percentile(c, 99):.3f}  "
              f"p99/median {np.percentile(c, 99) / np.median(c):.2f}")
        slow = np.argsort(w)[::-1][:3]
        print("  slowest steps (index: wall ms, iterations): "
              + ", ".join(f"{i}: {w[i]:.2f}, {a[i, 2]:.0f}" for i in slow))
    print(f"run wall time {wall:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
