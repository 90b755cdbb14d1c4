"""How much the kernels' speed depends on where their arrays start in a cache line (docs/benchmarks.md,
session 18).

    OMP_NUM_THREADS=1 python benchmarks/buffer_alignment.py [--order 3] [--rounds 15] [--calls 200]

One build, the working tree's. Each round makes fresh copies of every array the residual and the
analytic Jacobian kernels write (benchmarks/ab_compare.py's work, at Table I's state) at each
placement: every array on a cache line (as ``ctr_fmu._kernels.buffers.aligned_zeros`` allocates them),
every array 16, 32 or 48 bytes past one (NumPy's allocator guarantees 16-byte alignment only), and
each array at a random offset. The placements are timed alternately within the round (median of
``--calls`` calls each), and the script prints, per kernel and placement, the median time and the
median over rounds of its ratio to the aligned placement of the same round.
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import numpy as np

PLACEMENTS = (0, 16, 32, 48, "random")


def _ab_compare():
    spec = importlib.util.spec_from_file_location("ab_compare", Path(__file__).with_name("ab_compare.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def measure(kind: str, order: int, rounds: int, calls: int, seed: int = 0) -> dict:
    """``{placement: (median time s, median ratio to placement 0)}`` for the kernel ``kind``
    ("residual" or "jacobian")."""
    import ctr_fmu
    from ctr_fmu.validation.bench import median_time

    ab = _ab_compare()
    rng = np.random.default_rng(seed)
    times = {p: [] for p in PLACEMENTS}
    for _ in range(rounds):
        for p in PLACEMENTS:
            work = ab._work(ctr_fmu, kind, order, rng if p == "random" else p)
            times[p].append(median_time(work, calls))
    aligned = np.array(times[0])
    return {p: (float(np.median(t)), float(np.median(np.array(t) / aligned))) for p, t in times.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--order", type=int, default=3, help="basis order (default 3)")
    parser.add_argument("--rounds", type=int, default=15, help="rounds (default 15)")
    parser.add_argument("--calls", type=int, default=200, help="calls per timing (default 200)")
    args = parser.parse_args(argv)
    print(f"basis order {args.order}, {args.rounds} rounds of {args.calls} calls per placement")
    for kind in ("residual", "jacobian"):
        for p, (t, ratio) in measure(kind, args.order, args.rounds, args.calls).items():
            where = {0: "on a cache line", "random": "random offsets"}.get(p, f"{p} bytes past a line")
            print(f"  {kind:9s} {where:22s} {1e6 * t:8.1f} us   {ratio:.3f} of the aligned time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
