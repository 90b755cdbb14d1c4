"""Where the analytic Jacobian's time goes, in units of one residual (docs/benchmarks.md, session 9).

    OMP_NUM_THREADS=1 python benchmarks/jacobian_parts.py [order ...]

Table 1 at the bench's state (``validation.bench.kernel_figures``: Table II's ``q_b`` under 0.5 N per
axis, local frame, energy variant) and basis orders 1 and 3 by default. ``residual_jacobian``
(:mod:`ctr_fmu._kernels.tangent`) is four kinds of work, and each is a compiled function of its own
that this script calls alone: the elastic Jacobian ``elastic_jacobian`` section by section, the
forward kinematics it refreshes, the frame sweep of each exterior section and its wrench sweep
(the sweeps with their inputs left by one full call, the backward sweep without gravity as in the
bench). Each figure is the median over rounds of (median time of the part) / (median time of one
residual), the two measured alternately in the same rounds, so that the machine's speed swings
cancel in the ratio. Each part is a call from Python (its dispatch, a few microseconds, is in its
figure), and the angle terms and interface steps are left out, so the parts sum to a little more than
the whole.
"""

import sys

import numpy as np

from ctr_fmu._kernels import tangent
from ctr_fmu._kernels.elastic_tangent import _section_tangent
from ctr_fmu._kernels.kinematics import forward_kinematics
from ctr_fmu._kernels.layout import IP_N, IP_NT
from ctr_fmu.model.description import load_robot
from ctr_fmu.statics.forward import forward
from ctr_fmu.statics.solve import static_model
from ctr_fmu.validation.bench import ROBOT, alternated_times
from ctr_fmu.validation.published import TABLE2_Q_B

F = np.array([0.5, 0.5, 0.5])


def in_residuals(part, residual, calls: int = 300, rounds: int = 15) -> float:
    """Median over ``rounds`` of median(part) / median(residual), the two called alternately."""
    return alternated_times(part, residual, calls, rounds)[2]


def parts(order: int) -> dict:
    """The figures of one basis order (module docstring), in residuals."""
    robot = load_robot(ROBOT).with_discretisation(basis_order=order)
    model = static_model(robot, "local", "energy", None)
    q = forward(robot, TABLE2_Q_B, F).q
    a = model.arrays
    ws = model._jac_ws
    Jn, steps, rows, G, work, v, Hl, dKl, gstq, sc, phis, lams, wacc, SG, drec = ws
    n = int(a.ip[IP_NT])

    def residual():
        model.residual(q, F)

    def whole():
        tangent.residual_jacobian(q, F, model.spatial, model.gravity, model.variant_energy, a.ip, a.fp,
                                  model._frames, model._traj, model._jac, *ws)

    whole()  # leaves the frames, the record and the sweeps' inputs at q
    out = {"basis_order": order, "jacobian": in_residuals(whole, residual)}
    dA = rows[tangent.RW_DA:tangent.RW_DA + tangent.MAX_TUBES]
    for s in range(2 * n):
        out[f"elastic section {s}"] = in_residuals(
            lambda s=s: _section_tangent(q, a.ip, a.fp, s, model.variant_energy, model._jac, work[0], work[1], dA, G,
                                         dKl, gstq, sc[0], sc[1]), residual)
    out["forward kinematics"] = in_residuals(lambda: forward_kinematics(q, a.ip, a.fp, model._frames, model._traj,
                                                                        work[0], drec), residual)
    Ls, dLs, dr = v[4], rows[tangent.RW_LS:tangent.RW_LS + 6], rows[tangent.RW_DR:tangent.RW_DR + 3]
    f0 = s0 = 0
    for p in range(n):
        N = int(a.ip[IP_N + n + p])
        out[f"frame sweep section {n + p}"] = in_residuals(
            lambda p=p, f0=f0: tangent._section_frame_tangents(q, a.ip, a.fp, n + p, model._traj, f0 - p, Jn, f0,
                                                               steps, v, Hl, phis, lams), residual)
        out[f"wrench sweep section {n + p}"] = in_residuals(
            lambda p=p, f0=f0, s0=s0: tangent._section_wrench_tangents(
                q, a.ip, a.fp, n + p, model._traj, drec, s0, model._frames, f0, Jn, steps, Ls, dLs,
                dr, model._jac, 0.0, model.gravity, v, Hl, phis, lams, wacc, SG), residual)
        f0 += N + 1
        s0 += N
    return out


def main(orders) -> None:
    for order in orders:
        figures = parts(order)
        print(f"basis order {order}: analytic Jacobian {figures.pop('jacobian'):.2f} residuals")
        figures.pop("basis_order")
        for name, value in figures.items():
            print(f"    {name:<24} {value:5.2f}")
        print(f"    {'sum of the parts':<24} {sum(figures.values()):5.2f}")


if __name__ == "__main__":
    main([int(k) for k in sys.argv[1:]] or [1, 3])
