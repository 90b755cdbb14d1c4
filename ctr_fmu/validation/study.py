"""The seed's Fig. 3 study: random tip forces -> forward solve -> estimate from the base loads.

Samples run through any :class:`concurrent.futures.Executor` (a local process pool by default),
so a distributed engine's executor (Dask's ``Client.get_executor()``, which ``ctr-fmu estimate-study
--scheduler ADDRESS`` uses: :mod:`ctr_fmu.validation.cluster`) runs thousands of samples unchanged.
Each sample is a pure function of its inputs (robot, q_b, force, noise seed): the results do not
depend on where it ran.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np

from ..estimation import estimate
from ..estimation.readings import LEVER_ARM, reading_std
from ..model.robot import Robot
from ..statics.forward import forward

__all__ = ["SampleResult", "StudyResult", "plot", "random_forces", "report", "run_sample", "run_study"]


@dataclass(frozen=True)
class SampleResult:
    """One study sample (SI units)."""

    index: int
    true_force: np.ndarray
    estimated_force: np.ndarray
    predicted_std: np.ndarray
    true_tip: np.ndarray
    estimated_tip: np.ndarray
    forward_converged: bool
    converged: bool
    unique: bool | None  # Estimate.unique: None where the search stopped at its first exact fit
    seconds: float
    message: str

    @property
    def force_error(self) -> float:
        return float(np.abs(self.estimated_force - self.true_force).max())

    @property
    def tip_error(self) -> float:
        return float(np.linalg.norm(self.estimated_tip - self.true_tip))


def run_sample(robot: Robot, index: int, q_b, force, frame: str, noise_n: float, lever_arm: float,
               seed: int, check_uniqueness: bool = False) -> SampleResult:
    """Forward-solve under ``force`` (load ramping), then estimate cold ("lm") from the (noisy) base
    loads."""
    eq = forward(robot, q_b, force, frame=frame)
    nan3 = np.full(3, np.nan)
    if not eq.converged:
        return SampleResult(index, np.asarray(force), nan3, nan3, nan3, nan3, False, False, True, 0.0, eq.message)
    sigma = reading_std(noise_n, lever_arm) if noise_n > 0 else None
    tau = eq.tau_b.copy()
    if noise_n > 0:
        tau += np.random.default_rng([seed, index]).normal(size=4) * sigma
    t0 = time.perf_counter()
    est = estimate(robot, q_b, tau, frame=frame, reading_std=sigma, check_uniqueness=check_uniqueness)
    dt = time.perf_counter() - t0
    return SampleResult(index, np.asarray(force), est.tip_force, est.std if est.converged else nan3,
                        eq.tip_position, est.equilibrium.tip_position, True, est.converged, est.unique, dt, est.message)


@dataclass(frozen=True)
class StudyResult:
    samples: tuple[SampleResult, ...]
    noise_n: float

    @property
    def converged(self) -> int:
        return sum(s.converged for s in self.samples)

    def ok(self) -> list[SampleResult]:
        return [s for s in self.samples if s.converged]


def random_forces(samples: int, seed: int, force_range: float) -> np.ndarray:
    """Tip forces uniform in ``[-force_range, force_range]`` N per axis (the seed used 5 N)."""
    return np.random.default_rng(seed).uniform(-force_range, force_range, (samples, 3))


def run_study(robot: Robot, q_b, *, samples: int = 50, seed: int = 0, force_range: float = 5.0,
              frame: str = "local", noise_n: float = 0.0, lever_arm: float = LEVER_ARM,
              executor: Executor | None = None, progress: bool = True, check_uniqueness: bool = False) -> StudyResult:
    """Run the study; ``executor`` defaults to a process pool over the machine's cores;
    ``check_uniqueness`` runs every start of each cold estimate (``estimate``'s option)."""
    forces = random_forces(samples, seed, force_range)
    own = executor is None
    if own:
        executor = ProcessPoolExecutor(max_workers=os.cpu_count() or 1)
    try:
        futures = [executor.submit(run_sample, robot, k, np.asarray(q_b), f, frame, noise_n, lever_arm, seed,
                                   check_uniqueness) for k, f in enumerate(forces)]
        results = []
        for done, fut in enumerate(as_completed(futures), 1):
            results.append(fut.result())
            if progress:
                _progress(done, samples)
    finally:
        if own:
            executor.shutdown()
    return StudyResult(tuple(sorted(results, key=lambda s: s.index)), noise_n)


def _progress(done: int, total: int) -> None:
    width = 30
    filled = int(width * done / total)
    end = "\n" if done == total else ""
    if sys.stderr.isatty():
        print(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total}", end=end, file=sys.stderr, flush=True)
    elif done == total or done % max(1, total // 10) == 0:
        print(f"{done}/{total} samples", file=sys.stderr, flush=True)


def report(study: StudyResult) -> str:
    """The per-sample and summary figures as text."""
    lines = [f"{'#':>3} {'true force N':>26} {'estimated force N':>26} {'|dF| N':>9} {'|dtip| m':>9} {'ms':>7}"]
    for s in study.samples:
        lines.append(f"{s.index:>3} {np.array2string(s.true_force, precision=3):>26} "
                     f"{np.array2string(s.estimated_force, precision=3):>26} {s.force_error:>9.2e} "
                     f"{s.tip_error:>9.2e} {s.seconds * 1e3:>7.1f}" + ("" if s.converged else f"  FAILED: {s.message}"))
    ok = study.ok()
    n = len(study.samples)
    unique = [s for s in ok if s.unique]
    lines.append(f"converged: {study.converged}/{n} (forward failures: {sum(not s.forward_converged for s in study.samples)}, "
                 f"not unique within the reading noise: {sum(s.unique is False for s in ok)}, "
                 f"uniqueness not checked: {sum(s.unique is None for s in ok)})")
    for label, group in (("all converged", ok), ("unique", unique)):
        if not group:
            continue
        fe = np.array([s.force_error for s in group])
        te = np.array([s.tip_error for s in group])
        ts = np.array([s.seconds for s in group])
        lines.append(f"{label} ({len(group)}): worst force error {fe.max():.3e} N, worst tip-position error "
                     f"{te.max():.3e} m, time per estimate median {np.median(ts) * 1e3:.1f} ms (max {ts.max() * 1e3:.1f} ms)")
    if study.noise_n > 0 and unique:
        err = np.array([s.estimated_force - s.true_force for s in unique])
        std = np.array([s.predicted_std for s in unique])
        lines.append(f"noise {study.noise_n:g} N, unique estimates: empirical error std per axis "
                     f"{np.array2string(np.std(err, axis=0, ddof=1), precision=4)} N, median predicted std "
                     f"{np.array2string(np.median(std, axis=0), precision=4)} N, std of error/predicted std "
                     f"{np.array2string(np.std(err / std, axis=0, ddof=1), precision=3)} (1 = as predicted)")
    return "\n".join(lines)


def plot(study: StudyResult, path) -> None:
    """True against estimated force components, as in the seed's Fig. 3."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = study.ok()
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.8))
    for a, name in enumerate("xyz"):
        t = [s.true_force[a] for s in ok]
        e = [s.estimated_force[a] for s in ok]
        ax = axes[a]
        ax.plot([-5.5, 5.5], [-5.5, 5.5], color="0.7", lw=1)
        ax.scatter(t, e, s=14, color="tab:blue")
        ax.set_xlabel(f"true F_{name} (N)")
        ax.set_ylabel(f"estimated F_{name} (N)")
        ax.set_aspect("equal")
    fig.suptitle(f"Estimation of {len(ok)}/{len(study.samples)} random tip forces from the base loads")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
