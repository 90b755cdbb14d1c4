"""Both references for three tubes (docs/ntubes.md): the Pinocchio rigid-link model converges to the
Cosserat shooting model at second order in the links; the Cosserat base loads are the derivatives of
its total potential over re-solved equilibria; a three-tube robot whose outer tube is retracted to
a 1 um exposed stub is the two-tube robot of its other tubes."""

import numpy as np
import pytest
from conftest import MODELS
from ctr_fmu_reference import cosserat
from ctr_fmu_reference import rigid_link as rl

import ctr_fmu

Q3 = (0.02, 0.04, 0.08, 0.3, -0.2, 0.5)  # exposed sections 100, 60, 60 mm: 22 N links split 10 N : 6 N : 6 N
FORCE = (0.2, -0.3, 0.1)
GRAVITY = (0.0, -9.81, 0.0)


@pytest.fixture(scope="module")
def three():
    return ctr_fmu.load_robot(MODELS / "three-tube.toml")


@pytest.fixture(scope="module")
def reference(three):
    res = cosserat.forward(three, Q3, FORCE, frame="spatial", gravity=GRAVITY)
    assert res.converged
    return res


def _errors(res, ref):
    return np.array([np.linalg.norm(res.tip_position - ref.tip_position), np.abs(res.tau_b[:3] - ref.tau_b[:3]).max(),
                     np.abs(res.tau_b[3:] - ref.tau_b[3:]).max()])


def test_rigid_link_converges_to_cosserat_at_second_order(three, reference):
    links = (22, 44, 88)
    results = [rl.forward(three, Q3, FORCE, frame="spatial", gravity=GRAVITY, links=n) for n in links]
    assert [r._chain.counts for r in results] == [(10, 6, 6), (20, 12, 12), (40, 24, 24)]
    assert all(r.converged for r in results)
    errors = np.array([_errors(r, reference) for r in results])  # rows: links; columns: tip m, tau_D N, tau_a N m
    orders = np.log(errors[:-1] / errors[1:]) / np.log(2.0)
    assert np.all((orders > 1.9) & (orders < 2.1)), orders
    assert np.all(errors[-1] * 88**2 < [0.06, 0.12, 0.01]), errors[-1] * 88**2  # measured 0.03, 0.07, 0.005


def _potential(robot, q_b, force, gravity, guess):
    eq = cosserat.equilibrium(robot, q_b, force, frame="spatial", gravity=gravity, rtol=1e-11, guess=guess)
    assert eq.converged
    return eq.potential()


@pytest.mark.parametrize("k", range(6))
def test_cosserat_base_loads_are_energy_derivatives(three, reference, k):
    """``tau_Dj = -dPi/dD_j`` and ``tau_aj = +dPi/da_j``, second-order central differences of the total
    potential (dead spatial force) over re-solved equilibria, a step and stencil of their own."""
    h = 2e-4 if k < 3 else 2e-3
    guess = reference._equilibrium
    pis = []
    for sign in (1.0, -1.0):
        q = np.array(Q3)
        q[k] += sign * h
        pis.append(_potential(three, q, FORCE, GRAVITY, guess))
    slope = (pis[0] - pis[1]) / (2 * h)
    expected = -slope if k < 3 else slope
    assert reference.tau_b[k] == pytest.approx(expected, abs=2e-5 if k < 3 else 2e-7)


def test_cosserat_common_retraction_is_the_sleeve_force(three):
    """Moving all bases together: ``sum_j tau_Dj = -n(0) . e_x - 1/2 sum_j EI_j |u_b(0+)|^2`` (the sleeve's
    configurational force, module docstring of reference/cosserat.py), without gravity."""
    res = cosserat.forward(three, Q3, FORCE, frame="spatial")
    eq = res._equilibrium
    cfg = eq._cfg
    R0 = eq._pieces[0].sol(0.0)[3:12].reshape(3, 3)
    m0 = eq.unknowns[3:6] * cfg.l
    mb = R0.T @ m0
    num = mb[1:].copy()
    alpha = np.r_[0.0, eq._pieces[0].sol(0.0)[20 + cfg.n - 1:]]  # the tubes' rolls relative to tube 1 at s = 0
    for j, rod in enumerate(cfg.rods):
        k = rod.k(cfg.D[j], rod.curved(cfg.D[j]))
        c, s = np.cos(alpha[j]), np.sin(alpha[j])
        num += rod.EI * np.array([c * k[0] - s * k[1], s * k[0] + c * k[1]])
    ub = num / sum(rod.EI for rod in cfg.rods)
    sleeve = -eq.unknowns[0] - 0.5 * sum(rod.EI for rod in cfg.rods) * float(ub @ ub)
    assert res.tau_b[:3].sum() == pytest.approx(sleeve, abs=1e-6)


def test_outer_tube_retracted_to_a_stub_is_the_two_tube_robot(three):
    """The outer tube exposed over a stub of 10 um, then 1 um: tip and the loads of tubes 2 and 3 tend
    to the two-tube robot's (Table I's pair, models/table1.toml) linearly in the stub, and the stub
    carries no torque; the rigid-link model (one link on the stub) agrees."""
    two = ctr_fmu.load_robot(MODELS / "table1.toml")
    gaps = []
    for stub in (1e-5, 1e-6):
        q3 = (three.tubes[0].length - stub, 0.13, 0.17, 0.4, 0.3, -0.2)
        q2 = (q3[1], q3[2], q3[4], q3[5])
        a = cosserat.forward(three, q3, FORCE, frame="local")
        b = cosserat.forward(two, q2, FORCE, frame="local")
        assert a.converged and b.converged
        gaps.append([np.linalg.norm(a.tip_position - b.tip_position), *np.abs(a.tau_b[[1, 2, 4, 5, 3]]
                                                                               - np.r_[b.tau_b, 0.0])])
    gaps = np.array(gaps)
    assert np.all((gaps[0] / gaps[1] > 9.0) & (gaps[0] / gaps[1] < 11.0)), gaps  # first order in the stub
    assert np.all(gaps[1] < [1e-6, 1e-6, 1e-6, 1e-6, 1e-7, 1e-6]), gaps[1]  # measured 3.6e-7 m, <= 1.7e-7 N, N m
    r = rl.forward(three, q3, FORCE, frame="local", links=40)
    s = rl.forward(two, q2, FORCE, frame="local", links=39)
    assert r.converged and r._chain.counts[0] == 1 and r._chain.counts[1:] == s._chain.counts
    assert np.linalg.norm(r.tip_position - s.tip_position) < 1e-6
    assert np.abs(r.tau_b[[4, 5]] - s.tau_b[2:]).max() < 1e-6


def test_crossval_three_tube_cases_compare_the_references(three):
    from ctr_fmu.validation import crossval

    cases = crossval.THREE_TUBE_CASES[1:3]  # both at Q3: links split in proportion at multiples of 11
    result = crossval.run_three_tube(links=(44, 88), progress=False, cases=cases, robot=three)
    assert result["passed"], [c for c in result["checks"] if not c["passed"]]
    assert len(result["checks"]) == 10 and result["tubes"] == 3
    gvs = [c for c in result["checks"] if c["claim"].startswith(("tip_m: GVS", "tau_D_N: GVS", "tau_a_Nm: GVS"))]
    assert len(gvs) == 3 and all(c["passed"] and c["value"] > 0 for c in gvs)  # issue 13's targets at order 3
    text = crossval.report_three_tube(result)
    assert "GVS(3) - Cosserat" in text and "RL(88) - Cosserat" in text
