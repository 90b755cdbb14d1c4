"""What settling the guide's torsion costs, and how often a block is ill-conditioned (docs/model.md §6.6).

    OMP_NUM_THREADS=1 python benchmarks/guide_settling.py [draws] [seed]

1. Table 1 at basis orders 1 and 3 from ``q_b = [40 mm, 80 mm, 0, 0]`` under ``F = [0.2, 0.3, -0.2] N``
   (spatial), the bench's cold-forward case: the median of a cold ``forward`` and of
   ``relax_guide_torsion`` on its result (every cold forward pays it once, and a second solve only
   where it moved the shape coordinates by more than ``SETTLED``).
2. ``draws`` (default 400) robots and states drawn as the property tests and the campaign draw them
   (``draw_state``, seeded): the share whose worst guide block, and worst exterior block, has a Gram
   matrix (the block's basis on its current section, with the fixed nominal scaling) of condition
   above 1e8, 1e12 and 1e16.
"""

import sys

import numpy as np

import ctr_fmu
from ctr_fmu._kernels.bases import evaluate as evaluate_basis
from ctr_fmu._kernels.layout import FP_C, FP_S, block_table, model_arrays, section_interval
from ctr_fmu.model.description import load_robot
from ctr_fmu.model.shipped import shipped_models
from ctr_fmu.statics.guide import relax_guide_torsion
from ctr_fmu.validation.bench import median_time
from ctr_fmu.validation.campaign import draw_state
from ctr_fmu.validation.realtime import START_Q_B

F = np.array([0.2, 0.3, -0.2])


def gram_conditions(robot, q_b) -> tuple[float, float]:
    """The worst Gram condition number of a guide block and of an exterior block at ``q_b``."""
    a = model_arrays(robot)
    n = robot.n_tubes
    D = np.asarray(q_b[:n])
    lengths = [t.length for t in robot.tubes]
    worst = [1.0, 1.0]
    for b, (_, s, t, _) in enumerate(block_table(n)):
        p = robot.discretisation.basis_order[s]
        start, end = section_interval(n, s, lengths, D)
        g, w = np.polynomial.legendre.leggauss(p + 1)  # exact for the degree-2p products
        X = 0.5 * (end - start) * (g + 1.0) + start + D[t]
        V = evaluate_basis(robot.discretisation.basis, X, a.fp[FP_C + b], a.fp[FP_S + b], p)[0]
        ev = np.linalg.eigvalsh(V.T @ (w[:, None] * V))
        cond = ev[-1] / ev[0] if ev[0] > 0 else np.inf
        worst[s >= n] = max(worst[s >= n], cond)
    return worst[0], worst[1]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    draws = int(argv[0]) if argv else 400
    seed = int(argv[1]) if len(argv) > 1 else 1
    for order in (1, 3):
        robot = load_robot(shipped_models() / "table1.toml").with_discretisation(basis_order=order)
        cold = median_time(lambda: ctr_fmu.forward(robot, START_Q_B, F, frame="spatial"), 30)
        eq = ctr_fmu.forward(robot, START_Q_B, F, frame="spatial")
        relax = median_time(lambda: relax_guide_torsion(robot, eq.q), 200)
        print(f"order {order}: cold forward {cold * 1e3:.3f} ms, relax_guide_torsion {relax * 1e6:.1f} us "
              f"({100 * relax / cold:.1f} %)")
    rng = np.random.default_rng(seed)
    conds = np.array([gram_conditions(*draw_state(lambda lo, hi: float(rng.uniform(lo, hi)),
                                                  lambda o: o[int(rng.integers(len(o)))])[:2]) for _ in range(draws)])
    for limit in (1e8, 1e12, 1e16):
        guide, exterior = (100 * (conds[:, k] > limit).mean() for k in (0, 1))
        print(f"{draws} draws (seed {seed}), Gram condition above {limit:.0e}: guide block {guide:.1f} %, "
              f"exterior block {exterior:.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
