"""The PDE discretisations against exact solutions, and their measured orders."""

import numpy as np
import pytest
from scipy.special import exprel

from rollobs_app.core.transport import Characteristics, Upwind

pytestmark = pytest.mark.unit

XI = np.linspace(0.0, 1.0, 51)


def k_exp(xi):
    """K1(ξ) = diag(e^{−ξ}, 2 e^{−0.5ξ}) for a 2-component patch."""
    xi = np.asarray(xi)
    d = np.stack([np.exp(-xi), 2 * np.exp(-0.5 * xi)], axis=-1)
    return d[..., :, None] * np.eye(2)


def march(T, z, a, b, steps):
    for _ in range(steps):
        z = T.step(z, a, b, a, b)
    return z


def test_characteristics_exact_for_constant_coefficients():
    """Transport and source exact to round-off; the initial jump stays sharp between
    the last segment that entered and the first that was there at t = 0."""
    lam = np.array([[182.0, 222.0]])
    a, b, z0 = np.array([[-600.0, -1100.0]]), np.array([[5.2, 7.3]]), 0.3
    dt, m, steps = 1e-3, 8, 3
    T = Characteristics(lam, dt, m, K1=k_exp, xi_out=XI)
    z = march(T, T.init(np.full((1, 2), z0)), a, b, steps)
    t = steps * dt
    segment = np.arange(z.shape[-1]) // 2
    entered = segment < steps * m  # these entered at ξ = 0 after t = 0
    for j in range(2):
        tau = np.where(entered, T.points[0, j] / lam[0, j], t)  # time since entry or since 0
        expect = b[0, j] * tau * exprel(a[0, j] * tau) + np.where(entered, 0.0, np.exp(a[0, j] * t) * z0)
        inside = T.points[0, j] <= 1.0
        np.testing.assert_allclose(z[0, j, inside], expect[inside], rtol=1e-12, atol=1e-15)
    # the jump: left and right limits at ξ = λ t differ by the decayed initial value
    k = 2 * steps * m
    np.testing.assert_allclose(z[0, :, k] - z[0, :, k - 1], np.exp(a[0] * t) * z0, rtol=1e-12)


def test_steady_profile_from_rest():
    """docs/model.md §9: z_ss(ξ) = (2vμ/(θσ|v|))(1 − exp(−θσ|v|ξ/(μλ))), reached exactly."""
    theta, sigma, v, mu, vx, L = 1.2, 165.0, 0.7, 1.0, 20.0, 0.11
    lam = vx / L
    a = np.array([[-theta * sigma * abs(v) / mu]])
    b = np.array([[2 * v]])
    T = Characteristics(np.array([[lam]]), 1e-3, 8, K1=lambda xi: np.exp(-xi)[..., None, None], xi_out=XI)
    z = march(T, T.init(np.zeros((1, 1))), a, b, 20)  # 20 ms ≫ L/vx = 5.5 ms
    xi = T.points[0, 0]
    zss = 2 * v * mu / (theta * sigma * abs(v)) * (1 - np.exp(-theta * sigma * abs(v) * xi / (mu * lam)))
    np.testing.assert_allclose(z[0, 0], zss, rtol=1e-13, atol=1e-16)  # at the grid points
    # the 51-point output interpolates linearly between them: second order in the spacing
    out = 2 * v * mu / (theta * sigma * abs(v)) * (1 - np.exp(-theta * sigma * abs(v) * XI / (mu * lam)))
    assert np.abs(T.profile(z)[0, 0] - out).max() < T.delta.max() ** 2 * np.abs(a).max() ** 2 / lam**2 * out.max()


def quad_error(T, z, exact_integral):
    return abs(T.functional(T.W1, z)[0, 0] - exact_integral)


@pytest.mark.parametrize("scheme", ["characteristics", "upwind"])
def test_quadrature_second_order(scheme):
    """∫ K1 z dξ of the steady profile: the trapezoidal rule on each grid, order 2 in the spacing."""
    c = 5.0  # z = 1 − e^{−cξ}, K1 = e^{−ξ}
    exact = (1 - np.exp(-1.0)) - (1 - np.exp(-(1 + c))) / (1 + c)
    errs, widths = [], []
    for n in (10, 20, 40, 80):
        if scheme == "characteristics":
            T = Characteristics(np.array([[1.0]]), 1.0 / n, 1, K1=lambda xi: np.exp(-xi)[..., None, None], xi_out=XI)
            width = T.delta[0, 0]
        else:
            T = Upwind(np.array([[1.0]]), 0.5 / n, 1.0 / n, K1=lambda xi: np.exp(-xi)[..., None, None], xi_out=XI)
            width = T.dxi
        z = 1 - np.exp(-c * T.points)
        errs.append(quad_error(T, z, exact))
        widths.append(width)
    order = np.polyfit(np.log(widths), np.log(errs), 1)[0]
    assert 1.9 < order < 2.1


def test_upwind_first_order_in_space():
    """The paper's upwind scheme converges at order 1 to the steady profile."""
    lam, a, b = 1.0, -3.0, 1.0
    errs, dxis = [], []
    for n in (20, 40, 80, 160):
        dxi = 1.0 / n
        T = Upwind(np.array([[lam]]), 0.5 * dxi / lam, dxi, K1=lambda xi: np.exp(-xi)[..., None, None], xi_out=XI)
        z = T.init(np.zeros((1, 1)))
        A, Bc = np.array([[a]]), np.array([[b]])
        for _ in range(int(round(3.0 / T.dt))):  # three transit times: steady
            z = T.step(z, A, Bc, A, Bc)
        zss = (b / -a) * (1 - np.exp(a * XI / lam))
        errs.append(np.abs(T.profile(z)[0, 0] - zss).max())
        dxis.append(dxi)
    order = np.polyfit(np.log(dxis), np.log(errs), 1)[0]
    assert 0.85 < order < 1.15


def test_regrid_between_grids_is_interpolation():
    """onto() carries a profile to another grid (used for a live v̂x change)."""
    kw = dict(K1=k_exp, xi_out=XI)
    A = Characteristics(np.array([[182.0, 222.0]]), 1e-3, 8, **kw)
    B = Characteristics(np.array([[150.0, 180.0]]), 1e-3, 8, **kw)
    zA = np.sin(3 * A.points)
    zB = B.onto(A)(zA)
    inside = B.points <= 1.0
    np.testing.assert_allclose(zB[inside], np.sin(3 * B.points[inside]), atol=A.delta.max() ** 2 * 9 / 8)
    assert A.onto(A) is None
