"""Physics tests of the derived TSR reduced model (docs/model/tsr.md, 4).

Each check is against a closed form or an independent computation (finite differences,
Cartesian kinematics, the CW equations, conservation laws); tolerances are stated per test.
"""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tsrsim.systems.tsr import reduced_model as rm

W0 = rm.W_ORBIT
J90 = np.array([[0.0, -1.0], [1.0, 0.0]])


def rot(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def random_params(rng, *, rho=None, w=None, gg=True) -> rm.TSRParams:
    """A physically valid random gripper: principal inertias obey the triangle inequality."""
    I_z = rng.uniform(0.05, 2.0)
    I_x = I_y = None
    if gg:
        I_x = rng.uniform(0.1, 0.9) * I_z
        I_y = I_z - I_x + rng.uniform(0.0, 1.0) * min(I_x, I_z - I_x)
    return rm.TSRParams(
        m=rng.uniform(5.0, 50.0), I_z=I_z, d_b=tuple(rng.uniform(-0.5, 0.5, 2)),
        w=rng.uniform(0.0005, 0.05) if w is None else w,
        rho=rng.uniform(0.0, 0.05) if rho is None else rho, I_x=I_x, I_y=I_y)


def random_state(rng, l_range=(0.5, 300.0)):
    xi = np.array([rng.uniform(*l_range), rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi)])
    xid = np.array([rng.normal(0.0, 0.5), rng.normal(0.0, 0.02), rng.normal(0.0, 0.3)])
    return xi, xid


def cases(seed, n=25, **kw):
    rng = np.random.default_rng(seed)
    return [(random_params(rng, **kw), *random_state(rng)) for _ in range(n)]


# ---------------------------------------------------------------------------------------------
# Symbolic checks of the derivation (sympy at test time only).

@pytest.fixture(scope="module")
def derivation():
    pytest.importorskip("sympy")
    path = Path(__file__).resolve().parents[1] / "tools" / "derive_reduced_model.py"
    spec = importlib.util.spec_from_file_location("derive_reduced_model", path)
    derive = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = derive  # its dataclasses look their module up
    spec.loader.exec_module(derive)
    return derive, derive.derive()


@pytest.mark.xdist_group("reduced-model-derivation")  # (the derivation: once, on one worker)
def test_hill_lagrangian_reproduces_cw_equations_exactly(derivation):
    """Euler-Lagrange of m (1/2 |r' + w ez x r|^2 + w^2/2 (2x^2 - y^2 - z^2)) == m * CW, exactly."""
    derive, _ = derivation
    assert all(e == 0 for e in derive.point_mass_cw_residual())


@pytest.mark.xdist_group("reduced-model-derivation")  # (the derivation: once, on one worker)
def test_lagrange_minus_dalembert_is_the_reel_flux(derivation):
    """Independent Newton-Euler (d'Alembert with CW accelerations of every element) agrees with
    Lagrange up to the reel flux (rho l'^2/2, 0, 0), exactly (symbolic)."""
    derive, der = derivation
    assert derive._is_zero(derive.dalembert_residual(der) - der.F_reel)
    derive.check_compact_form(der)  # the documented closed form is the derived model


@pytest.mark.xdist_group("reduced-model-derivation")  # (the derivation: once, on one worker)
def test_generated_code_is_current(derivation):
    """The generated module is what the derivation prints now (regenerate if this fails)."""
    derive, der = derivation
    assert derive.GENERATED_PATH.read_text() == derive.generate_code(der)


# ---------------------------------------------------------------------------------------------
# Structure.

@pytest.mark.parametrize("p, xi, xid", cases(1))
def test_mass_matrix_symmetric_positive_definite(p, xi, xid):
    """M_s == M_s^T exactly; eigenvalues > 0; and M_s = J^T diag(m, m, I_z) J + tether part
    (independent formula from the centroid Jacobian), to 1e-12 relative."""
    M = rm.mass_matrix(xi, p)
    assert np.array_equal(M, M.T)
    assert np.linalg.eigvalsh(M).min() > 0.0
    J = rm.centroid_jacobian(xi, p)
    l = xi[0]
    tether = np.diag([p.rho * l, p.rho * l**3 / 3.0, 0.0])
    expected = J.T @ np.diag([p.m, p.m, p.I_z]) @ J + tether
    np.testing.assert_allclose(M, expected, rtol=0, atol=1e-12 * np.abs(expected).max())


@pytest.mark.parametrize("p, xi, xid", cases(2))
def test_mdot_minus_2n_skew_symmetric(p, xi, xid):
    """Mdot - 2N skew, Mdot = dM/dxi . xid by central differences along xid.

    FD step h = 1e-4 s: truncation h^2 |M'''| / 6 and round-off eps |M| / h both stay below
    1e-8 of the scale |Mdot| + 2|N| (M is a trigonometric polynomial of low degree)."""
    h = 1e-4
    Mdot = (rm.mass_matrix(xi + h * xid, p) - rm.mass_matrix(xi - h * xid, p)) / (2 * h)
    N = rm.coriolis_matrix(xi, xid, p)
    S = Mdot - 2 * N
    scale = np.abs(Mdot).max() + 2 * np.abs(N).max()
    assert np.abs(S + S.T).max() <= 1e-8 * scale
    # the gyroscopic part W = N(xid=0) is skew on its own
    W = rm.coriolis_matrix(xi, np.zeros(3), p)
    assert np.abs(W + W.T).max() <= 1e-15 * max(np.abs(W).max(), 1e-300)


@pytest.mark.parametrize("p, xi, xid", cases(10, n=10))
def test_frame_rotation_is_a_rigid_rotation_rate(p, xi, xid):
    """The Hill frame turns the whole system about O along e = (0, 1, 1), so
    N(xi, xid) = C(xi, xid + 2 w e) with C the Christoffel matrix (N at w = 0), 1e-13 relative."""
    p0 = rm.TSRParams(m=p.m, I_z=p.I_z, d_b=p.d_b, w=0.0, rho=p.rho, I_x=p.I_x, I_y=p.I_y)
    N = rm.coriolis_matrix(xi, xid, p)
    C_shifted = rm.coriolis_matrix(xi, xid + 2 * p.w * np.array([0.0, 1.0, 1.0]), p0)
    np.testing.assert_allclose(N, C_shifted, rtol=0, atol=1e-13 * np.abs(N).max())


@pytest.mark.parametrize("p, xi, xid", cases(3))
def test_gravity_is_gradient_of_effective_potential(p, xi, xid):
    """G_s = dU/dxi with U = jacobi_integral at xid = 0; central differences, h = 1e-5 rad or
    1e-5 l, tolerance 1e-7 of |G| + |U|/l (truncation ~h^2, round-off ~eps |U| / h)."""
    zero = np.zeros(3)
    steps = np.array([1e-5 * xi[0], 1e-5, 1e-5])
    def U(x):
        return rm.jacobi_integral(x, zero, p)
    grad = np.array([(U(xi + s * e) - U(xi - s * e)) / (2 * s) for s, e in zip(steps, np.eye(3))])
    G = rm.gravity_vector(xi, p)
    U = abs(rm.jacobi_integral(xi, zero, p))
    np.testing.assert_allclose(grad, G, rtol=0, atol=1e-7 * (np.abs(G).max() + U / min(xi[0], 1.0)))


@pytest.mark.parametrize("p, xi, xid", cases(4))
def test_seed_form_is_the_same_equation(p, xi, xid):
    """M xi'' + N xi' + G = (tau_l, tau_alpha / l, tau_psi) with xi'' from forward_dynamics
    (1e-12 relative); with rho = 0 the chapter's form is diag(1, 1/l, 1) (M_s, N, G_s) to round-off
    (1e-14: model_terms and the single-matrix functions share subexpressions differently)."""
    rng = np.random.default_rng(int(1e6 * xi[0]))
    tau = rng.normal(0.0, [1.0, 10.0, 0.1])
    xidd = rm.forward_dynamics(xi, xid, tau, p)
    M, N, G = rm.seed_form(xi, xid, p)
    Q = tau * np.array([1.0, 1.0 / xi[0], 1.0])
    lhs = M @ xidd + N @ xid + G
    scale = np.abs(M @ xidd).max() + np.abs(N @ xid).max() + np.abs(G).max() + np.abs(Q).max()
    np.testing.assert_allclose(lhs, Q, rtol=0, atol=1e-12 * scale)
    p0 = rm.TSRParams(m=p.m, I_z=p.I_z, d_b=p.d_b, w=p.w, rho=0.0)
    M, N, G = rm.seed_form(xi, xid, p0)
    S = np.diag([1.0, 1.0 / xi[0], 1.0])
    np.testing.assert_allclose(M, S @ rm.mass_matrix(xi, p0), rtol=1e-14, atol=0)
    np.testing.assert_allclose(N, S @ rm.coriolis_matrix(xi, xid, p0), rtol=1e-14,
                               atol=1e-14 * np.abs(N).max())
    np.testing.assert_allclose(G, S @ rm.gravity_vector(xi, p0), rtol=1e-14, atol=1e-14 * np.abs(G).max())


@pytest.mark.parametrize("p, xi, xid", cases(5, n=10))
def test_forward_dynamics_solves_the_symmetric_form(p, xi, xid):
    """forward_dynamics == solve(M_s, tau + F_reel - N xid - G_s), 1e-12 relative."""
    tau = np.array([2.0, -30.0, 0.05])
    expected = np.linalg.solve(rm.mass_matrix(xi, p),
                               tau + rm.reel_flux_force(xid, p) - rm.coriolis_matrix(xi, xid, p) @ xid
                               - rm.gravity_vector(xi, p))
    np.testing.assert_allclose(rm.forward_dynamics(xi, xid, tau, p), expected, rtol=1e-12,
                               atol=1e-12 * np.abs(expected).max())


# ---------------------------------------------------------------------------------------------
# Physics against closed forms.

def centroid_acceleration(xi, xid, xidd, p):
    """r_b'' by Cartesian kinematics of r_b = l e_r(alpha) + R(psi) d_b (independent of the model)."""
    l, a, s = xi
    ld, ad, sd = xid
    ldd, add, sdd = xidd
    e_r, e_a = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    d = rot(s) @ np.array(p.d_b)
    return (ldd - l * ad**2) * e_r + (l * add + 2 * ld * ad) * e_a + sdd * (J90 @ d) - sd**2 * d


@pytest.mark.parametrize("p, xi, xid", cases(6, rho=0.0))
def test_free_gripper_centroid_follows_cw(p, xi, xid):
    """No tension, no thrust, massless tether: the centroid is a free body, so r_b'' must be the CW
    acceleration (2w yd + 3w^2 x, -2w xd) and psi'' = tau_gg / I_z, whatever d_b. Tolerance 1e-12
    of the largest kinematic term (l alpha'^2, l alpha'', ...) in the comparison (for psi'': of
    that term's moment m |d_b| / I_z)."""
    xidd = rm.forward_dynamics(xi, xid, np.zeros(3), p)
    r_b, psi = rm.centroid_pose(xi, p)
    v_b = rm.centroid_jacobian(xi, p)[:2] @ xid
    a_cw = np.array([2 * p.w * v_b[1] + 3 * p.w**2 * r_b[0], -2 * p.w * v_b[0]])
    a = centroid_acceleration(xi, xid, xidd, p)
    l, (ld, ad, sd) = xi[0], xid
    scale = max(abs(xidd[0]), l * ad**2, l * abs(xidd[1]), abs(ld * ad), np.abs(a_cw).max(),
                sd**2 * np.hypot(*p.d_b), abs(xidd[2]) * np.hypot(*p.d_b))
    np.testing.assert_allclose(a, a_cw, rtol=0, atol=1e-12 * scale)
    I_x, I_y = (0.0, 0.0) if p.I_x is None else (p.I_x, p.I_y)
    tau_gg = 3 * p.w**2 * (I_x - I_y) * math.sin(psi) * math.cos(psi)
    # psi'' comes out of the coupled solve: its round-off scale is the moment m |d_b| * scale
    psi_scale = abs(tau_gg / p.I_z) + p.m * np.hypot(*p.d_b) * scale / p.I_z
    assert abs(xidd[2] - tau_gg / p.I_z) <= 1e-12 * psi_scale


def test_point_mass_limit_matches_cw():
    """d_b = 0: (l, alpha) are polar coordinates of a free point mass; the CW acceleration to
    1e-12 relative, and psi decouples (psi'' = 0 with I_x = I_y)."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        p = rm.TSRParams(m=rng.uniform(1, 50), I_z=1e-9, d_b=(0.0, 0.0), w=rng.uniform(1e-3, 0.1))
        xi, xid = random_state(rng)
        xidd = rm.forward_dynamics(xi, xid, np.zeros(3), p)
        r = xi[0] * np.array([math.cos(xi[1]), math.sin(xi[1])])
        v = rm.centroid_jacobian(xi, p)[:2] @ xid
        a_cw = np.array([2 * p.w * v[1] + 3 * p.w**2 * r[0], -2 * p.w * v[0]])
        a = centroid_acceleration(xi, xid, xidd, p)
        scale = max(np.abs(a_cw).max(), xi[0] * xid[1] ** 2, abs(xid[0] * xid[1]))
        np.testing.assert_allclose(a, a_cw, rtol=0, atol=1e-12 * scale)
        assert xidd[2] == 0.0


def _libration_omega2(p, xi, e):
    """omega^2 of the 1-DOF linearisation along direction e in xi (l held by the tether):
    (e^T K e) / (e^T M_s e), K = dG_s/dxi by a Richardson-extrapolated central difference
    (error ~h^4 |G^(5)|, h = 1e-3: < 1e-12 relative for these trigonometric polynomials)."""
    def dG(h):
        return (rm.gravity_vector(xi + h * e, p) - rm.gravity_vector(xi - h * e, p)) / (2 * h)
    h = 1e-3
    Ke = (4 * dG(h / 2) - dG(h)) / 3
    return (e @ Ke) / (e @ rm.mass_matrix(xi, p) @ e)


@pytest.mark.parametrize("rho", [0.0, 0.01, 1.0])
def test_radial_tether_libration_is_sqrt3_w(rho):
    """Point mass (d_b = 0) on a rigid radial tether of fixed length (plus the tether's own mass):
    small in-plane libration at sqrt(3) w, to 1e-9 relative. With l held, xid = 0 at the
    equilibrium and the gyroscopic terms vanish from the 1-DOF alpha equation."""
    for l in (1.0, 198.25, 5000.0):
        p = rm.TSRParams(m=20.0, I_z=0.3, d_b=(0.0, 0.0), rho=rho)
        xi = np.array([l, 0.0, 0.3])
        assert np.abs(rm.gravity_vector(xi, p)[1:]).max() == 0.0  # equilibrium in alpha
        omega = math.sqrt(_libration_omega2(p, xi, np.array([0.0, 1.0, 0.0])))
        assert omega == pytest.approx(math.sqrt(3) * p.w, rel=1e-9)


@pytest.mark.parametrize("I_par, I_perp", [(0.0, 0.3), (0.1, 0.25), (0.3, 0.0), (0.15, 0.15)])
def test_rigidly_locked_gripper_libration(I_par, I_perp):
    """Gripper locked to a radial tether (psi = alpha - pi/2, d_b = (0, d) along the tether):
    a rigid pendulum about O with omega^2 = 3 w^2 (m L^2 + rho l^3/3 + I_perp - I_par) /
    (m L^2 + rho l^3/3 + I_z), L = l + d, I_par/I_perp the gripper inertias about the body axes
    along/across the tether (y_b/x_b). A thin lamina along the tether (I_par = 0, I_perp = I_z)
    librates at exactly sqrt(3) w. Tolerance 1e-9 relative."""
    m, I_z, d, l, rho = 20.0, 0.3, 0.25, 3.0, 0.2
    p = rm.TSRParams(m=m, I_z=I_z, d_b=(0.0, d), rho=rho, I_x=I_perp, I_y=I_par)
    xi = np.array([l, 0.0, -math.pi / 2])
    np.testing.assert_allclose(rm.centroid_pose(xi, p)[0], [l + d, 0.0], atol=1e-15)
    assert np.abs(rm.gravity_vector(xi, p)[1:]).max() < 1e-18
    omega2 = _libration_omega2(p, xi, np.array([0.0, 1.0, 1.0]))
    I_O = m * (l + d) ** 2 + rho * l**3 / 3
    expected = 3 * p.w**2 * (I_O + I_perp - I_par) / (I_O + I_z)
    assert omega2 == pytest.approx(expected, rel=1e-9)
    if I_par == 0.0 and I_perp == I_z:
        assert math.sqrt(omega2) == pytest.approx(math.sqrt(3) * p.w, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# Conservation along integrated trajectories (solve_ivp DOP853, rtol 1e-10).

def _integrate(p, xi0, xid0, t_end, flux_work=False):
    def f(t, y):
        xi, xid = y[:3], y[3:6]
        xidd = rm.forward_dynamics(xi, xid, np.zeros(3), p)
        dy = [*xid, *xidd]
        if flux_work:
            dy.append(xid @ rm.reel_flux_force(xid, p))  # d/dt of the reel-flux work
        return dy
    y0 = [*xi0, *xid0] + ([0.0] if flux_work else [])
    sol = solve_ivp(f, (0.0, t_end), y0, method="DOP853", rtol=1e-10, atol=1e-12, dense_output=False,
                    t_eval=np.linspace(0.0, t_end, 41))
    assert sol.success
    return sol.y.T


def test_energy_conserved_without_orbit():
    """w = 0, tau = 0, massless tether: E = 1/2 xid^T M_s xid is constant, to 1e-8 relative over a
    tumbling, reeling free flight (integrator tolerance 1e-10 per step)."""
    p = rm.TSRParams(m=20.0, I_z=0.3, d_b=(0.1, 0.25), w=0.0)
    ys = _integrate(p, [5.0, 0.3, 0.2], [0.4, 0.05, 1.5], 60.0)
    E = np.array([0.5 * y[3:] @ rm.mass_matrix(y[:3], p) @ y[3:] for y in ys])
    assert ys[:, 0].max() - ys[:, 0].min() > 5.0      # l really changed
    assert np.ptp(E) <= 1e-8 * E[0]
    np.testing.assert_allclose([rm.jacobi_integral(y[:3], y[3:], p) for y in ys], E, rtol=1e-12)


@pytest.mark.parametrize("rho", [0.0, 0.05])
def test_jacobi_integral_balance_in_orbit(rho):
    """w != 0, tau = 0: the Jacobi integral h = 1/2 xid^T M_s xid + U changes only by the reel-flux
    work int rho l'^3 / 2 dt (zero for a massless tether), to 1e-8 of the energy scale. Strong
    orbit (w = 0.02 rad/s) so the tidal and gyroscopic terms matter within 300 s."""
    p = rm.TSRParams(m=20.0, I_z=0.3, d_b=(0.05, 0.25), w=0.02, rho=rho, I_x=0.2, I_y=0.12)
    ys = _integrate(p, [10.0, 0.4, 1.0], [0.3, -0.01, 0.2], 300.0, flux_work=True)
    h = np.array([rm.jacobi_integral(y[:3], y[3:6], p) for y in ys])
    scale = max(abs(h[0]), 0.5 * ys[0, 3:6] @ rm.mass_matrix(ys[0, :3], p) @ ys[0, 3:6])
    assert np.abs(h - h[0] - ys[:, 6]).max() <= 1e-8 * scale
    if rho > 0:
        assert abs(ys[-1, 6]) > 1e-4 * scale   # the flux term is really exercised
    assert np.ptp(ys[:, 1]) > 0.1               # the tether swung


# ---------------------------------------------------------------------------------------------
# Actuation.

@pytest.mark.parametrize("p, xi, xid", cases(8))
def test_generalized_force_virtual_work(p, xi, xid):
    """tau . dxi == F . dr_b + tau_z dpsi - T dl for random dxi, with dr_b from central
    differences of centroid_pose (step 1e-6: error ~1e-12 |d_b| relative; tolerance 1e-8)."""
    rng = np.random.default_rng(int(1e3 * xi[0]))
    F, tau_z, T = rng.normal(0, 5, 2), rng.normal(0, 0.5), rng.uniform(0, 10)
    tau = rm.generalized_force(xi, p, F, tau_z, T)
    for _ in range(3):
        dxi = rng.normal(0, 1, 3) * np.array([1.0, 1.0 / xi[0], 1.0])
        h = 1e-6
        (rp, sp_), (rn, sn) = rm.centroid_pose(xi + h * dxi, p), rm.centroid_pose(xi - h * dxi, p)
        work = F @ (rp - rn) / (2 * h) + tau_z * (sp_ - sn) / (2 * h) - T * dxi[0]
        scale = np.abs(tau).max() * np.abs(dxi).max() * xi[0]
        assert abs(tau @ dxi - work) <= 1e-8 * scale


def test_centroid_jacobian_matches_pose_differences():
    """centroid_jacobian == d pose / d xi by central differences (h = 1e-6, tolerance 1e-8)."""
    rng = np.random.default_rng(9)
    for _ in range(10):
        p = random_params(rng)
        xi, _ = random_state(rng)
        cols = []
        for e in np.eye(3):
            (rp, sp_), (rn, sn) = rm.centroid_pose(xi + 1e-6 * e, p), rm.centroid_pose(xi - 1e-6 * e, p)
            cols.append(np.r_[rp - rn, sp_ - sn] / 2e-6)
        np.testing.assert_allclose(rm.centroid_jacobian(xi, p), np.array(cols).T, rtol=0, atol=1e-8 * xi[0])


def test_tension_must_pull():
    p = rm.TSRParams(m=20.0, I_z=0.3, d_b=(0.0, 0.25))
    with pytest.raises(ValueError, match="T >= 0"):
        rm.generalized_force([10.0, 0.0, 0.0], p, (0.0, 0.0), 0.0, -1.0)
    np.testing.assert_array_equal(rm.generalized_force([10.0, 0.3, 0.2], p, (0.0, 0.0), 0.0, 4.0),
                                  [-4.0, 0.0, 0.0])


# ---------------------------------------------------------------------------------------------
# Input handling.

@pytest.mark.parametrize("kwargs, match", [
    (dict(m=0.0), "TSRParams.m"),
    (dict(I_z=-1.0), "TSRParams.I_z"),
    (dict(rho=-0.1), "TSRParams.rho"),
    (dict(d_b=(0.0,)), "TSRParams.d_b"),
    (dict(w=float("nan")), "TSRParams.w"),
    (dict(I_x=0.1), "give both or neither"),
    (dict(I_x=0.01, I_y=0.01), "principal inertias"),
])
def test_params_rejected(kwargs, match):
    base = dict(m=20.0, I_z=0.3, d_b=(0.0, 0.25))
    with pytest.raises(ValueError, match=match):
        rm.TSRParams(**{**base, **kwargs})


def test_shapes_checked():
    p = rm.TSRParams(m=20.0, I_z=0.3, d_b=[0.0, 0.25])
    assert p.d_b == (0.0, 0.25)
    with pytest.raises(ValueError, match=r"xi: expected 3 real numbers, found shape \(2,\)"):
        rm.mass_matrix(np.zeros(2), p)
    with pytest.raises(ValueError, match="xid"):
        rm.coriolis_matrix(np.ones(3), np.zeros((3, 1)), p)
    with pytest.raises(ValueError, match="positive definite"):
        rm.forward_dynamics([0.0, 0.0, 0.0], np.zeros(3), np.zeros(3), p)
