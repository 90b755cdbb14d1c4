"""The guide's torsion (ctr_fmu.statics.guide, docs/model.md §6.6): the exact minimiser at the
blocks' twists, checked against the solver's own equilibria, the energy and the exterior."""

import numpy as np
import pytest

import ctr_fmu
from ctr_fmu._kernels.bases import evaluate as evaluate_basis
from ctr_fmu._kernels.layout import FP_C, FP_S, block_table, model_arrays, section_ends
from ctr_fmu.statics.guide import relax_guide_torsion
from ctr_fmu.statics.solve import static_model

READING_STD = np.array([0.01] * 4 + [1e-4] * 4)


def _guide_blocks(robot):
    n = robot.n_tubes
    return [(b, s, t) for b, (_, s, t, _) in enumerate(block_table(n)) if s < n]


def _twist(robot, D, q, b, s, t):
    """Theta_b = int over the section of the block's field in ``q`` (its antiderivative at the ends)."""
    a = model_arrays(robot)
    n = robot.n_tubes
    start, end = (c[0] + c[1:] @ D for c in section_ends(n, s, [tb.length for tb in robot.tubes]))
    anti = evaluate_basis(robot.discretisation.basis, np.array([start, end]) + D[t], a.fp[FP_C + b], a.fp[FP_S + b],
                          robot.discretisation.basis_order[s])[3]
    return (anti[1] - anti[0]) @ q[a.block_slices[b]]


@pytest.mark.parametrize("basis", ["monomial", "legendre"])
@pytest.mark.parametrize("order", [1, 3, 6])
def test_a_converged_equilibrium_already_holds_the_minimiser_in_the_guide(robot, basis, order):
    """Where the basis is well conditioned the solver finds the guide's minimiser itself: the
    closed form changes nothing (uniform torsion up to order 3, the least-norm field above)."""
    r = robot.with_discretisation(basis_order=order, basis=basis)
    eq = ctr_fmu.forward(r, [0.04, 0.08, 0.3, -0.5], [0.2, 0.3, -0.2])
    relaxed = relax_guide_torsion(r, eq.q)
    assert eq.converged
    assert np.abs(relaxed - eq.q).max() < 1e-9 * (1.0 + np.abs(eq.q).max())


def test_the_exterior_sees_the_guide_only_through_its_twists(robot):
    """A change of the guide blocks that keeps every twist leaves the tip where it is and raises
    the energy; the relaxation undoes it (order 6, where the minimiser is not the constant)."""
    r = robot.with_discretisation(basis_order=6)
    force = np.array([0.2, 0.3, -0.2])
    eq = ctr_fmu.forward(r, [0.04, 0.08, 0.3, -0.5], force)
    model = static_model(r, "local", "energy", None)
    a = model_arrays(r)
    q = eq.q.copy()
    D = eq.q_b[:2]
    rng = np.random.default_rng(3)
    for b, s, t in _guide_blocks(r):
        sl = a.block_slices[b]
        unit = np.zeros(a.nq)
        unit[sl] = rng.normal(size=sl.stop - sl.start)
        e0 = np.zeros(a.nq)
        e0[sl.start] = 1.0  # phi_0 = 1: its twist is the section's length
        q += 0.5 * (unit - _twist(r, D, unit, b, s, t) / _twist(r, D, e0, b, s, t) * e0)
    for b, s, t in _guide_blocks(r):
        assert np.isclose(_twist(r, D, q, b, s, t), _twist(r, D, eq.q, b, s, t), rtol=1e-12, atol=1e-15)
    moved, at_rest = model.evaluate(q, force), model.evaluate(eq.q, force)
    assert np.abs(moved.g_tip[:3, 3] - at_rest.g_tip[:3, 3]).max() < 1e-12
    assert moved.energy > at_rest.energy
    relaxed = relax_guide_torsion(r, q)
    assert np.abs(relaxed - eq.q).max() < 1e-9 * (1.0 + np.abs(eq.q).max())


def _drifting_robot():
    """Drawn by tests/test_properties.py (CI of session 7): four tubes, basis order 6 in every
    section; at this insertion the guide section of tube 2 is 10 mm long against a basis scaled for
    37 mm (Gram condition 5e16)."""
    pc, T = ctr_fmu.Precurvature, ctr_fmu.Tube
    E, G, rho = 57131202646.12649, 21973539479.27942, 6450.0
    tubes = (
        T("tube1", 0.17657311101886355, 0.0017703298328992118, 0.0019025257458684798, E, G, rho,
          pc((2.399556442299967, 0.0), 0.0, -2.430283301656652)),
        T("tube2", 0.2692585610272574, 0.0015789911004725386, 0.0017231279025498561, E, G, rho,
          pc((3.2783359828460084, -13.111862652582726), 0.0, 2.4086686882207387e-119)),
        T("tube3", 0.3692585610272574, 0.00139569163097995, 0.0015230357945598962, E, G, rho,
          pc((7.778176685292069, 23.052822519492388), 0.0, 2.8223838269478394)),
        T("tube4", 0.41338724470351207, 0.0004171499138577646, 0.0013028137131964634, E, G, rho,
          pc((6.956442260096726e-243, -15.311351069583647), 0.12401617341105362, 4.4058368379285905e-204)))
    return ctr_fmu.Robot(tubes=tubes, discretisation=ctr_fmu.Discretisation(basis_order=(6,) * 8))


def test_cold_solves_a_micronewton_apart_read_the_same_base_loads():
    """The CI failure of session 7: the cold forward solve at an estimate 1.3e-6 N from the true
    force read base loads 4.0 reading_std away from the true ones (the guide's torsion had drifted
    by 100 % along its ill-conditioned coordinates). Settled in the guide, they agree."""
    robot = _drifting_robot()
    q_b = [0.07024834232303116, 0.08024834232303116, 0.10852984460077177, 0.1247386560051751, 0.0,
           1.7179106226543013, 0.0, 0.4010429293839257]
    true = ctr_fmu.forward(robot, q_b, [-0.42392424940046325, -0.9881016824949991, -0.7459260207810683])
    near = ctr_fmu.forward(robot, q_b, [-0.42392373458010335, -0.988100422696045, -0.745926089356655])
    assert true.converged and near.converged
    assert np.linalg.norm((near.tau_b - true.tau_b) / READING_STD) < 0.01
