"""The GVS kernels for N tubes (docs/ntubes.md §5): on random three- and four-tube robots the energy
variant's K is the gradient of the discrete energy, the projection variant differs from it in the
insertion rows only, the tip Jacobian matches central differences of the tip pose, the tip force and
gravity enter Q_e as J_tip^T W and -dV/dq; and the static equilibrium of the three-tube robot at
basis order 3 matches the Cosserat shooting reference (reference/cosserat.py)."""

from dataclasses import replace

import numpy as np
import pytest
from conftest import MODELS
from ctr_fmu_reference import cosserat

import ctr_fmu
from ctr_fmu._kernels.elastic import elastic_force
from ctr_fmu._kernels.kinematics import simpson_weight
from ctr_fmu._kernels.layout import MAX_TUBES, WORK_WIDTH
from ctr_fmu._kernels.residual import StaticModel
from ctr_fmu._kernels.se3 import inverse
from ctr_fmu.model.grid import minimum_steps
from ctr_fmu.model.robot import Discretisation, Precurvature, Robot, Tube, section_lengths

Q3 = (0.02, 0.04, 0.08, 0.3, -0.2, 0.5)  # the three-tube robot's nominal insertion, base rotations as in test_ntube_references
FORCE = (0.2, -0.3, 0.1)
GRAVITY = (0.0, -9.81, 0.0)
_CS = 1e-30


@pytest.fixture(scope="module")
def three():
    return ctr_fmu.load_robot(MODELS / "three-tube.toml")


def four_tube(three):
    """The three-tube robot inside a fourth, outermost tube (80 mm, radii 1.8 and 2.0 mm, precurvature
    3 1/m in another plane); nominal insertion D = (10, 20, 40, 80) mm."""
    sheath = Tube(name="sheath", length=0.08, inner_radius=1.8e-3, outer_radius=2.0e-3, youngs_modulus=58e9,
                  shear_modulus=21.5e9, density=6450.0,
                  precurvature=Precurvature(coefficients=(3.0,), straight_length=0.0, plane_angle=0.7))
    disc = Discretisation(basis="monomial", basis_order=(3,) * 8, nominal_d=(0.01, 0.02, 0.04, 0.08))
    return replace(three, tubes=(sheath,) + three.tubes, discretisation=disc)


def nested_robot(n):
    """n nested NiTi tubes, outermost first: radii shrinking by 0.3 mm, lengths growing by 40 mm,
    constant precurvatures of 3..8 1/m in different planes; nominal D_j = 10 + 15 (j - 1) mm."""
    tubes = []
    for j in range(n):
        ro = 3.0e-3 - 0.3e-3 * j
        tubes.append(Tube(name=f"tube{j + 1}", length=0.1 + 0.04 * j, inner_radius=0.0 if j == n - 1 else ro - 0.12e-3,
                          outer_radius=ro, youngs_modulus=58e9, shear_modulus=21.5e9, density=6450.0,
                          precurvature=Precurvature(coefficients=(3.0 + j,), straight_length=0.0, plane_angle=0.6 * j)))
    disc = Discretisation(basis="legendre", basis_order=(3,) * (2 * n), nominal_d=tuple(0.01 + 0.015 * j for j in range(n)))
    return Robot(name=f"{n}-tube", tubes=tuple(tubes), discretisation=disc)


def random_robot(base, rng):
    """``base``'s tubes with random precurvature polynomials (straight proximal parts, bending planes),
    random basis orders 1..6 per section, a random basis family and random grids."""
    tubes = []
    for tube in base.tubes:
        n = int(rng.integers(1, 4))
        coef = rng.uniform(-1.0, 1.0, n) * 15.0 / np.array([0.3**i for i in range(n)])
        pc = Precurvature(coefficients=tuple(coef), straight_length=float(rng.uniform(0.0, 0.3 * tube.length)),
                          plane_angle=float(rng.uniform(-np.pi, np.pi)))
        tubes.append(replace(tube, precurvature=pc))
    robot = replace(base, tubes=tuple(tubes))
    n = 2 * robot.n_tubes
    orders = tuple(int(o) for o in rng.integers(1, 7, n))
    steps = tuple(int(s) for s in rng.integers(1, 12, n))
    return robot.with_discretisation(basis_order=orders, basis=str(rng.choice(["monomial", "legendre"])),
                                     steps=tuple(max(s, minimum_steps(k)) for s, k in zip(steps, orders)))


def random_q(robot, nq, rng):
    """A random feasible base near the nominal insertion (each guide section scaled by 0.6..1.4, so the
    blocks' scaled abscissae stay near [-1, 1]) and random shape coordinates."""
    n = robot.n_tubes
    d = np.asarray(robot.nominal_d)
    q = np.zeros(nq)
    while True:
        q[:n] = np.cumsum(np.diff(d, prepend=0.0) * rng.uniform(0.6, 1.4, n))
        if np.all(section_lengths(robot, q[:2 * n]) > 0.0):
            break
    q[n:2 * n] = rng.uniform(-np.pi, np.pi, n)
    q[2 * n:] = rng.normal(size=nq - 2 * n) * 2.0
    return q


def _energy_and_K(model, q, energy_variant):
    dt = q.dtype
    K = np.zeros(model.nq, dtype=dt)
    E = elastic_force(q, model.arrays.ip, model.arrays.fp, energy_variant, K, np.zeros((4, WORK_WIDTH), dtype=dt),
                      np.zeros((4, WORK_WIDTH), dtype=dt), np.zeros(model.nq, dtype=dt), np.zeros(MAX_TUBES, dtype=dt),
                      np.zeros(MAX_TUBES, dtype=dt))
    return E, K


def _energy_gradient(model, q):
    """dE/dq by complex steps of the discrete energy."""
    g = np.zeros(model.nq)
    for j in range(model.nq):
        qc = q.astype(complex)
        qc[j] += 1j * _CS
        g[j] = _energy_and_K(model, qc, True)[0].imag / _CS
    return g


@pytest.fixture(scope="module", params=[3, 4])
def case(request, three):
    base = three if request.param == 3 else four_tube(three)
    rng = np.random.default_rng(20 + request.param)
    robot = random_robot(base, rng)
    model = StaticModel(robot, "local", "energy", gravity=rng.normal(size=3) * 9.81)
    return model, random_q(robot, model.nq, rng)


def test_energy_variant_is_the_gradient_of_the_discrete_energy(case):
    model, q = case
    _, K = _energy_and_K(model, q, True)
    dE = _energy_gradient(model, q)
    assert np.abs(K - dE).max() < 1e-10 * np.abs(dE).max()


def test_projection_variant_differs_only_in_the_insertion_rows(case):
    model, q = case
    n = model.robot.n_tubes
    _, KA = _energy_and_K(model, q, False)
    _, KB = _energy_and_K(model, q, True)
    assert np.abs(KA[n:] - KB[n:]).max() < 1e-12 * np.abs(KB).max()
    assert np.abs(KA[:n] - KB[:n]).min() > 1e-6 * np.abs(KB).max()
    assert abs(KB[n:2 * n].sum()) < 1e-12 * np.abs(KB).max()  # a common rotation of the bases is rigid


def _vee(M):
    return np.array([M[2, 1], M[0, 2], M[1, 0], M[0, 3], M[1, 3], M[2, 3]])


def test_tip_jacobian_matches_central_differences(case):
    model, q = case
    ev = model.evaluate(q, np.zeros(3))
    gi = inverse(ev.g_tip)
    h = 1e-6
    fd = np.zeros((6, model.nq))
    for j in range(model.nq):
        dq = np.zeros(model.nq)
        dq[j] = h
        gp = model.evaluate(q + dq, np.zeros(3)).g_tip
        gm = model.evaluate(q - dq, np.zeros(3)).g_tip
        fd[:, j] = _vee(gi @ (gp - gm) / (2 * h))
    assert np.abs(ev.J_tip - fd).max() < 1e-6 * np.abs(fd).max()


def test_tip_force_enters_as_the_transposed_tip_jacobian(case):
    model, q = case
    F = np.array([0.3, -0.5, 0.2])
    for frame in ("local", "spatial"):
        m = StaticModel(model.robot, frame, "energy")
        ev = m.evaluate(q, F)
        Qe = m.residual(q, np.zeros(3)) - ev.R
        f_body = F if frame == "local" else ev.g_tip[:3, :3].T @ F
        assert np.abs(Qe - ev.J_tip[3:].T @ f_body).max() < 1e-10 * np.abs(Qe).max()  # R(q, 0) - R(q, F) cancels K


def _gravity_potential(model, q):
    """The discrete potential of gravity (docs/model.md §5.4) from the node frames: the straight parts
    in the guide, then Simpson weights over each exterior grid with the mass of the section's tubes."""
    robot = model.robot
    n = robot.n_tubes
    ag = model.gravity
    mu = [t.mass_per_length for t in robot.tubes]
    frames = model.evaluate(q, np.zeros(3)).frames
    V = 0.5 * ag[0] * sum(mu[j] * q[j] ** 2 for j in range(n))
    lengths = section_lengths(robot, q[:2 * n])
    f0 = 0
    for p in range(n):
        N = robot.discretisation.steps[n + p]
        h = lengths[n + p] / N
        for k in range(N + 1):
            V -= simpson_weight(k, N) * h * sum(mu[p:]) * ag @ frames[f0 + k][:3, 3]
        f0 += N + 1
    return V


def test_gravity_force_is_the_gradient_of_the_discrete_potential(case):
    model, q = case
    no_g = StaticModel(model.robot, "local", "energy")
    Qg = no_g.residual(q, np.zeros(3)) - model.residual(q, np.zeros(3))
    h = 1e-6
    dV = np.array([(_gravity_potential(model, q + h * e) - _gravity_potential(model, q - h * e)) / (2 * h)
                   for e in np.eye(model.nq)])
    assert np.abs(Qg + dV).max() < 1e-7 * np.abs(dV).max()


def test_complex_step_jacobian_matches_central_differences(case):
    model, q = case
    F = np.array([0.1, 0.2, -0.3])
    jac = model.jacobian(q, F, method="complex_step")
    h = 1e-6
    for j in (0, model.robot.n_tubes, model.nq - 1):
        dq = np.zeros(model.nq)
        dq[j] = h
        fd = (model.residual(q + dq, F) - model.residual(q - dq, F)) / (2 * h)
        assert np.abs(jac[:, j] - fd).max() < 1e-6 * np.abs(jac).max()


def _solve_shape(model, q_b, force, tol=1e-12, max_iter=60):
    """Newton with backtracking on the shape rows (the test's own small solver), from zero strain."""
    n_act = 2 * model.robot.n_tubes
    q = np.concatenate([q_b, np.zeros(model.nq - n_act)])
    R = model.residual(q, force)[n_act:]
    for _ in range(max_iter):
        if np.abs(R).max() < tol:
            return q
        A = model.jacobian(q, force, cols=model.shape_cols)[n_act:]
        dq = np.linalg.solve(A, -R)
        t = 1.0
        while True:
            trial = q.copy()
            trial[n_act:] += t * dq
            Rt = model.residual(trial, force)[n_act:]
            if np.linalg.norm(Rt) < (1.0 - 1e-4 * t) * np.linalg.norm(R) or t < 1e-3:
                break
            t *= 0.5
        q, R = trial, Rt
    raise AssertionError(f"no convergence: |R_s| = {np.abs(R).max():.3g}")


CASES = [(Q3, FORCE, "spatial", GRAVITY),
         ((0.02, 0.04, 0.08, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "local", None),  # unloaded, aligned: exact
         ((0.03, 0.05, 0.10, 0.6, -0.9, 0.2), (0.5, -0.5, 0.5), "local", None),  # a follower load
         ((0.015, 0.05, 0.07, -0.4, 0.3, 1.0), (-0.3, 0.4, 0.2), "spatial", (0.0, 0.0, -9.81))]


@pytest.mark.parametrize("k", range(len(CASES)))
def test_three_tube_equilibrium_matches_cosserat(three, k):
    """Issue 13's targets at basis order 3 on the default grid: tip 1e-7 m, tau_D 1e-5 N, tau_a 1e-6 N m
    (measured: at most 8e-10 m, 7e-8 N, 1.2e-9 N m)."""
    q_b, force, frame, gravity = CASES[k]
    ref = cosserat.forward(three, q_b, force, frame=frame, gravity=gravity)
    assert ref.converged
    model = StaticModel(three.with_discretisation(basis_order=3), frame, "energy", gravity=gravity)
    q = _solve_shape(model, np.array(q_b), np.array(force))
    R = model.residual(q, np.array(force))
    tau = np.concatenate([-R[:3], R[3:6]])
    tip = model.evaluate(q, np.array(force)).g_tip[:3, 3]
    errors = (np.linalg.norm(tip - ref.tip_position), np.abs(tau[:3] - ref.tau_b[:3]).max(),
              np.abs(tau[3:] - ref.tau_b[3:]).max())
    assert errors[0] < 1e-7 and errors[1] < 1e-5 and errors[2] < 1e-6, errors


def test_both_variants_give_the_same_shape_and_base_torques(three):
    """K_s and K_a coincide in the two variants (docs/model.md §5.2): the same equilibrium shape and
    tau_a; only the insertion forces differ."""
    q_b, force, frame, gravity = CASES[2]
    out = []
    for variant in ("energy", "projection"):
        model = StaticModel(three.with_discretisation(basis_order=2), frame, variant, gravity=gravity)
        q = _solve_shape(model, np.array(q_b), np.array(force))
        out.append((q, model.residual(q, np.array(force))))
    (qe, Re), (qp, Rp) = out
    assert np.abs(qe - qp).max() < 1e-9 * np.abs(qe).max()
    assert np.abs(Re[3:6] - Rp[3:6]).max() < 1e-10
    assert np.abs(Re[:3] - Rp[:3]).max() > 1e-4
