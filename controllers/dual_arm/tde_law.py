"""The TDE family's control law, once: one compiled (numba) step over two named records.

:class:`controllers.dual_arm.tde.TDEController` (and its TDE-ASMC subclass) calls :func:`tde_step`
once per control period. The law's numbers are named fields of two numpy structured
records (:func:`constants_dtype`, :func:`state_dtype`): the constants packed once from the
gains and the desired motion, and the state the law carries from step to step. The quintic
rate decay's coefficients (:func:`quintic_coefficients`), the boundary-layer signum and the
adaptive gain rate are here too, compiled, and are the only implementation: the desired
motion (:mod:`controllers.dual_arm.desired_motion`) and :mod:`controllers.dual_arm.tde_asmc` call them.
(Everything compiled sits in this one file: numba's on-disk cache only watches the file of
the function it compiles.)

Why compiled: the law is ~100 operations on 7-vectors, where numpy's per-call overhead
dominates; compiled, it is one call a control step (docs/decisions/0212-one-tde-law.md;
``python benchmarks/bench_controllers.py`` times it).
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["ERR_PERIOD", "ERR_TIME", "DESIRED_GIVEN", "DESIRED_QUINTIC", "DESIRED_BUDGETED",
           "constants_dtype", "state_dtype", "quintic_coefficients", "tde_step"]

#: |s_i| is floored at this (rad/s) in the 1/|s_i| branch of the adaptive law (eq. 12)
S_FLOOR = 1e-12

#: where the desired motion comes from: given (written into the state's q_d, qd_d, qdd_d
#: before the step), the QuinticRateDecay, or the BudgetedRateDecay (evaluated by the step)
DESIRED_GIVEN, DESIRED_QUINTIC, DESIRED_BUDGETED = 0, 1, 2

#: tde_step's return codes (0: a command was computed; the state is unchanged otherwise)
ERR_PERIOD = 1  # t is not the previous time + L
ERR_TIME = 2  # t < 0 (or NaN) for a quintic desired motion


def constants_dtype(n: int) -> np.dtype:
    """The law's constants: scalars, then one n-vector per gain, then the full H_bar."""
    scalars = [
        ("L", "f8"),            # control period, s
        ("inv_L", "f8"),        # 1/L
        ("dt_tol", "f8"),       # tolerance of the period check, s
        ("exact", "b1"),        # qdd(t-L) = measurement.qdd (else the backward difference)
        ("full_H", "b1"),       # H_bar is the matrix H (else the diagonal H_diag)
        ("asmc", "b1"),         # add the adaptive sliding-mode term (eq. 10-12)
        ("anti_windup", "b1"),  # no growth of k over a period whose command saturated
        ("desired", "i8"),      # DESIRED_*
        ("T_d", "f8"),          # detumble time (the fastest, for the budgeted one), s
        ("inv_T", "f8"),        # 1/T_d
        ("sigma_min", "f8"),    # T_d / T_max of the budgeted phase
        ("inv_delta", "f8"),    # 1/delta of sgn_delta
    ]
    vectors = ["K_lambda", "beta", "H_diag", "q0", "qd0", "eps", "phi_over_alpha", "minus_phi_alpha",
               "phi0_over_alpha0", "k_max", "inv_budget"]
    return np.dtype(scalars + [(v, "f8", (n,)) for v in vectors] + [("H", "f8", (n, n))], align=True)


#: the state vectors, in this order: first those a log records each step (TDE: the first
#: five; TDE-ASMC adds k), so that they are one contiguous span (TDEController.log_into)
STATE_VECTORS = ("e", "e_dot", "s", "q_d", "qd_d", "k", "qdd_d", "Gamma_hat", "qdd_prev", "k_dot",
                 "sgn_delta", "tau_prev", "tau_cmd", "qd_prev", "v", "switch", "H_x")


def state_dtype(n: int) -> np.dtype:
    """The law's state. ``tau_prev`` is tau(t-L) as applied (record_applied), ``tau_cmd`` the
    last command as computed; ``v``, ``switch`` and ``H_x`` are scratch. The budgeted phase:
    x, its rate factor sigma, the integral coefficient c_q (s) and the last c_qd."""
    scalars = [("has_history", "b1"), ("t_prev", "f8"), ("x", "f8"), ("sigma", "f8"), ("c_q", "f8"),
               ("c_qd_prev", "f8")]
    return np.dtype(scalars + [(v, "f8", (n,)) for v in STATE_VECTORS], align=True)


@numba.njit(cache=True)
def quintic_coefficients(t, T_d):  # pragma: no cover - compiled
    """(c_q, c_qd, c_qdd) of the quintic rate decay at ``t`` >= 0 (see QuinticRateDecay):
    q_d = q0 + c_q qd0, qd_d = c_qd qd0, qdd_d = c_qdd qd0."""
    if t >= T_d:
        return 0.5 * T_d, 0.0, 0.0
    x = t / T_d
    x2 = x * x
    x3 = x2 * x
    c_q = T_d * x * (1.0 + x3 * (-2.5 + x * (3.0 - x)))
    c_qd = 1.0 - x3 * (10.0 + x * (-15.0 + 6.0 * x))
    one_minus_x = 1.0 - x
    c_qdd = -30.0 * x2 * one_minus_x * one_minus_x / T_d
    return c_q, c_qd, c_qdd


@numba.njit(cache=True)
def sat_signum_into(s, inv_delta, out):  # pragma: no cover - compiled
    """Boundary-layer signum (eq. 11): sat(s_i / delta) into ``out`` (NaN stays NaN)."""
    for i in range(s.shape[0]):
        x = s[i] * inv_delta
        if x > 1.0:
            x = 1.0
        if x < -1.0:
            x = -1.0
        out[i] = x


@numba.njit(cache=True)
def gain_rate_into(k, s, eps, phi_over_alpha, minus_phi_alpha, phi0_over_alpha0, out):  # pragma: no cover
    """The adaptive law (eq. 12): dk_i/dt into ``out`` (see controllers.dual_arm.tde_asmc.adaptive_gain_rate)."""
    for i in range(s.shape[0]):
        a = abs(s[i])
        if k[i] <= 0.0:
            out[i] = phi0_over_alpha0[i] * a
        elif a < eps[i]:
            out[i] = minus_phi_alpha[i] / (a if a >= S_FLOOR else S_FLOOR)
        else:
            out[i] = phi_over_alpha[i] * a


@numba.njit(cache=True)
def tde_step(t, q, qd, qdd, constants, state):  # pragma: no cover - compiled
    """One step of the TDE law (eq. 5, 7, 8), plus the ASMC term (10-12) if ``c.asmc``.

    ``constants``, ``state``: one-element arrays of :func:`constants_dtype` /
    :func:`state_dtype`. Writes the command into ``state.tau_prev`` (and ``tau_cmd``).
    Returns 0, or an ``ERR_*`` code before any change of the state.
    """
    c, st = constants[0], state[0]
    n = q.shape[0]
    has_history = st.has_history
    if has_history and abs(t - st.t_prev - c.L) > c.dt_tol:
        return ERR_PERIOD
    if c.desired != DESIRED_GIVEN and not t >= 0.0:
        return ERR_TIME
    qdd_prev, tau_prev, tau_cmd = st.qdd_prev, st.tau_prev, st.tau_cmd
    if has_history:
        if c.exact:
            for i in range(n):
                qdd_prev[i] = qdd[i]
        else:
            for i in range(n):
                qdd_prev[i] = (qd[i] - st.qd_prev[i]) * c.inv_L
    else:
        for i in range(n):
            qdd_prev[i] = 0.0  # and tau_prev is 0 (reset)

    q_d, qd_d, qdd_d = st.q_d, st.qd_d, st.qdd_d
    if c.desired == DESIRED_BUDGETED:  # BudgetedRateDecay: the phase, slowed within the budget
        if has_history:
            # the phase over the period just ended, at the rate that acted over it
            x = st.x + st.sigma * c.L * c.inv_T
            if x > 1.0:
                x = 1.0
            st.x = x
            # slow down where the last command asked more than the budget (NaN ignored)
            r = 0.0
            for i in range(n):
                a = abs(tau_cmd[i]) * c.inv_budget[i]
                if a > r:
                    r = a
            if r > 1.0:
                sg = st.sigma / r
                if sg < c.sigma_min:
                    sg = c.sigma_min
                st.sigma = sg
        x = st.x
        x2 = x * x
        x3 = x2 * x
        c_qd = 1.0 - x3 * (10.0 + x * (-15.0 + 6.0 * x))
        one_minus_x = 1.0 - x
        c_qdd = -30.0 * x2 * one_minus_x * one_minus_x * (st.sigma * c.inv_T)
        c_q = st.c_q
        if has_history:  # q_d integrates qd_d (trapezoid over the period)
            c_q = c_q + 0.5 * (st.c_qd_prev + c_qd) * c.L
            st.c_q = c_q
        st.c_qd_prev = c_qd
        for i in range(n):
            q_d[i] = c.qd0[i] * c_q + c.q0[i]
            qd_d[i] = c.qd0[i] * c_qd
            qdd_d[i] = c.qd0[i] * c_qdd
    elif c.desired == DESIRED_QUINTIC:
        c_q, c_qd, c_qdd = quintic_coefficients(t, c.T_d)
        for i in range(n):
            q_d[i] = c.qd0[i] * c_q + c.q0[i]
            qd_d[i] = c.qd0[i] * c_qd
            qdd_d[i] = c.qd0[i] * c_qdd

    e, ed, s, v = st.e, st.e_dot, st.s, st.v
    K_lambda, beta = c.K_lambda, c.beta
    for i in range(n):
        e[i] = q_d[i] - q[i]
        ed[i] = qd_d[i] - qd[i]
        s[i] = K_lambda[i] * e[i] + ed[i]  # (5)
        v[i] = (K_lambda[i] * ed[i] + qdd_d[i]) + beta[i] * s[i]

    if c.asmc:  # + K_l sgn_delta(s), k adapted (10-12)
        k, kdot, switch = st.k, st.k_dot, st.switch
        saturated = False  # the last command was not applied as computed (record_applied)
        if has_history and c.anti_windup:
            for i in range(n):
                if tau_prev[i] != tau_cmd[i]:
                    saturated = True
        if has_history:  # advance k over the period just ended; projected onto [0, k_max]
            for i in range(n):
                kd = kdot[i]
                if saturated and kd > 0.0:  # anti-windup: no growth
                    kd = 0.0
                ki = k[i] + kd * c.L
                if ki < 0.0:
                    ki = 0.0
                if ki > c.k_max[i]:
                    ki = c.k_max[i]
                k[i] = ki
        sat_signum_into(s, c.inv_delta, st.sgn_delta)
        for i in range(n):
            switch[i] = k[i] * st.sgn_delta[i]
            v[i] += switch[i]
        gain_rate_into(k, s, c.eps, c.phi_over_alpha, c.minus_phi_alpha, c.phi0_over_alpha0, kdot)

    Gamma_hat, Hx = st.Gamma_hat, st.H_x
    if c.full_H:
        np.dot(c.H, qdd_prev, Hx)  # the BLAS product
        for i in range(n):
            Gamma_hat[i] = tau_prev[i] - Hx[i]  # (7)
        np.dot(c.H, v, Hx)
        for i in range(n):
            tau_prev[i] = Hx[i] + Gamma_hat[i]  # (8)
    else:
        H_diag = c.H_diag
        for i in range(n):
            Gamma_hat[i] = tau_prev[i] - H_diag[i] * qdd_prev[i]  # (7)
            tau_prev[i] = H_diag[i] * v[i] + Gamma_hat[i]  # (8)

    for i in range(n):
        st.qd_prev[i] = qd[i]
        tau_cmd[i] = tau_prev[i]
    st.t_prev = t
    st.has_history = True
    return 0
