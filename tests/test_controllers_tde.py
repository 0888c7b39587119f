"""TDE and TDE-ASMC controllers (docs/model/dual-arm.md) against their analytic closed loops.

The analytic plant: 7 decoupled axes ``M qdd + Gamma(t, q, qd) = tau`` with constant diagonal
M, a smooth nonlinear Gamma (spring, viscous and quadratic damping, a sinusoidal
disturbance), the command held over each control period (zero-order hold) and integrated
with RK4 sub-steps. With ``H_bar = M`` and a perfect estimate the TDE closed loop is
``s' = -beta s`` (the paper, eq. 9); the tests measure how close the sampled loop comes.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import quad

import controllers
from controllers import ControllerContext, JointMeasurement
from controllers.dual_arm.desired_motion import QuinticRateDecay
from controllers.dual_arm.tde import COORD_NAMES, TDEController, TDEGains
from controllers.dual_arm.tde_asmc import (
    GAIN_SETS,
    TDEASMCController,
    TDEASMCGains,
    adaptive_gain_rate,
    sat_signum,
)

N = 7
M_PLANT = np.array([1.05, 0.02, 0.02, 0.02, 0.36, 0.36, 0.36])  # kg m^2, the paper's H_bar
W0 = np.linspace(0.5, 1.5, N)  # rad/s, spring stiffness as a natural frequency
ZETA, NL = 0.3, 0.5  # 1/s, 1/rad: viscous and quadratic damping (per unit inertia)
A_DIST, OMEGA_DIST, PHASE_DIST = 0.8, 2.0, np.linspace(0.0, 3.0, N)  # rad/s^2, rad/s, rad


def gamma_over_m(t, q, qd):
    """Gamma / M of the analytic plant (rad/s^2): everything but the inertia."""
    return W0**2 * np.sin(q) + ZETA * qd + NL * qd * np.abs(qd) + A_DIST * np.sin(OMEGA_DIST * t + PHASE_DIST)


def plant_accel(t, q, qd, tau, M):
    return tau / M - gamma_over_m(t, q, qd)


def simulate(ctrl, q0, qd0, T, L, M=M_PLANT, substeps=4, keys=("s",)):
    """Run ``ctrl`` on the analytic plant for T s at control period L.

    ``measurement.qdd`` at t_k is the plant's acceleration at t_k under the command held over
    [t_{k-1}, t_k) (MuJoCo's ``qacc`` after the last physics step, in the limit h -> 0).
    Returns the sample times and, per key of ``ctrl.state()``, an array (steps, 7); also
    the plant's true Gamma at each sample ("Gamma") and at the preceding mid-period
    ("Gamma_mid", NaN at t = 0). ``substeps`` must be even.
    """
    n_steps = int(round(T / L))
    q, qd = np.array(q0, float), np.array(qd0, float)
    qdd = np.zeros(N)
    h = L / substeps
    ts, logs = [], {k: [] for k in keys}
    logs["Gamma"], logs["Gamma_mid"] = [], [np.full(N, np.nan)]  # true Gamma at t_k, t_k - L/2
    for k in range(n_steps + 1):
        t = k * L
        tau = ctrl.step(t, JointMeasurement(t=t, q=q.copy(), qd=qd.copy(), qdd=qdd, names=COORD_NAMES))
        state = ctrl.state()
        ts.append(t)
        for key in keys:
            logs[key].append(state[key])
        logs["Gamma"].append(M * gamma_over_m(t, q, qd))
        for j in range(substeps):
            if 2 * j == substeps:
                logs["Gamma_mid"].append(M * gamma_over_m(t + 0.5 * L, q, qd))
            tj = t + j * h
            a1 = plant_accel(tj, q, qd, tau, M)
            v2 = qd + 0.5 * h * a1
            a2 = plant_accel(tj + 0.5 * h, q + 0.5 * h * qd, v2, tau, M)
            v3 = qd + 0.5 * h * a2
            a3 = plant_accel(tj + 0.5 * h, q + 0.5 * h * v2, v3, tau, M)
            v4 = qd + h * a3
            a4 = plant_accel(tj + h, q + h * v3, v4, tau, M)
            q = q + h / 6.0 * (qd + 2.0 * v2 + 2.0 * v3 + v4)
            qd = qd + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        qdd = plant_accel(t + L, q, qd, tau, M)
    logs["Gamma_mid"].pop()  # the mid-point after the last sample
    return np.array(ts), {k: np.array(v) for k, v in logs.items()}


class ZeroMotion:
    """Desired motion q_d = qd_d = qdd_d = 0: then s = -qd - K_lambda q exactly."""

    def evaluate(self, t):
        return np.zeros(N), np.zeros(N), np.zeros(N)


# ------------------------------------------------------------------------- desired motion
Q0 = np.array([0.1752, 2.513, -1.780, -0.593, -2.391, 1.606, 0.750])  # rad (Table 3)
QD0 = np.array([0.000566, -0.19894, 0.40194, -0.3788, 0.00934, -0.0108, 0.0107])  # rad/s
T_D = 2.0  # s
# Bounds of the smooth step's derivatives: max b' = 30/16 (x = 1/2), max |b''| = 60 sqrt(3)/18,
# max |b'''| = 60 (x = 0, 1). Scaled by |qd0| and powers of 1/T_d they bound qdd_d, jerk, snap.
MAX_QDD = 30.0 / 16.0 * np.abs(QD0) / T_D
MAX_JERK = 60.0 * math.sqrt(3.0) / 18.0 * np.abs(QD0) / T_D**2
MAX_SNAP = 60.0 * np.abs(QD0) / T_D**3


def test_desired_motion_initial_and_final_values():
    d = QuinticRateDecay(Q0, QD0, T_D)
    q, qd, qdd = d.evaluate(0.0)
    np.testing.assert_array_equal(q, Q0)
    np.testing.assert_array_equal(qd, QD0)
    np.testing.assert_array_equal(qdd, 0.0)  # b'(0) = 0: no acceleration step at t = 0
    q, qd, qdd = d.evaluate(T_D)
    # Closed form: the integral of 1 - b over [0, 1] is 1/2.
    np.testing.assert_allclose(q, Q0 + QD0 * T_D / 2.0, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(qd, 0.0)
    np.testing.assert_array_equal(qdd, 0.0)
    # The polynomial branch, independently of the t >= T_d branch: quadrature of qd_d
    # (tolerance 1e-12 rad, quad's accuracy on a degree-5 polynomial) ...
    for i in range(N):
        integral, _ = quad(lambda t: d.evaluate(t)[1][i], 0.0, T_D, epsabs=1e-14)
        assert abs(integral - QD0[i] * T_D / 2.0) < 1e-12
    # ... and its left limit at T_d (|q(T_d) - q(T_d - dt)| <= max|qd| dt, qd ~ dt^3 there).
    q_left = d.evaluate(T_D * (1.0 - 1e-9))[0]
    np.testing.assert_allclose(q_left, Q0 + QD0 * T_D / 2.0, rtol=0, atol=1e-14)
    # After T_d the motion is at rest.
    q_late, qd_late, qdd_late = d.evaluate(10.0 * T_D)
    np.testing.assert_array_equal(q_late, q)
    assert not qd_late.any() and not qdd_late.any()


@pytest.mark.parametrize("t_c", [0.0, T_D])
def test_desired_motion_continuous_at_ends(t_c):
    """|x(t_c + dt) - x(t_c - dt)| <= 2 dt max|x'| for q, qd, qdd (bounds above), dt = 1e-7 s.

    Before t = 0 the motion continues the initial state (constant rate qd0, qdd = 0); the
    generator is defined for t >= 0 only, so at 0 the left values are that state.
    """
    d = QuinticRateDecay(Q0, QD0, T_D)
    dt = 1e-7
    right = d.evaluate(t_c + dt)
    if t_c == 0.0:
        left = (Q0 - QD0 * dt, QD0, np.zeros(N))
    else:
        left = d.evaluate(t_c - dt)
    bounds = (np.abs(QD0), MAX_QDD, MAX_JERK)
    for name, a, b, bound in zip(("q", "qd", "qdd"), left, right, bounds):
        assert np.all(np.abs(b - a) <= 2.0 * dt * bound + 1e-15), name


def test_desired_motion_derivatives_match_numerically():
    """Central differences: error <= h^2/6 max|x'''| + rounding; h = 1e-4 s gives < 1e-9."""
    d = QuinticRateDecay(Q0, QD0, T_D)
    h = 1e-4
    for t in np.linspace(h, 1.5 * T_D, 41):
        q_p, qd_p, _ = d.evaluate(t + h)
        q_m, qd_m, _ = d.evaluate(max(t - h, 0.0))
        span = (t + h) - max(t - h, 0.0)
        _, qd, qdd = d.evaluate(t)
        np.testing.assert_allclose((q_p - q_m) / span, qd, rtol=0, atol=h**2 / 6 * MAX_JERK.max() + 1e-10)
        np.testing.assert_allclose((qd_p - qd_m) / span, qdd, rtol=0, atol=h**2 / 6 * MAX_SNAP.max() + 1e-10)


def test_desired_motion_rejects_bad_input():
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="T_d"):
            QuinticRateDecay(Q0, QD0, bad)
    with pytest.raises(ValueError, match="qd0"):
        QuinticRateDecay(Q0, QD0[:6], T_D)
    with pytest.raises(ValueError, match="t"):
        QuinticRateDecay(Q0, QD0, T_D).evaluate(-0.1)


def test_desired_motion_evaluate_into_matches_evaluate():
    d = QuinticRateDecay(Q0, QD0, T_D)
    bufs = np.zeros(N), np.zeros(N), np.zeros(N)
    for t in (0.0, 0.3, 1.0, T_D, 5.0):
        d.evaluate_into(t, *bufs)
        for a, b in zip(bufs, d.evaluate(t)):
            np.testing.assert_array_equal(a, b)


# ----------------------------------------------------------------- TDE: one step of the law
def test_tde_law_and_pairing_on_two_steps():
    """Eq. (8) by hand: first step tau(t-L) = qdd(t-L) = 0; then the backward difference of
    the rates over [t-L, t) pairs with the command held over that interval."""
    L = 0.01
    g = TDEGains(H_bar=np.full(N, 2.0), K_lambda=np.full(N, 0.5), beta=np.full(N, 3.0))
    c = TDEController(g, ZeroMotion(), L)
    q0, qd0 = np.linspace(0.1, 0.7, N), np.linspace(-0.3, 0.3, N)
    tau0 = c.step(0.0, JointMeasurement(0.0, q0, qd0))
    e, ed = -q0, -qd0
    s = ed + 0.5 * e
    np.testing.assert_allclose(tau0, 2.0 * (0.5 * ed + 3.0 * s), rtol=1e-14)
    q1, qd1 = q0 + 0.002, qd0 + 0.05
    tau1 = c.step(L, JointMeasurement(L, q1, qd1))
    e, ed = -q1, -qd1
    s = ed + 0.5 * e
    expected = tau0 - 2.0 * (qd1 - qd0) / L + 2.0 * (0.5 * ed + 3.0 * s)
    np.testing.assert_allclose(tau1, expected, rtol=1e-13)
    np.testing.assert_allclose(c.state()["Gamma_hat"], tau0 - 2.0 * (qd1 - qd0) / L, rtol=1e-13)
    # reset() forgets the history: the next step is a first step again.
    c.reset()
    np.testing.assert_allclose(c.step(0.0, JointMeasurement(0.0, q0, qd0)), tau0, rtol=0, atol=0)


def test_tde_pairs_the_applied_torque_when_told():
    """record_applied(u): a saturated command replaces tau(t-L) in eq. (7)."""
    L = 0.01
    c = TDEController(TDEGains(), ZeroMotion(), L)
    c.step(0.0, JointMeasurement(0.0, np.full(N, 0.1), np.zeros(N)))
    u_applied = np.linspace(-1.0, 1.0, N)
    c.record_applied(u_applied)
    qd1 = np.full(N, 0.02)
    c.step(L, JointMeasurement(L, np.full(N, 0.1), qd1))
    np.testing.assert_allclose(c.state()["Gamma_hat"], u_applied - c.gains.H_bar * qd1 / L, rtol=1e-14)
    with pytest.raises(ValueError, match="tau_applied"):
        c.record_applied(np.zeros(3))


def test_tde_checks_period_and_exact_acceleration():
    c = TDEController(TDEGains(acceleration="exact"), ZeroMotion(), 0.005)
    m = JointMeasurement(0.0, np.zeros(N), np.zeros(N))  # qdd=None: fine at the first step
    c.step(0.0, m)
    with pytest.raises(ValueError, match="measurement.qdd"):
        c.step(0.005, m)
    c.reset()
    c.step(0.0, m)
    with pytest.raises(ValueError, match="previous step"):
        c.step(0.003, JointMeasurement(0.003, np.zeros(N), np.zeros(N), np.zeros(N)))
    with pytest.raises(ValueError, match="shape"):
        c.step(0.005, JointMeasurement(0.005, np.zeros(6), np.zeros(6)))


# ------------------------------------------------------ TDE: the analytic closed loop s' = -beta s
BETA_TEST = 2.0  # 1/s, larger than the paper's so the decay is visible in 2 s
Q_REF0, QD_REF0 = np.linspace(-1.0, 1.0, N), np.linspace(-0.4, 0.4, N)
Q_PLANT0 = Q_REF0 - 0.3 * np.cos(np.arange(N))  # start off the reference: s(0) != 0
QD_PLANT0 = QD_REF0 + 0.5 * np.sin(np.arange(N) + 1.0)


def _tde_closed_loop(mode, L, T=2.0):
    g = TDEGains(H_bar=M_PLANT, K_lambda=np.full(N, 1.5), beta=np.full(N, BETA_TEST), acceleration=mode)
    c = TDEController(g, QuinticRateDecay(Q_REF0, QD_REF0, 1.0), L)
    return simulate(c, Q_PLANT0, QD_PLANT0, T, L, keys=("s", "Gamma_hat"))


def test_tde_estimate_belongs_to_the_right_instant():
    """The pairing of tau(t-L) with qdd(t-L), checked on the estimate itself (H_bar = M).

    * exact: Gamma_hat(t_k) = tau_{k-1} - M qdd(t_k^-) = Gamma(t_k), to rounding (1e-12 N m);
    * finite difference: Gamma_hat(t_k) = mean of Gamma over [t_{k-1}, t_k), which is
      Gamma(t_k - L/2) to O(L^2) (<= L^2 max|Gamma''| / 24, about 1e-6 here: tolerance 1e-5),
      while it differs from Gamma(t_k) by O(L) (> 10 x more: the estimate lags by L/2).
    """
    L = 2e-3
    _, logs = _tde_closed_loop("exact", L, T=0.5)
    np.testing.assert_allclose(logs["Gamma_hat"][1:], logs["Gamma"][1:], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(logs["Gamma_hat"][0], 0.0)  # first step: no history
    _, logs = _tde_closed_loop("finite_difference", L, T=0.5)
    err_mid = np.max(np.abs(logs["Gamma_hat"][1:] - logs["Gamma_mid"][1:]))
    err_now = np.max(np.abs(logs["Gamma_hat"][1:] - logs["Gamma"][1:]))
    assert err_mid < 1e-5 and err_now > 10.0 * err_mid, (err_mid, err_now)


def _decay_error(ts, S):
    """max |s(t) - s(L) exp(-beta (t - L))| / max |s(L)|, from the first compensated step."""
    ref = S[1] * np.exp(-BETA_TEST * (ts[1:] - ts[1]))[:, None]
    return np.max(np.abs(S[1:] - ref)) / np.max(np.abs(S[1]))


def test_tde_exact_acceleration_gives_exponential_sliding_variable():
    """H_bar = M, exact qdd: Gamma_hat(t_k) = Gamma(t_k), so s' = -beta s holds at every sample.

    What remains is the zero-order hold: within a period s' = -beta s + r, |r| <= L/2 times
    the rate of change of Gamma/M + qdd_d + ... (about 3 rad/s^3 here), so the drift from the
    exponential is about L/2 * 3 / beta / max|s| ~ 3 L (rel.); measured 1.95 L. Tolerance 4 L.
    The first step has no history (Gamma_hat = 0): s jumps by L Gamma(0)/M, checked to O(L^2).
    """
    L = 1e-3
    ts, logs = _tde_closed_loop("exact", L)
    S = logs["s"]
    assert _decay_error(ts, S) < 4.0 * L
    kick = S[1] - S[0] * math.exp(-BETA_TEST * L)
    expected_kick = L * gamma_over_m(0.0, Q_PLANT0, QD_PLANT0)
    # O(L^2): L^2/2 times the rates of change of Gamma/M, qdd_d, ... (~4 /s^2): measured 1.8 L^2
    assert np.max(np.abs(kick - expected_kick)) < 5.0 * L**2


def test_tde_finite_difference_converges_with_period():
    """Backward-difference qdd: Gamma_hat(t) is Gamma's mean over [t-L, t), an extra O(L/2)
    lag on top of the hold (measured 2.8 L rel.). Tolerance 5 L at each period, and halving L
    must halve the error (ratio within 0.45-0.55: first order)."""
    errors = {}
    for L in (2e-3, 1e-3):
        ts, logs = _tde_closed_loop("finite_difference", L)
        errors[L] = _decay_error(ts, logs["s"])
        assert errors[L] < 5.0 * L, (L, errors[L])
    assert 0.45 < errors[1e-3] / errors[2e-3] < 0.55, errors


# ----------------------------------------------------------------------- TDE-ASMC: the laws
SEED = TDEASMCGains()  # defaults = the paper's set


def test_boundary_layer_signum():
    delta = SEED.delta
    s = np.array([-1.0, -delta, -0.3 * delta, 0.0, 0.7 * delta, delta, 5.0])
    np.testing.assert_allclose(sat_signum(s, delta), [-1.0, -1.0, -0.3, 0.0, 0.7, 1.0, 1.0], rtol=1e-12)


def test_adaptive_law_rules_on_synthetic_sliding_variables():
    eps, phi, alpha, phi0, alpha0 = SEED.eps, SEED.phi, SEED.alpha, SEED.phi0, SEED.alpha0
    k_pos = np.full(N, 0.5)
    for factor in (1.0, 1.5, 10.0):  # |s| >= eps (the tie counts as outside): growth
        s = factor * eps * np.where(np.arange(N) % 2 == 0, 1.0, -1.0)
        kdot = adaptive_gain_rate(k_pos, s, SEED)
        np.testing.assert_allclose(kdot, phi * np.abs(s) / alpha, rtol=1e-14)
        assert np.all(kdot > 0)
    for factor in (0.999, 0.5, 1e-3):  # inside the band: (|s|/alpha)^-1 * (-1), a decrease
        s = -factor * eps
        kdot = adaptive_gain_rate(k_pos, s, SEED)
        np.testing.assert_allclose(kdot, -phi * alpha / np.abs(s), rtol=1e-14)
        assert np.all(kdot < 0)
    assert np.all(np.isfinite(adaptive_gain_rate(k_pos, np.zeros(N), SEED)))  # s = 0: finite, < 0
    for factor in (2.0, 0.5, 0.0):  # k = 0: phi0 |s| / alpha0, never negative, inside too
        s = factor * eps
        kdot = adaptive_gain_rate(np.zeros(N), s, SEED)
        np.testing.assert_allclose(kdot, phi0 * np.abs(s) / alpha0, rtol=1e-14)
        assert np.all(kdot >= 0)
    # Mixed axes pick their own rule (theta per axis, not the paper's infinity norm).
    k = np.array([0.0, 1.0, 1.0, 0.0, 2.0, 0.0, 3.0])
    s = eps * np.array([2.0, 2.0, 0.5, 0.5, -3.0, -0.1, -0.2])
    expected = np.where(k == 0, phi0 * np.abs(s) / alpha0,
                        np.where(np.abs(s) >= eps, phi * np.abs(s) / alpha, -phi * alpha / np.abs(s)))
    np.testing.assert_allclose(adaptive_gain_rate(k, s, SEED), expected, rtol=1e-14)


def test_adaptive_gain_integration_in_the_controller():
    """Prescribed s (ZeroMotion, q = 0, qd = -s): k_{j+1} = max(k_j + L kdot(k_j, s_j), 0).

    Phase A |s| = 1.5 eps: grows (first step by the k = 0 rule). Phase B |s| = 1e-4 rad/s,
    inside: falls, is clipped to exactly 0, never below. Phase C, inside at k = 0: re-grows
    by the k = 0 rule, then falls back to 0 (the paper's law chatters at 0 inside the band).
    """
    L = 0.01
    c = TDEASMCController(SEED, ZeroMotion(), L)
    eps, phi, alpha, phi0, alpha0 = SEED.eps, SEED.phi, SEED.alpha, SEED.phi0, SEED.alpha0
    sign = np.where(np.arange(N) % 2 == 0, 1.0, -1.0)
    schedule = [1.5 * eps * sign] * 6 + [1e-4 * sign] * 12
    k_model = np.zeros(N)
    ks = []
    for j, s in enumerate(schedule):
        c.step(j * L, JointMeasurement(j * L, np.zeros(N), -s))
        st = c.state()
        np.testing.assert_allclose(st["s"], s, rtol=1e-15)
        np.testing.assert_allclose(st["k"], k_model, rtol=1e-12, atol=0)  # k used in this command
        np.testing.assert_allclose(st["sgn_delta"], np.clip(s / SEED.delta, -1, 1), rtol=1e-14)
        abs_s = np.abs(s)
        rate = np.where(k_model == 0.0, phi0 * abs_s / alpha0,
                        np.where(abs_s >= eps, phi * abs_s / alpha, -phi * alpha / abs_s))
        k_model = np.maximum(k_model + L * rate, 0.0)
        ks.append(st["k"])
    ks = np.array(ks)
    assert np.all(ks >= 0.0)
    assert np.all(np.diff(ks[:6], axis=0) > 0)  # phase A: growth on every axis
    assert np.all(ks[7:].min(axis=0) == 0.0)  # phase B: every axis reaches exactly 0
    # phase C: from 0 the next value is L * phi0 |s| / alpha0 exactly, then back to 0
    for i in range(N):
        zeros = np.flatnonzero(ks[6:-1, i] == 0.0) + 6
        assert zeros.size > 0
        np.testing.assert_allclose(ks[zeros + 1, i], L * phi0[i] * 1e-4 / alpha0[i], rtol=1e-12)


def test_tde_asmc_law_at_the_first_step():
    """Eq. (10) with no history: tau = H_bar (qdd_d + K_lambda e' + beta s + K_l sgn_delta(s))."""
    k0 = np.linspace(0.5, 2.0, N)
    g = TDEASMCGains(k0=k0)
    c = TDEASMCController(g, ZeroMotion(), 0.005)
    q, qd = np.linspace(-0.01, 0.01, N), np.linspace(0.002, -0.004, N) * 0.1
    tau = c.step(0.0, JointMeasurement(0.0, q, qd))
    e, ed = -q, -qd
    s = ed + g.K_lambda * e
    expected = g.H_bar * (g.K_lambda * ed + g.beta * s + k0 * np.clip(s / g.delta, -1.0, 1.0))
    np.testing.assert_allclose(tau, expected, rtol=1e-13)


def test_tde_asmc_drives_sliding_variables_into_the_band_in_finite_time():
    """The paper's gains, finite-difference qdd, L = 0.005 s (the paper's step), plant inertia 1.25 x
    H_bar (an estimate 20 % low). From |s_i(0)| = 2 eps_i:

    * TDE alone (beta ~ 1e-5..5e-4 1/s) leaves every |s_i| above eps_i for the 3 s run;
    * TDE-ASMC brings every |s_i| below eps_i: k grows at phi/alpha |s| (11.8 |s| on the
      joints), s' ~ -k, so |s| loses eps after ~ sqrt(2 eps/(11.8 * 1.5 eps)) ~ 0.35 s;
      required before 1 s. Afterwards the law lets |s_i| touch the band's edge and pushes it
      back (k collapses inside, re-grows outside: the bounded excursions of the paper's eq. 21); required
      |s_i| <= 1.05 eps_i (measured <= 1.002) and k >= 0 throughout.
    """
    L, M = 0.005, 1.25 * M_PLANT
    eps = SEED.eps
    s0 = 2.0 * eps * np.where(np.arange(N) % 2 == 0, 1.0, -1.0)
    q_ref0, qd_ref0 = np.linspace(-1.0, 1.0, N), np.linspace(-0.2, 0.2, N)
    q0, qd0 = q_ref0, qd_ref0 - s0  # e(0) = 0, e'(0) = s0, so s(0) = s0

    tde = TDEController(TDEGains(), QuinticRateDecay(q_ref0, qd_ref0, 2.0), L)
    _, logs = simulate(tde, q0, qd0, 3.0, L, M=M, substeps=2)
    assert np.all(np.abs(logs["s"]) >= eps)

    asmc = TDEASMCController(SEED, QuinticRateDecay(q_ref0, qd_ref0, 2.0), L)
    ts, logs = simulate(asmc, q0, qd0, 3.0, L, M=M, substeps=2, keys=("s", "k"))
    S, K = logs["s"], logs["k"]
    np.testing.assert_allclose(S[0], s0, rtol=1e-12)
    inside = np.abs(S) < eps
    assert inside.any(axis=0).all()
    first = np.argmax(inside, axis=0)
    assert np.all(ts[first] < 1.0), ts[first]
    for i in range(N):
        assert np.max(np.abs(S[first[i]:, i])) <= 1.05 * eps[i], i
    assert np.all(K >= 0.0)
    assert K.max() > 0.0


# -------------------------------------------------------------------------- gains from params
def test_gain_defaults_are_the_seed_values():
    g = TDEGains.from_params({})
    np.testing.assert_allclose(g.H_bar, [1.05, 0.02, 0.02, 0.02, 0.36, 0.36, 0.36], rtol=1e-15)
    np.testing.assert_allclose(g.K_lambda, np.array([3.2, 1.5, 0.9, 0.3, 8.0, 4.8, 1.6]) * 1e-3, rtol=1e-15)
    np.testing.assert_allclose(g.beta, np.array([0.5, 0.06, 0.04, 0.01, 0.06, 0.04, 0.01]) * 1e-3, rtol=1e-15)
    assert g.acceleration == "finite_difference"
    a = TDEASMCGains.from_params({})
    assert a.delta == 0.001
    np.testing.assert_array_equal(a.eps, [0.12] + [0.08] * 6)
    np.testing.assert_array_equal(a.phi, [1.004] + [360.0] * 3 + [300.0] * 3)
    np.testing.assert_array_equal(a.alpha, [0.005] + [30.5] * 6)
    np.testing.assert_array_equal(a.phi0, [1.004] + [0.001] * 3 + [0.005] * 3)
    np.testing.assert_array_equal(a.alpha0, [0.005] + [0.005] * 3 + [0.001] * 3)
    np.testing.assert_array_equal(a.k0, 0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.delta = 1.0
    with pytest.raises(ValueError):
        a.eps[0] = 1.0  # read-only arrays: the frozen gains cannot change behind the law's back


def test_gain_sets_and_overrides():
    assert set(GAIN_SETS) >= {"paper", "tuned"}
    tuned = TDEASMCGains.from_params({"gain_set": "tuned"})
    paper = TDEASMCGains.from_params({"gain_set": "paper"})
    # The tuned set changes only the inertia estimate (docs/decisions/); the rest is the paper's.
    assert (paper.inertia_estimate, tuned.inertia_estimate) == ("diagonal", "nominal_model")
    assert tuned.H_bar_scale == 0.05
    for key in set(TDEASMCGains.keys()) - {"inertia_estimate", "H_bar_scale"}:
        np.testing.assert_array_equal(getattr(tuned, key), getattr(paper, key))
    assert TDEASMCGains.from_params({}).inertia_estimate == "nominal_model"  # default: tuned
    g = TDEASMCGains.from_params({"gain_set": "tuned", "beta": [2.0] * N, "delta": 0.01})
    np.testing.assert_array_equal(g.beta, 2.0)
    assert g.delta == 0.01
    np.testing.assert_array_equal(g.H_bar, tuned.H_bar)


@pytest.mark.parametrize(
    "cls, params, key",
    [
        (TDEGains, {"gain": [1.0] * N}, "gain"),
        (TDEGains, {"T_d": 3.0}, "T_d"),  # the factory's key, not a gain
        (TDEGains, {"beta": [1.0] * 6}, "beta"),
        (TDEGains, {"K_lambda": 1.0}, "K_lambda"),
        (TDEGains, {"H_bar": [-1.0] + [1.0] * 6}, "H_bar"),
        (TDEGains, {"beta": [0.0] * N}, "beta"),
        (TDEGains, {"beta": [True] * N}, "beta"),
        (TDEGains, {"K_lambda": [1.0] * 6 + [math.nan]}, "K_lambda"),
        (TDEGains, {"acceleration": "central"}, "acceleration"),
        (TDEASMCGains, {"phi0": [1.0] * 6 + [-1.0]}, "phi0"),
        (TDEASMCGains, {"eps": [0.1] * 8}, "eps"),
        (TDEASMCGains, {"delta": -0.001}, "delta"),
        (TDEASMCGains, {"delta": "small"}, "delta"),
        (TDEASMCGains, {"k0": [-1.0] * N}, "k0"),
        (TDEASMCGains, {"gain_set": "best"}, "gain_set"),
        (TDEASMCGains, {"gain_set": "tuned", "alpha_0": [1.0] * N}, "alpha_0"),
    ],
)
def test_gains_reject_bad_params(cls, params, key):
    with pytest.raises(ValueError, match=f"'{key}'"):
        cls.from_params(params)


def test_zero_is_a_valid_initial_gain():
    assert TDEASMCGains.from_params({"k0": [0.0] * N}).k0.sum() == 0.0


# --------------------------------------------------------------------------------- registry
def _context(params=None, **changes):
    initial = JointMeasurement(t=0.0, q=Q0, qd=QD0, qdd=np.zeros(N), names=COORD_NAMES)
    fields = dict(
        system="dual_arm",
        coord_names=COORD_NAMES,
        actuator_names=("base_torque", "tau_a1", "tau_a2", "tau_a3", "tau_b1", "tau_b2", "tau_b3"),
        control_dt=0.005,
        params=params or {},
        initial=initial,
        # A stand-in for the system's nominal effective inertia (SPD), for nominal_model.
        extra={"effective_inertia_nominal": np.diag([300.0, 250.0, 260.0, 240.0, 2.0, 1.3, 0.3])},
    )
    fields.update(changes)
    return ControllerContext(**fields)


@pytest.mark.parametrize(
    "name, params",
    [
        ("tde", {}),
        ("tde", {"acceleration": "exact", "T_d": 10.0}),
        ("tde_asmc", {}),
        ("tde_asmc", {"gain_set": "tuned", "T_d": 15.0, "delta": 0.002}),
    ],
)
def test_registry_builds_and_steps(name, params):
    assert name in controllers.available("dual_arm")
    c = controllers.make(name, _context(params))
    assert c.name == name
    # At the initial state on the initial reference: e = s = 0 and qdd_d(0) = 0, so tau = 0.
    tau = c.step(0.0, _context().initial)
    assert tau.shape == (N,)
    np.testing.assert_array_equal(tau, 0.0)
    rng = np.random.default_rng(7)
    for k in range(1, 4):
        t = k * 0.005
        m = JointMeasurement(t, Q0 + QD0 * t + 1e-3 * rng.standard_normal(N), QD0 + 1e-2 * rng.standard_normal(N),
                             qdd=np.zeros(N), names=COORD_NAMES)
        tau = c.step(t, m)
        assert tau.shape == (N,) and np.all(np.isfinite(tau)) and np.any(tau != 0.0)
    state = c.state()
    for key in ("e", "s", "q_d", "qd_d"):
        assert state[key].shape == (N,)
    if name == "tde_asmc":
        assert state["k"].shape == (N,) and state["sgn_delta"].shape == (N,)


@pytest.mark.parametrize("name", ["tde", "tde_asmc"])
def test_registry_rejects_bad_context(name):
    with pytest.raises(ValueError, match="'bogus'"):
        controllers.make(name, _context({"bogus": 1}))
    with pytest.raises(ValueError, match="T_d"):
        controllers.make(name, _context({"T_d": 0.0}))
    with pytest.raises(ValueError, match="coord_names"):
        controllers.make(name, _context(coord_names=tuple(reversed(COORD_NAMES))))
    with pytest.raises(ValueError, match="initial"):
        controllers.make(name, _context(initial=None))
    with pytest.raises(controllers.UnknownControllerError):
        controllers.make(name, _context(system="tsr"))


@pytest.mark.parametrize("name", ["tde", "tde_asmc"])
def test_gain_set_seed_is_the_former_name_of_paper(name):
    """``gain_set: seed`` (the former name, still accepted) gives the gains of ``gain_set:
    paper``; an unknown name's message lists the documented names."""
    paper = controllers.make(name, _context({"gain_set": "paper"})).gains
    seed = controllers.make(name, _context({"gain_set": "seed"})).gains
    assert paper.inertia_estimate == "diagonal"  # the printed set, not the tuned default
    for key in type(paper).keys():
        np.testing.assert_array_equal(getattr(seed, key), getattr(paper, key), err_msg=key)
    with pytest.raises(ValueError, match="'gain_set': expected one of 'paper', 'tuned', found 'printed'"):
        controllers.make(name, _context({"gain_set": "printed"}))


# ------------------------------------------------- the controller object: state, copies, errors
def _smooth_measurements(n_steps, L=0.005):
    """Smooth q, qd (qd = dq/dt) and qdd = dqd/dt, (t, JointMeasurement) per step."""
    i = np.arange(N)
    w, a, ph = 0.7 + 0.3 * i, 0.2 + 0.05 * i, 0.4 * i
    out = []
    for k in range(n_steps):
        t = k * L
        q = 0.3 * i - 1.0 + a * np.sin(w * t + ph)
        out.append((t, JointMeasurement(t, q, a * w * np.cos(w * t + ph), -a * w * w * np.sin(w * t + ph),
                                        COORD_NAMES)))
    return out


def _make_pair(name, **gains):
    cls, gcls = (TDEController, TDEGains) if name == "tde" else (TDEASMCController, TDEASMCGains)
    return cls, gcls(**gains)


@pytest.mark.parametrize("name", ["tde", "tde_asmc"])
def test_copies_continue_as_the_original(name):
    import copy
    import pickle

    seq = _smooth_measurements(60)
    cls, gains = _make_pair(name)
    a = cls(gains, QuinticRateDecay(seq[0][1].q, seq[0][1].qd, 1.0), 0.005)
    for t, m in seq[:30]:
        a.step(t, m)
    b, c = copy.deepcopy(a), pickle.loads(pickle.dumps(a))
    for t, m in seq[30:]:
        tau = a.step(t, m)
        np.testing.assert_array_equal(b.step(t, m), tau)
        np.testing.assert_array_equal(c.step(t, m), tau)
    for key, value in a.state().items():
        np.testing.assert_array_equal(b.state()[key], value)
        np.testing.assert_array_equal(c.state()[key], value)
    out = np.empty(N * len(a.log_keys))
    c.log_into(out)
    np.testing.assert_array_equal(out, np.concatenate([a.state()[k] for k in a.log_keys]))


def test_state_returns_independent_copies_and_log_into_follows_it():
    seq = _smooth_measurements(3)
    c = TDEASMCController(TDEASMCGains(), QuinticRateDecay(seq[0][1].q, seq[0][1].qd, 1.0), 0.005)
    for t, m in seq:
        c.step(t, m)
    st = c.state()
    assert list(st) == ["e", "e_dot", "s", "q_d", "qd_d", "qdd_d", "Gamma_hat", "qdd_prev", "k", "k_dot", "sgn_delta"]
    before = {k: v.copy() for k, v in st.items()}
    for v in st.values():
        v += 1.0
    for k, v in c.state().items():
        np.testing.assert_array_equal(v, before[k])
    out = np.empty(N * len(c.log_keys))
    c.log_into(out)
    np.testing.assert_array_equal(out, np.concatenate([before[k] for k in c.log_keys]))


class _QuinticInPython(QuinticRateDecay):
    """Not exactly QuinticRateDecay: the controller evaluates it through evaluate_into."""


class _EvaluateOnly:
    def __init__(self, inner):
        self.inner = inner

    def evaluate(self, t):
        return self.inner.evaluate(t)


@pytest.mark.parametrize("name", ["tde", "tde_asmc"])
def test_a_desired_motion_of_another_class_gives_the_same_commands(name):
    """The desired motion evaluated by its own evaluate / evaluate_into (any class) or inside
    the law (QuinticRateDecay): the same numbers, also past T_d."""
    seq = _smooth_measurements(200)
    q0, qd0 = seq[0][1].q, seq[0][1].qd
    cls, gains = _make_pair(name)
    ref = cls(gains, QuinticRateDecay(q0, qd0, 0.6), 0.005)
    others = [cls(gains, _QuinticInPython(q0, qd0, 0.6), 0.005),
              cls(gains, _EvaluateOnly(QuinticRateDecay(q0, qd0, 0.6)), 0.005)]
    for t, m in seq:
        tau = ref.step(t, m)
        for c in others:
            np.testing.assert_allclose(c.step(t, m), tau, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("acceleration", ["finite_difference", "exact"])
@pytest.mark.parametrize("name", ["tde", "tde_asmc"])
def test_a_rejected_step_changes_nothing(name, acceleration):
    """A wrong period, a missing or misshapen qdd (exact), misshapen q, a NaN or negative
    time: ValueError, and the controller goes on as if the step had not been tried."""
    seq = _smooth_measurements(4)
    L = 0.005
    q, qd, qdd = seq[1][1].q, seq[1][1].qd, seq[1][1].qdd
    bad = [(L * 0.6, JointMeasurement(L * 0.6, q, qd, qdd), "previous step"),
           (L, JointMeasurement(L, q[:6], qd[:6]), "shape"),
           (math.nan, JointMeasurement(math.nan, q, qd, qdd), "t: expected")]
    if acceleration == "exact":
        bad += [(L, JointMeasurement(L, q, qd, None), "measurement.qdd"),
                (L, JointMeasurement(L, q, qd, qdd[:3]), "measurement.qdd")]
    cls, gains = _make_pair(name, acceleration=acceleration)
    desired = QuinticRateDecay(seq[0][1].q, seq[0][1].qd, 1.0)
    a, b = cls(gains, desired, L), cls(gains, desired, L)
    with pytest.raises(ValueError, match="names"):
        a.step(0.0, JointMeasurement(0.0, q, qd, None, ("x",) * N))
    with pytest.raises(ValueError, match="time >= 0"):
        a.step(-L, JointMeasurement(-L, q, qd, qdd, COORD_NAMES))
    a.step(*seq[0]), b.step(*seq[0])
    for t, m, match in bad:
        with pytest.raises(ValueError, match=match):
            a.step(t, m)
    for t, m in seq[1:]:
        np.testing.assert_array_equal(a.step(t, m), b.step(t, m))
    for key, value in b.state().items():
        np.testing.assert_array_equal(a.state()[key], value)
