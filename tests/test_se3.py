"""The Lie-group toolbox (docs/model.md §1) against finite differences and identities."""

import numpy as np
import pytest

from ctr_fmu._kernels.se3 import Ad, ad, expmap, expmap_into, hat, inverse, tangent

RNG = np.random.default_rng(1)


def vee(M):
    return np.array([M[2, 1], M[0, 2], M[1, 0], M[0, 3], M[1, 3], M[2, 3]])


@pytest.mark.parametrize("scale", [1e-4, 0.05, 0.29, 0.31, 1.0, 2.5])
def test_tangent_is_the_derivative_of_exp(scale):
    """d/de exp(om + e dom) = hat(T(om) dom) exp(om), across the series/closed-form switch."""
    om = RNG.normal(size=6) * scale
    dom = RNG.normal(size=6)
    h = 1e-6
    d = (expmap(om + h * dom) - expmap(om - h * dom)) / (2 * h)
    lhs = vee(d @ inverse(expmap(om)))
    assert np.allclose(lhs, tangent(om) @ dom, atol=1e-8)


@pytest.mark.parametrize("scale", [1e-5, 0.2, 0.35, 3.0])
def test_exp_closed_form_matches_matrix_series(scale):
    om = RNG.normal(size=6) * scale
    H = hat(om)
    series = np.eye(4)
    term = np.eye(4)
    for k in range(1, 40):
        term = term @ H / k
        series = series + term
    assert np.allclose(expmap(om), series, atol=1e-13)
    R, p = np.zeros((3, 3)), np.zeros(3)
    expmap_into(om, R, p)
    assert np.allclose(R, series[:3, :3], atol=1e-13) and np.allclose(p, series[:3, 3], atol=1e-13)


def test_adjoint_identities():
    om = RNG.normal(size=6)
    g = expmap(om)
    xi = RNG.normal(size=6)
    # Ad_g xi = vee(g hat(xi) g^-1); ad_a b = vee([hat a, hat b]); coAdjoint is (Ad^-1)^T
    assert np.allclose(Ad(g) @ xi, vee(g @ hat(xi) @ inverse(g)))
    b = RNG.normal(size=6)
    assert np.allclose(ad(om) @ b, vee(hat(om) @ hat(b) - hat(b) @ hat(om)))
    assert np.allclose(np.linalg.inv(Ad(g)), Ad(inverse(g)))
    # T(om) = Ad_{exp(om)} T(-om)
    assert np.allclose(tangent(om), Ad(g) @ tangent(-om))


@pytest.mark.parametrize("scale", [1e-4, 0.05, 0.8, 2.5])
def test_tangent_transpose_derivative_is_the_derivative_of_T_transpose_mu(scale):
    """The Jacobian kernel's ``d(T(om)^T mu)/d om`` (its block recursion, docs/model.md §4.3)
    against central differences of ``T(om)^T mu`` from the closed-form tangent, small to large
    increments; its (v, v) block is zero."""
    from ctr_fmu._kernels.tangent import V_ROWS, _tangent_transpose_derivative

    rng = np.random.default_rng(int(scale * 1e4))
    for _ in range(5):
        om = rng.normal(size=6) * scale
        mu = rng.normal(size=6)
        Dm, v = np.zeros((6, 6)), np.zeros((V_ROWS, 6))
        _tangent_transpose_derivative(om, mu, Dm, v)
        h = 1e-6 * max(scale, 1e-2)
        fd = np.column_stack([(tangent(om + h * e).T @ mu - tangent(om - h * e).T @ mu) / (2 * h) for e in np.eye(6)])
        assert np.allclose(Dm, fd, rtol=0, atol=1e-7 * np.abs(fd).max())
        assert np.all(Dm[3:, 3:] == 0.0)
