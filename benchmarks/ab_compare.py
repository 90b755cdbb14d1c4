"""A change's speed against an earlier commit, in one process (docs/benchmarks.md, session 13).

    OMP_NUM_THREADS=1 python benchmarks/ab_compare.py <revision> [residual|jacobian|warm_forward|tracker ...]
        [--order 3] [--rounds 31] [--calls 200] [--realign]

The package as it was at ``revision`` (``git archive``) is unpacked under another name
(``ctr_fmu_base``) into a temporary folder (its numba cache beside its sources there) and imported
beside the working tree's ``ctr_fmu``: its modules import each other relatively, so the two builds
share no code. Each round calls the base's work and the working tree's alternately
(:func:`ctr_fmu.validation.bench.alternated_times`, ``--calls`` pairs; the tracker: one pair of
runs), so the machine's phase, which moves both alike, cancels in the per-round ratio; the script
prints the median ratio ``new / base`` over the rounds. Two processes on two cores (session 12's
harness) see the two cores' phases apart; here the pair shares one.

The work is that of the bench at Table I's state (:mod:`ctr_fmu.validation.realtime`: ``q_b = [40 mm,
80 mm, 0, 0]`` under ``[0.2, 0.3, -0.2] N`` spatial, energy variant): ``residual`` is
``_kernels.residual.evaluate``, ``jacobian`` ``_kernels.tangent.residual_jacobian`` (the kernels
called directly), ``warm_forward`` ``forward`` after a 1 mm step of D1 from the equilibrium there
(its Jacobian carried), ``tracker`` an ``EstimatorTracker("lm", "spatial")`` along 100 steps of the
trajectory (from a cold estimate at its start, made once). The base's kernels compile on the first
run (one to four minutes).

``--realign`` (the kernels only) gives each round fresh copies of the kernels' arrays, each at a
random offset (a multiple of 8 bytes) in a buffer of its own. A build's speed depends by a few per
cent on where its arrays fall relative to cache lines and pages, and that placement is fixed for a
process: two identical copies of the Jacobian kernel differed by 2 % in one process and by up to 8 %
in single rounds (docs/benchmarks.md, session 17). Realigned rounds sample the placements instead.
"""

from __future__ import annotations

import argparse
import io
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

BASE_NAME = "ctr_fmu_base"
WORK = ("residual", "jacobian", "warm_forward", "tracker")
REPO = Path(__file__).resolve().parents[1]


def export_package(revision: str, folder: Path, name: str = BASE_NAME) -> Path:
    """Unpack ``ctr_fmu/`` as it was at ``revision`` into ``folder/name`` (a package that imports
    itself relatively), with the repository's ``models/`` as its ``models`` package data, as an
    install has them; returns that package's folder."""
    data = subprocess.run(["git", "-C", str(REPO), "archive", revision, "ctr_fmu", "models"], check=True,
                          capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(folder, filter="data")
    target = folder / name
    (folder / "ctr_fmu").rename(target)
    (folder / "models").rename(target / "models")  # the package data an install puts there
    return target


def _placed_copy(x, place=None):
    """A copy of ``x`` in a buffer of its own, which the returned view keeps alive: on a cache line
    (``place`` None, as the kernels' own buffers are: ctr_fmu/_kernels/buffers.py), ``place`` bytes
    past one (an int, a multiple of 8 below 64), or with a generator ``place`` at a random offset (a
    multiple of 8 bytes, up to 504)."""
    import numpy as np

    from ctr_fmu._kernels.buffers import aligned_zeros

    if place is None or isinstance(place, int):
        skip = 0 if place is None else place // x.itemsize
        y = aligned_zeros(x.size + skip, x.dtype)[skip:].reshape(x.shape)
    else:
        k = int(place.integers(0, 64))
        y = np.zeros(x.size + 64, dtype=x.dtype)[k:k + x.size].reshape(x.shape)
    y[...] = x
    return y


def _work(pkg, kind: str, order: int, place=None):
    """A zero-argument callable doing ``kind`` with the package ``pkg`` (module docstring); ``place``
    places the kernels' arrays (:func:`_placed_copy`)."""
    from importlib import import_module

    from ctr_fmu.model.shipped import shipped_models
    from ctr_fmu.validation.realtime import D1_STEP, START_FORCE_N, START_Q_B

    def sub(name):
        return import_module(f"{pkg.__name__}.{name}")

    robot = pkg.load_robot(shipped_models() / "table1.toml").with_discretisation(basis_order=order)
    model = sub("statics.solve").static_model(robot, "spatial", "energy", None)
    start = pkg.forward(robot, START_Q_B, START_FORCE_N, frame="spatial")
    q = start.q
    a = model.arrays
    R, frames, traj, ws = (_placed_copy(b, place) for b in model.buffers)
    F = START_FORCE_N.copy()
    if kind == "residual":
        evaluate = sub("_kernels.residual").evaluate
        return lambda: evaluate(q, F, True, model.gravity, True, a.ip, a.fp, R, frames, traj, ws)
    if kind == "warm_forward":
        moved = START_Q_B + D1_STEP
        return lambda: pkg.forward(robot, moved, F, frame="spatial", guess=start)
    if kind == "jacobian":
        kernel = sub("_kernels.tangent").residual_jacobian
        jws = tuple(_placed_copy(w, place) for w in model._jac_ws)
        jac = _placed_copy(model._jac, place)
        return lambda: kernel(q, F, True, model.gravity, True, a.ip, a.fp, frames, traj, jac, *jws)
    path = sub("validation.realtime").tracker_trajectory(robot, 100)  # each build's own robot and states
    est = sub("estimation")

    first = est.estimate(robot, path[0][0], path[0][2].tau_b, frame="spatial")

    def track():
        tracker = est.EstimatorTracker(robot, method="lm", frame="spatial", initial=first)
        for q_b, _, eq in path[1:]:
            tracker.step(q_b, eq.tau_b)
    return track


def compare(base, new, kind: str, order: int, rounds: int, calls: int, realign: bool = False) -> dict:
    """The base's and the new build's work alternated (:func:`ctr_fmu.validation.bench.alternated_times`):
    their median times and the median of the per-round ratios ``new / base``; with ``realign`` (the
    kernels), each round with its own placement of the arrays (module docstring)."""
    import numpy as np

    from ctr_fmu.validation.bench import alternated_times

    calls = 1 if kind == "tracker" else calls
    if not (realign and kind in ("residual", "jacobian")):
        base_work, new_work = _work(base, kind, order), _work(new, kind, order)
        t_new, t_base, ratio = alternated_times(new_work, base_work, calls, rounds)
        return {"work": kind, "base_s": t_base, "new_s": t_new, "ratio": ratio}
    rng = np.random.default_rng(0)
    runs = [alternated_times(_work(new, kind, order, rng), _work(base, kind, order, rng), calls, 1)
            for _ in range(rounds)]
    t_new, t_base, ratios = (np.array(column) for column in zip(*runs))
    return {"work": kind, "base_s": float(np.median(t_base)), "new_s": float(np.median(t_new)),
            "ratio": float(np.median(ratios))}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("revision", help="the commit to compare against (any git revision)")
    parser.add_argument("work", nargs="*", default=list(WORK), choices=WORK)
    parser.add_argument("--order", type=int, default=3, help="basis order (default 3)")
    parser.add_argument("--rounds", type=int, default=31, help="rounds (default 31)")
    parser.add_argument("--calls", type=int, default=200, help="calls per timing of a kernel (default 200)")
    parser.add_argument("--realign", action="store_true",
                        help="the kernels: fresh arrays at random offsets in every round (module docstring)")
    args = parser.parse_args(argv)
    folder = Path(tempfile.mkdtemp(prefix="ctr-fmu-ab-"))
    export_package(args.revision, folder)
    sys.path[:0] = [str(folder), str(REPO)]  # the working tree's package, not an installed one
    import importlib

    base = importlib.import_module(BASE_NAME)
    import ctr_fmu as new

    if Path(new.__file__).resolve().parent != REPO / "ctr_fmu":
        raise SystemExit(f"imported {new.__file__}, not the working tree's package in {REPO}")

    print(f"{args.revision} (base) against the working tree, basis order {args.order}, {args.rounds} rounds")
    for kind in args.work:
        r = compare(base, new, kind, args.order, args.rounds, args.calls, args.realign)
        print(f"  {kind:9s} base {1e6 * r['base_s']:9.1f} us  new {1e6 * r['new_s']:9.1f} us  new/base {r['ratio']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
