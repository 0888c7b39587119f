"""TSR capture laws (docs/model/tsr.md-1.4): impedance filters, reference, allocation, RBF, TC, ARTC.

Closed loops run on the derived reduced model itself (``reduced_model.forward_dynamics``),
the command held over each control period (zero-order hold) and realised exactly through
``generalized_force``, integrated by ``scipy.integrate.solve_ivp`` between control steps.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import controllers
import controllers.tsr.artc  # noqa: F401  (registers "artc"; not yet in controllers._BUILTIN_MODULES)
import controllers.tsr.tc  # noqa: F401  (registers "tc")
from controllers import ControllerContext
from controllers.tsr.allocator import ACTUATOR_NAMES, Allocator, AllocatorLimits
from controllers.tsr.artc import ARTCController, ARTCGains, adaptive_step, rbf_from_gains, ultimate_bound
from tsrsim.systems.tsr.measurement import TSRMeasurement
from controllers.tsr.impedance import ImpedanceFilter, ImpedanceGains
from controllers.tsr.rbf import RBFNetwork, grid_centres
from controllers.tsr.tc import COORD_NAMES, TCController, TCGains, nominal_mass_diagonal
from controllers.tsr.reference import reference
from tsrsim.systems.tsr.reduced_model import (
    TSRParams,
    forward_dynamics,
    generalized_force,
    mass_matrix,
    seed_form,
)

DT = 0.01  # s, control period
H = (0.0, 0.45)  # m, capture-area centre (body)
NOMINAL = TSRParams(m=25.0, I_z=0.36, d_b=(0.0, 0.30), w=0.001033, rho=0.01)
ACTUAL = TSRParams(m=20.0, I_z=0.30, d_b=(0.0, 0.25), w=0.001033, rho=0.01)
HANDLE = np.array([0.08, 199.0])  # m, handle axis at t = 0 (target at (0, 200), yaw 0)
# docs/model/parameters.md initial state in our convention (the chapter's psi = 90 deg is our 0)
X0 = np.array([198.25, math.pi / 2, 0.0, 0.0, 0.0, math.radians(5.0)])
EXTRA = {"nominal": {"m": 25.0, "I_z": 0.36, "d_b": (0, 0.30), "rho": 0.01, "w": 0.001033}, "h": H}


def measurement(t, x, wrench=None, handle=HANDLE):
    """A static capture pose (handle fixed, psi_t = 0); no contact unless ``wrench``."""
    return TSRMeasurement(
        t=t, xi=x[:3].copy(), xid=x[3:].copy(), r_handle_O=np.array(handle, float),
        v_handle_O=np.zeros(2), a_handle_O=np.zeros(2), psi_t=0.0, psid_t=0.0, psidd_t=0.0,
        contact_wrench_O=np.zeros((7, 3)) if wrench is None else wrench)


def context(name_params=None, **kw):
    args = dict(system="tsr", coord_names=COORD_NAMES, actuator_names=ACTUATOR_NAMES, control_dt=DT,
                params=name_params or {}, initial=measurement(0.0, X0), extra=EXTRA)
    args.update(kw)
    return ControllerContext(**args)


def simulate(ctrl, plant: TSRParams, T: float, dt: float = DT, rho_dist=(0.0, 0.0, 0.0), x0=X0):
    """Closed loop on the reduced model for T s; ``rho_dist``: a constant term (the chapter's form) on
    the plant's left side, ``M xi'' + N xi' + G + rho_dist = Q``. Returns times, states and
    the controller's r (and Theta_hat norm for ARTC) per control step."""
    rho_dist = np.asarray(rho_dist, float)
    x = np.array(x0, float)
    n = int(round(T / dt))
    ts, xs, rs, ths = [], [], [], []
    for k in range(n + 1):
        t = k * dt
        u = ctrl.step(t, measurement(t, x))
        st = ctrl.state()
        ts.append(t), xs.append(x.copy()), rs.append(st["r"]), ths.append(st.get("Theta_hat_norm", 0.0))
        if k == n:
            break
        assert u[0] >= 0.0
        tau = generalized_force(x[:3], plant, u[1:3], u[3], u[0]) - np.array((1.0, x[0], 1.0)) * rho_dist
        sol = solve_ivp(lambda _t, y: np.concatenate((y[3:], forward_dynamics(y[:3], y[3:], tau, plant))),
                        (t, t + dt), x, rtol=1e-9, atol=1e-12)
        x = sol.y[:, -1]
    return np.array(ts), np.array(xs), np.array(rs), np.array(ths)


XI_REF, _, _ = reference((0.08, 199.0, 0.0), np.zeros(3), np.zeros(3), NOMINAL.d_b, H)


# ------------------------------------------------------------------------- impedance
def test_impedance_step_response_is_the_closed_form():
    """M=1, B=5, K=100: zeta = 0.25, wn = 10; a step F from t = 0 on two places."""
    filt = ImpedanceFilter(ImpedanceGains(), DT)
    F = np.zeros((7, 3))
    F[0] = (1.0, -2.0, 0.3)
    F[6] = (0.5, 0.0, -0.1)
    Fs = F.sum(axis=0)
    zeta, wn = 0.25, 10.0
    wd = wn * math.sqrt(1 - zeta**2)
    worst = 0.0
    for k in range(301):
        t = k * DT
        E, Ed, Edd = filt.update(F)
        a = math.exp(-zeta * wn * t)
        s = 1.0 - a * (math.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * math.sin(wd * t))
        sd = a * wn / math.sqrt(1 - zeta**2) * math.sin(wd * t)
        sdd = wn**2 * a * (math.cos(wd * t) - zeta / math.sqrt(1 - zeta**2) * math.sin(wd * t))
        for got, unit in ((E, s), (Ed, sd), (Edd, sdd)):
            worst = max(worst, float(np.max(np.abs(got - (-Fs / 100.0) * unit))))
    assert worst < 1e-9


@pytest.mark.parametrize("M,B,K", [((2.0, 0.5, 1.0), (40.0, 2.0, 0.0), (200.0, 1.0, 4.0))])
def test_impedance_exact_for_any_gains(M, B, K):
    """Overdamped, critically damped-ish and undamped axes against an accurate ODE solution."""
    gains = ImpedanceGains(M_d=M, B_d=B, K_d=K)
    filt = ImpedanceFilter(gains, DT)
    F = np.zeros((7, 3))
    F[2] = (1.0, 1.0, 1.0)
    M, B, K = map(np.array, (M, B, K))
    sol = solve_ivp(lambda t, z: np.concatenate((z[3:], (-F[2] - B * z[3:] - K * z[:3]) / M)),
                    (0, 2.0), np.zeros(6), rtol=1e-12, atol=1e-14, dense_output=True)
    for k in range(201):
        E, Ed, _ = filt.update(F)
        z = sol.sol(k * DT)
        assert np.allclose(E, z[:3], atol=1e-10) and np.allclose(Ed, z[3:], atol=1e-10)


def test_impedance_yields_away_from_the_target():
    """The gripper pushes the target toward +x: the desired pose moves to -x (e = -F/K)."""
    filt = ImpedanceFilter(ImpedanceGains(), DT)
    F = np.zeros((7, 3))
    F[1, 0] = 3.0
    for _ in range(1000):
        E, Ed, _ = filt.update(F)
    assert E[0] < 0.0 and abs(E[0] + 3.0 / 100.0) < 1e-9 and abs(Ed[0]) < 1e-9
    assert E[1] == 0.0 and E[2] == 0.0
    # ... and the controller's desired capture pose is behind the handle
    ctrl = TCController(TCGains(), NOMINAL, H, DT)
    W = np.zeros((7, 3))
    W[0, 0] = 3.0
    for k in range(50):
        ctrl.step(k * DT, measurement(k * DT, X0, wrench=W))
    assert ctrl.state()["x_d"][0] < HANDLE[0]
    filt.reset()
    assert not filt.e.any() and not filt.e_dot.any()
    with pytest.raises(ValueError, match="contact_wrench_O"):
        filt.update(np.zeros((6, 3)))


# ------------------------------------------------------------------------- reference
def test_reference_at_t0():
    xi, xid, xidd = reference((0.08, 199.0, 0.0), np.zeros(3), np.zeros(3), (0.0, 0.30), H)
    assert abs(xi[0] - 198.25) < 1e-4
    assert abs(math.degrees(xi[1]) - 89.977) < 5e-4
    assert xi[2] == 0.0 and not xid.any() and not xidd.any()


def _trajectory(t):
    """A smooth desired pose with its analytic derivatives (x, y, psi)."""
    x = np.array((0.08 + 0.3 * math.sin(0.7 * t), 199.0 + 0.01 * t + 0.2 * math.cos(0.4 * t),
                  0.3 * t + 0.5 * math.sin(0.9 * t)))
    xd = np.array((0.21 * math.cos(0.7 * t), 0.01 - 0.08 * math.sin(0.4 * t), 0.3 + 0.45 * math.cos(0.9 * t)))
    xdd = np.array((-0.147 * math.sin(0.7 * t), -0.032 * math.cos(0.4 * t), -0.405 * math.sin(0.9 * t)))
    return x, xd, xdd


def test_reference_chain_rule_matches_finite_differences():
    d_b0 = (0.05, 0.30)  # an off-axis attachment exercises every term
    ref = lambda t: reference(*_trajectory(t), d_b0, H)  # noqa: E731
    h = 1e-3
    for t in np.linspace(0.0, 10.0, 11):
        fd = [(-ref(t + 2 * h)[i] + 8 * ref(t + h)[i] - 8 * ref(t - h)[i] + ref(t - 2 * h)[i]) / (12 * h)
              for i in (0, 1)]  # 4th-order central differences of xi and xi'
        _, xid, xidd = ref(t)
        for got, num in ((xid, fd[0]), (xidd, fd[1])):
            assert np.all(np.abs(got - num) <= 1e-6 * np.maximum(np.abs(got), 1e-3 * np.abs(got).max()) + 1e-12)


def test_reference_any_quadrant_and_degenerate():
    c = np.array((0.0, 0.30)) + np.array(H)
    for alpha in (0.3, 2.0, -2.5, -0.7):
        for psi in (0.0, 1.0, -2.0):
            R = np.array(((math.cos(psi), -math.sin(psi)), (math.sin(psi), math.cos(psi))))
            x = 50.0 * np.array((math.cos(alpha), math.sin(alpha))) + R @ c
            xi, _, _ = reference((x[0], x[1], psi), np.zeros(3), np.zeros(3), (0.0, 0.30), H)
            assert np.allclose(xi, (50.0, alpha, psi), atol=1e-12)
    with pytest.raises(ValueError, match="l_r"):
        reference((0.0, 0.75, 0.0), np.zeros(3), np.zeros(3), (0.0, 0.30), H)


# ------------------------------------------------------------------------- allocator
def test_allocation_reproduces_Q_and_never_pushes():
    rng = np.random.default_rng(7)
    alloc = Allocator(TSRParams(m=25.0, I_z=0.36, d_b=(0.04, 0.30), rho=0.01), AllocatorLimits(T_min=1.0))
    for _ in range(2000):
        xi = np.array((rng.uniform(0.5, 300.0), rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi)))
        Q = rng.normal(size=3) * rng.choice((1e-3, 1.0, 100.0), size=3)
        u = alloc.allocate(xi, Q)
        assert u[0] >= 0.0
        assert np.all(np.abs(alloc.realised_Q(xi, u) - Q) <= 1e-12 * (1.0 + np.abs(Q).max()))
        e_r = np.array((math.cos(xi[1]), math.sin(xi[1])))
        if Q[0] >= -1.0:  # outward (or small inward) demand: minimum tension, radial thrust
            assert u[0] == 1.0
        else:  # inward demand: the tether alone, no radial thrust
            assert u[0] == pytest.approx(-Q[0], rel=1e-15) and abs(u[1:3] @ e_r) < 1e-12 * abs(Q[0])
    zero = Allocator(NOMINAL, AllocatorLimits(T_min=0.0))
    assert zero.allocate(X0[:3], (5.0, 0.0, 0.0))[0] == 0.0


def test_allocator_limits_and_validation():
    lim = AllocatorLimits(T_min=1.0, T_max=2.0, F_max=0.5, tau_max=0.1)
    alloc = Allocator(NOMINAL, lim)
    xi = X0[:3]
    u = alloc.allocate(xi, (-1.8, 0.0, 0.0))
    assert not alloc.saturated.any() and np.allclose(alloc.realised_Q(xi, u), (-1.8, 0, 0), atol=1e-15)
    u = alloc.allocate(xi, (-2.3, 0.0, 0.0))  # tension capped, thrust pulls the rest: Q still exact
    assert u[0] == 2.0 and alloc.saturated.tolist() == [True, False, False]
    assert np.allclose(alloc.realised_Q(xi, u), (-2.3, 0, 0), atol=1e-15)
    u = alloc.allocate(xi, (0.0, 3.0, 1.0))
    assert np.hypot(u[1], u[2]) == pytest.approx(0.5) and abs(u[3]) == pytest.approx(0.1)
    assert alloc.saturated.tolist() == [False, True, True]
    for kw, key in (({"T_min": -1.0}, "T_min"), ({"F_max": 0.0}, "F_max"), ({"T_max": 0.5}, "T_max")):
        with pytest.raises(ValueError, match=key):
            AllocatorLimits(**kw)
    with pytest.raises(ValueError, match="'T_mni'"):
        AllocatorLimits.from_params({"T_mni": 1.0})


# ------------------------------------------------------------------------------- RBF
def test_rbf_basis():
    Y0 = np.concatenate((XI_REF, np.zeros(3)))
    net = rbf_from_gains(ARTCGains(), Y0)
    assert net.n_neurons == 64 and net.centres.shape == (64, 6)
    phi0 = net.phi(XI_REF, np.zeros(3)).copy()  # phi() returns a reused buffer
    assert np.allclose(phi0, math.exp(-6.0 / 8.0))  # every corner at distance sqrt(6), sigma 2
    # a neuron's own centre gives 1: move Y to the centre (+1, ..., +1) in normalised units
    S = net.scale
    i = int(np.argmax(net.centres.sum(axis=1)))
    assert net.phi(XI_REF + S[:3], S[3:])[i] == pytest.approx(1.0, abs=1e-12)
    # phi_sup bounds |Phi| everywhere and is reached at the operating point for this layout
    rng = np.random.default_rng(3)
    sup = net.phi_sup()
    assert sup == pytest.approx(np.linalg.norm(phi0), rel=1e-9)
    for y in rng.normal(scale=1.5, size=(2000, 6)):
        assert np.linalg.norm(net.phi(XI_REF + S[:3] * y[:3], S[3:] * y[3:])) <= sup * (1 + 1e-12)
    a = RBFNetwork.random(20, 5, 1.0, Y0, S)
    b = RBFNetwork.random(20, 5, 1.0, Y0, S)
    assert np.array_equal(a.centres, b.centres) and a.phi_sup() == math.sqrt(20)
    assert grid_centres(3).shape == (729, 6)


# --------------------------------------------------------------------------- TC loop
def test_tc_exact_model_closed_loop_is_dissipative():
    """Plant = the nominal model: M_s r' + (N_s + W K) r = 0, so V = r^T M_s r / 2 never grows
    and dV/dt = -r^T W K r (W = diag(1, l, 1)); the held command adds an O(dt) residual."""
    residuals = []
    for dt in (DT, DT / 2):
        ctrl = TCController(TCGains(), NOMINAL, H, dt)
        ts, xs, rs, _ = simulate(ctrl, NOMINAL, 5.0, dt)
        V = np.array([0.5 * r @ mass_matrix(x[:3], NOMINAL) @ r for x, r in zip(xs, rs)])
        assert np.all(np.diff(V) <= 1e-12)
        P = np.array([r @ (np.array((1.0, x[0], 1.0)) * TCGains().K * r) for x, r in zip(xs, rs)])
        diss = np.sum(0.5 * (P[1:] + P[:-1])) * dt
        residuals.append(abs(V[-1] - V[0] + diss) / diss)
    assert residuals[0] < 0.12 and 1.7 < residuals[0] / residuals[1] < 2.3  # first order in dt


def test_tc_converges_on_the_actual_gripper():
    """docs/model/parameters.md initial state (psi' = 5 deg/s), static capture pose, no contact, plant with the
    ACTUAL parameters (m 20 kg, I_z 0.30, d_b (0, 0.25)) and the controller's nominal ones.

    Observed (docs/decisions/, "TSR capture control"): psi settles in ~15 s to a -0.08 deg offset
    (the mismatch acting through the alpha-psi coupling of M0); the chapter's K_2 = 4.5 N s/rad
    on Q_alpha / l gives alpha a stiffness of 2.25 N/rad against a 5000 kg m inertia, so alpha
    stays within 0.035 deg of the reference without converging in 60 s; l drifts by mm.
    """
    ctrl = TCController(TCGains(), NOMINAL, H, DT)
    ts, xs, rs, _ = simulate(ctrl, ACTUAL, 60.0)
    e = XI_REF - xs[:, :3]
    late = ts >= 20.0
    assert np.degrees(np.abs(e[late, 2])).max() < 0.1  # psi, from a 5 deg/s rate error
    assert np.degrees(np.abs(xs[late, 5])).max() < 0.01  # psi rate, deg/s
    assert np.degrees(np.abs(e[:, 1])).max() < 0.035  # alpha: bounded by 1.5x its initial error
    assert np.abs(e[:, 0]).max() < 3e-3  # l, m
    assert np.abs(xs[-1, 3]) < 1e-4  # l rate, m/s


# ------------------------------------------------------------------------- ARTC loop
RHO_DIST = np.array((0.05, 0.005, 0.05))  # N, N, N m: beyond the robust term's 0.02 in l and psi


@pytest.mark.parametrize("units,r_b_range", [("absolute", (0.05, 0.07)), ("per_unit_mass", (0.03, 0.04))])
def test_artc_drives_r_into_the_lyapunov_bound(units, r_b_range):
    """Plant = nominal model + a known constant uncertainty rho (the chapter's form). The ideal weights
    for it (minimum norm, exact at the settling point Y*) give r_b (controllers.tsr.artc); r must
    end inside it, TC's r must not, and |Theta_hat|_F stays below Phi_sup / k_rho. For both
    readings of K (r_b 0.058 literal, 0.036 per unit mass)."""
    ctrl = controllers.make("artc", context({"K_units": units}))
    gains = ctrl.gains
    ts, xs, rs, ths = simulate(ctrl, NOMINAL, 60.0, rho_dist=RHO_DIST)
    phi_star = ctrl.rbf.phi(XI_REF, np.zeros(3)).copy()
    Theta_star = np.outer(phi_star, RHO_DIST) / (phi_star @ phi_star)
    r_b = ultimate_bound(gains, XI_REF[0], Theta_star)
    assert r_b_range[0] < r_b < r_b_range[1]
    # the argument's assumption |delta| <= eta_delta holds where the loop settles
    delta = RHO_DIST - Theta_star.T @ ctrl.rbf.phi(xs[-1, :3], xs[-1, 3:])
    assert np.all(np.abs(delta) <= gains.eta_delta)
    r_norm = np.linalg.norm(rs, axis=1)
    assert r_norm[ts >= 50.0].max() < r_b / 20.0
    assert ths.max() <= ctrl.rbf.phi_sup() / gains.k_rho
    assert 0.0 < ths[-1] < 0.1  # it learned something, far from the leakage bound
    tc = controllers.make("tc", context({"K_units": units}))
    _, _, rs_tc, _ = simulate(tc, NOMINAL, 60.0, rho_dist=RHO_DIST)
    assert np.linalg.norm(rs_tc, axis=1)[ts >= 50.0].min() > r_b  # without adaptation: outside


def test_adaptive_law_is_exact_and_leakage_bounds_the_weights():
    rng = np.random.default_rng(11)
    phi = rng.uniform(0.1, 1.0, size=8)
    r = np.array((0.3, -0.2, 0.5))
    f, k, L = 0.5, 0.2, 0.1
    Theta = rng.normal(size=(8, 3))
    sol = solve_ivp(lambda t, y: (f * np.outer(phi, r) - k * f * np.linalg.norm(r) * y.reshape(8, 3)).ravel(),
                    (0, 5 * L), Theta.ravel(), rtol=1e-12, atol=1e-14)
    for _ in range(5):
        adaptive_step(Theta, phi, r, f, k, L)
    assert np.allclose(Theta.ravel(), sol.y[:, -1], atol=1e-10)
    # persistent excitation for a long time: leakage keeps |Theta| <= |phi| / k, none lets it grow
    bound = np.linalg.norm(phi) / k
    for leak, grows in ((k, False), (0.0, True)):
        Theta = np.zeros((8, 3))
        norms = []
        for _ in range(20000):
            adaptive_step(Theta, phi, r, f, leak, L)
            norms.append(np.linalg.norm(Theta))
        assert (max(norms) > 10 * bound) == grows
        if not grows:
            assert max(norms) <= bound * (1 + 1e-12) and norms[-1] > 0.99 * bound


def test_artc_without_its_terms_is_tc():
    gains = ARTCGains(eta_delta=0.0)
    art = ARTCController(gains, NOMINAL, H, DT, rbf_from_gains(gains, np.concatenate((XI_REF, np.zeros(3)))))
    tc = TCController(TCGains(), NOMINAL, H, DT)
    m0 = measurement(0.0, X0)
    assert np.array_equal(art.step(0.0, m0), tc.step(0.0, m0))  # Theta_hat = 0 at the first step
    assert not np.array_equal(art.step(DT, m0), tc.step(DT, m0))  # adapted after one period


# ------------------------------------------------------------------- gains, registry
@pytest.mark.parametrize("cls,params,key", [
    (TCGains, {"Lambda": [1.0, 2.0]}, "Lambda"),
    (TCGains, {"K": [0.3, -1.0, 0.3]}, "K"),
    (TCGains, {"Kp": 1.0}, "Kp"),
    (ARTCGains, {"F_rho": 0.0}, "F_rho"),
    (ARTCGains, {"k_rho": -0.1}, "k_rho"),
    (ARTCGains, {"epsilon": "small"}, "epsilon"),
    (ARTCGains, {"rbf_centres": "hexagonal"}, "rbf_centres"),
    (ARTCGains, {"rbf_levels": 1.5}, "rbf_levels"),
    (ARTCGains, {"rbf_scale": [1, 1, 1]}, "rbf_scale"),
    (ImpedanceGains, {"K_d": [100, 0, 100]}, "K_d"),
])
def test_gains_validation_names_the_key(cls, params, key):
    with pytest.raises(ValueError, match=f"'{key}'"):
        cls.from_params(params)


@pytest.mark.parametrize("name", ["tc", "artc"])
def test_registry_builds_and_steps(name):
    assert name in controllers.available("tsr")
    ctrl = controllers.make(name, context({"K_d": 50.0, "T_min": 2.0}))
    assert ctrl.name == name and ctrl.impedance.gains.K_d.tolist() == [50.0] * 3
    for k in range(3):
        u = ctrl.step(k * DT, measurement(k * DT, X0))
        assert u.shape == (4,) and np.isfinite(u).all() and u[0] >= 2.0
    st = ctrl.state()
    assert set(ctrl.log_keys) <= set(st)
    with pytest.raises(ValueError, match="t: expected"):
        ctrl.step(10.0, measurement(10.0, X0))
    ctrl.reset()
    ctrl.step(10.0, measurement(10.0, X0))  # any time after a reset
    with pytest.raises(ValueError, match="'bogus'"):
        controllers.make(name, context({"bogus": 1}))
    with pytest.raises(ValueError, match="coord_names"):
        controllers.make(name, context(coord_names=("a", "b", "c")))
    with pytest.raises(ValueError, match="nominal"):
        controllers.make(name, context(extra={"nominal": {"mass": 25.0}}))
    default = controllers.make(name, context(extra={}))  # the values of docs/model/parameters.md when extra is empty
    assert default.nominal == NOMINAL and np.array_equal(default.h, H)


@pytest.mark.parametrize("name", ["tc", "artc"])
def test_scenario_tension_floor_reaches_the_allocator(name):
    """The TSR system passes tsr.actuators.tension_min_N as context.extra["tension_min_N"];
    it sets the allocator's T_min unless the controller params give T_min."""
    ctrl = controllers.make(name, context(extra={**EXTRA, "tension_min_N": 0.25}))
    assert ctrl.allocator.limits.T_min == 0.25
    assert ctrl.step(0.0, measurement(0.0, X0))[0] >= 0.25
    assert controllers.make(name, context({"T_min": 2.0}, extra={**EXTRA, "tension_min_N": 0.25})
                            ).allocator.limits.T_min == 2.0
    assert controllers.make(name, context()).allocator.limits.T_min == AllocatorLimits().T_min


def _slow_mode_r_l(p: TSRParams, K, r0) -> float:
    """Closed form (exact model, constant M_s): ``M_s r' = -diag(K) r`` on the (l, psi) block at
    the docs/model/parameters.md start pose (psi = alpha: d_b across the tether, M_s13 = -m d_perp); the r_l part
    of r0's projection on the slow eigenvector of M_s^-1 K."""
    M = mass_matrix(np.array((198.25, math.pi / 2, math.pi / 2)), p)[np.ix_((0, 2), (0, 2))]
    lam, V = np.linalg.eig(np.linalg.solve(M, np.diag(K)))
    c = np.linalg.solve(V, r0)
    i = int(np.argmin(lam))
    return float(c[i] * V[0, i]), float(lam[i])


def test_psi_slew_leaves_the_length_error_in_the_slow_mode():
    """Why e_l sits near +0.2 m early in the capture runs (docs/decisions/, "Why TC does not
    reach the handle"): with an EXACT model (plant = nominal), no contact and a static handle,
    the 90 deg initial yaw error alone leaves r_l = e_l' + 2 e_l near 0.4 m/s. The psi feedback
    K_3 r_psi acts on l through M_s13 = -m d_perp, and r_l then decays at the slow rate of
    M_s^-1 K (0.010 1/s on the nominal model with the chapter's K = 0.3 on l and psi read in
    N s/m and N m s/rad, ``K_units: absolute``). From psi(0) = 0 it does not happen; with K
    read per unit mass (the default) the slow rate is 0.158 1/s and e_l is small by 10 s."""
    x90 = X0.copy()
    x90[2] = math.pi / 2
    literal = {"K_units": "absolute"}
    _, xs, rs, _ = simulate(controllers.make("tc", context(literal)), NOMINAL, 10.0, x0=x90)
    e_l = XI_REF[0] - xs[:, 0]
    r_psi0 = -(math.pi / 2 + X0[5])  # e_psi' + Lambda_psi e_psi at t = 0
    amp, rate = _slow_mode_r_l(NOMINAL, (0.3, 0.3), np.array((0.0, r_psi0)))
    assert 0.008 < rate < 0.015  # 0.0103 1/s: 97 s
    assert 0.35 < amp < 0.50 and rs[-1, 0] == pytest.approx(amp, rel=0.1)  # 0.435 vs 0.418 at 10 s
    assert 0.15 < e_l[-1] < 0.25 and e_l[-1] == pytest.approx(rs[-1, 0] / 2.0, rel=0.05)
    _, xs0, _, _ = simulate(controllers.make("tc", context(literal)), NOMINAL, 10.0)
    assert abs(XI_REF[0] - xs0[-1, 0]) < 2e-3
    # per unit mass: K = 0.3 diag(M0) on l and psi; both modes fast, nothing left after 10 s
    per_mass = controllers.make("tc", context())
    K_abs = per_mass.gains.K
    assert K_abs == pytest.approx(np.array((0.3, 4.5, 0.3)) * nominal_mass_diagonal(XI_REF, NOMINAL), rel=1e-12)
    _, rate_pm = _slow_mode_r_l(NOMINAL, (K_abs[0], K_abs[2]), np.array((0.0, r_psi0)))
    assert 0.12 < rate_pm < 0.2  # 0.158 1/s (6.3 s), 15 times the literal reading's
    _, xs_pm, _, _ = simulate(per_mass, NOMINAL, 10.0, x0=x90)
    assert abs(XI_REF[0] - xs_pm[-1, 0]) < 0.03  # 0.023 m (literal: 0.21 m)


@pytest.mark.parametrize("name", ["tc", "artc"])
def test_step_is_the_law_of_eq_9_37(name):
    """One step against the equation assembled here from the parts (reference, the chapter's form,
    allocator's realised Q): e, r, Q and u are what (9.33)-(9.37) give, and the last step's
    values are the named record the log reads."""
    ctrl = controllers.make(name, context())
    x = X0 + np.array((0.3, 1e-3, 0.2, 0.01, 1e-4, 0.02))
    m = measurement(0.0, x)
    u = ctrl.step(0.0, m)
    s = ctrl.last
    xi_d, xid_d, xidd_d = reference((*HANDLE, 0.0), np.zeros(3), np.zeros(3), NOMINAL.d_b, H)
    e = xi_d - x[:3]
    e[1:] = (e[1:] + math.pi) % (2 * math.pi) - math.pi
    ed = xid_d - x[3:]
    Lam, K = ctrl.gains.Lambda, ctrl.gains.K
    r = ed + Lam * e
    M0, N0, G0 = seed_form(x[:3], x[3:], NOMINAL)
    Q = M0 @ (xidd_d + Lam * ed) + N0 @ (xid_d + Lam * e) + G0 + K * r
    if name == "artc":  # Theta_hat = 0 at the first step: rho_hat = 0, eta = eta_delta sat(r / eps)
        Q = Q + ctrl.gains.eta_delta * np.clip(r / ctrl.gains.epsilon, -1.0, 1.0)
        assert np.array_equal(s.rho_hat, np.zeros(3)) and np.abs(ctrl.Theta_hat).max() > 0.0
    assert np.allclose(s.xi_d, xi_d, rtol=1e-14) and np.allclose(s.e, e, rtol=1e-12, atol=1e-15)
    assert np.allclose(s.r, r, rtol=1e-12, atol=1e-15)
    assert np.allclose(s.Q, Q, rtol=1e-12, atol=1e-12)
    assert np.allclose(ctrl.allocator.realised_Q(x[:3], u), Q, rtol=1e-9, atol=1e-9)
    st = ctrl.state()
    for key in ("xi_d", "e", "r", "Q", "u"):
        assert np.array_equal(st[key], getattr(s, key))
