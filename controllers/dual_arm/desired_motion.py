"""Desired joint motion for the detumbling stage (docs/model/dual-arm.md, "Desired motion").

The paper gives no reference trajectory; ours stops every coordinate smoothly: each desired
rate decays from its initial value to zero over a detumble time ``T_d``.
"""
from __future__ import annotations

import math

import numpy as np

from controllers.dual_arm.tde_law import quintic_coefficients

__all__ = ["QUINTIC_PEAK_RATE", "BudgetedRateDecay", "QuinticRateDecay", "detumble_time_for_torques"]

#: max of the quintic smooth step's slope b'(x) = 30 x^2 (1 - x)^2 (at x = 1/2): the peak of
#: |qdd_d| is QUINTIC_PEAK_RATE |qd0| / T_d
QUINTIC_PEAK_RATE = 1.875


class QuinticRateDecay:
    r"""Desired motion whose rates decay from ``qd0`` to zero with a quintic smooth step.

    With :math:`x = t / T_d` and the quintic smooth step
    :math:`b(x) = 10x^3 - 15x^4 + 6x^5` (:math:`b(0)=0`, :math:`b(1)=1`, :math:`b'` and
    :math:`b''` zero at both ends), for :math:`0 \le t < T_d`:

    .. math::

        \dot q_d(t)  &= \dot q_0 \,(1 - b(x)) \\
        q_d(t)       &= q_0 + \dot q_0 T_d \, B(x), \quad
                        B(x) = \int_0^x (1 - b) = x - \tfrac52 x^4 + 3x^5 - x^6 \\
        \ddot q_d(t) &= -\dot q_0 \, b'(x) / T_d, \quad b'(x) = 30 x^2 (1 - x)^2

    and for :math:`t \ge T_d`: :math:`q_d = q_0 + \dot q_0 T_d / 2` (as :math:`B(1) = 1/2`),
    :math:`\dot q_d = \ddot q_d = 0`. Position, rate, acceleration (and jerk) are continuous
    at ``t = 0`` and ``t = T_d``.

    Args:
      q0: initial coordinates (rad), shape (n,).
      qd0: initial rates (rad/s), shape (n,).
      T_d: detumble time (s), > 0.
    """

    def __init__(self, q0, qd0, T_d: float):
        self.q0 = _vector("q0", q0)
        self.qd0 = _vector("qd0", qd0)
        if self.qd0.shape != self.q0.shape:
            raise ValueError(f"qd0: expected shape {self.q0.shape} (as q0), found {self.qd0.shape}")
        T_d = float(T_d)
        if not (math.isfinite(T_d) and T_d > 0.0):
            raise ValueError(f"T_d: expected a finite detumble time > 0 s, found {T_d!r}")
        self.T_d = T_d
        self.q_final = self.q0 + 0.5 * T_d * self.qd0
        self.q_final.setflags(write=False)

    def coefficients(self, t: float) -> tuple[float, float, float]:
        """Scalars (c_q, c_qd, c_qdd), with q_d = q0 + c_q qd0, qd_d = c_qd qd0, qdd_d = c_qdd qd0."""
        if not t >= 0.0:  # also rejects NaN
            raise ValueError(f"t: expected a time >= 0 s, found {t!r}")
        return quintic_coefficients(float(t), self.T_d)  # (the TDE law evaluates it so too)

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_d, qd_d, qdd_d) at time ``t`` (s, >= 0): rad, rad/s, rad/s^2, new arrays."""
        c_q, c_qd, c_qdd = self.coefficients(t)
        return self.q0 + c_q * self.qd0, c_qd * self.qd0, c_qdd * self.qd0

    def evaluate_into(self, t: float, q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> None:
        """As :meth:`evaluate`, writing into caller-owned arrays (no allocation per call)."""
        c_q, c_qd, c_qdd = self.coefficients(t)
        np.multiply(self.qd0, c_q, out=q_d)
        np.add(q_d, self.q0, out=q_d)
        np.multiply(self.qd0, c_qd, out=qd_d)
        np.multiply(self.qd0, c_qdd, out=qdd_d)


class BudgetedRateDecay(QuinticRateDecay):
    r"""The quintic rate decay on a phase that the controller slows down within a torque budget.

    :math:`\dot q_d = \dot q_0 (1 - b(x))`, :math:`\ddot q_d = -\dot q_0 b'(x)\,\sigma / T_d`,
    :math:`q_d = q_0 + \int \dot q_d` (trapezoid per control period), with the phase
    :math:`\dot x = \sigma / T_d` (x from 0 to 1) and :math:`\sigma` from 1 down to
    :math:`T_d / T_{max}`: after each control step whose command asked some actuator for more
    than its budget (r = max_i |tau_i| inv_budget_i > 1), sigma is divided by r (bounded
    below). So the reference is the docs/model/dual-arm.md quintic over ``T_d`` while the actuators can
    follow it, and it re-plans from what they are asked to do when they cannot, never
    slower than the static plan ``T_max``. Its state lives in the controller (evaluated by
    :func:`controllers.dual_arm.tde_law.tde_step`; not by itself).

    Args:
      q0, qd0: initial coordinates (rad) and rates (rad/s).
      T_d: the fastest detumble time (the requested one), s.
      T_max: the slowest (the feasible T_d of the torque limits), s, >= T_d.
      inv_budget: 1 / (budget x limit) per actuator (1/(N m); 0 where unlimited).
    """

    def __init__(self, q0, qd0, T_d: float, T_max: float, inv_budget):
        super().__init__(q0, qd0, T_d)
        T_max = float(T_max)
        if not (math.isfinite(T_max) and T_max >= self.T_d):
            raise ValueError(f"T_max: expected a finite time >= T_d = {self.T_d!r} s, found {T_max!r}")
        self.T_max = T_max
        inv = np.array(inv_budget, dtype=float)
        if inv.ndim != 1 or not np.all(np.isfinite(inv) & (inv >= 0.0)):
            raise ValueError(f"inv_budget: expected a 1-D array of finite numbers >= 0, found {inv_budget!r}")
        inv.setflags(write=False)
        self.inv_budget = inv

    def evaluate(self, t: float):
        raise TypeError("BudgetedRateDecay depends on the commands: the TDE controller evaluates it")

    evaluate_into = None  # (the TDE law evaluates it)


def _vector(key: str, value) -> np.ndarray:
    arr = np.array(value, dtype=float)  # a copy: later changes to the caller's array do not leak in
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise ValueError(f"{key}: expected a 1-D array of finite numbers, found {value!r}")
    arr.setflags(write=False)
    return arr


def detumble_time_for_torques(p0, limit, budget: float = 1.0, peak_rate: float = QUINTIC_PEAK_RATE):
    r"""The shortest detumble time whose rate decay the torque limits can drive; (T, axis).

    The desired rates all decay with one profile, :math:`\dot q_d = \dot q_0 (1 - b(t/T))`,
    so the generalized momenta :math:`p = M \dot q` of a motion that follows them change at
    about :math:`p_0 \, b'(x) / T` (exactly so for the base attitude, a cyclic coordinate
    whose :math:`p` is the compound system's angular momentum: :math:`\dot L = \tau_b`; for a
    joint :math:`\dot p_i = \tau_i + \partial T / \partial q_i`, and the last term is not
    counted). Axis i's peak demand :math:`\text{peak\_rate}\,|p_{0,i}| / T` stays within
    ``budget`` x its limit for :math:`T \ge \text{peak\_rate}\,|p_{0,i}| / (\text{budget}\,
    \tau_{i,max})`. With ``peak_rate = 1`` this is the bang-bang bound :math:`|p_{0,i}| /
    \tau_{i,max}` of any profile (strict for the base, an estimate for the joints).

    Args:
      p0: initial generalized momenta, one per controlled coordinate (N m s).
      limit: torque limit per coordinate (N m; ``inf`` where unlimited).
      budget: fraction of each limit the planned peak may use, in (0, 1].
      peak_rate: the profile's largest b'.
    Returns:
      (T in s, index of the axis that sets it), (0.0, None) if no limit is finite.
    """
    p0 = np.abs(np.asarray(p0, dtype=float))
    limit = np.asarray(limit, dtype=float)
    if p0.shape != limit.shape:
        raise ValueError(f"limit: expected shape {p0.shape} (as p0), found {limit.shape}")
    finite = np.isfinite(limit)
    if not finite.any():
        return 0.0, None
    T = np.zeros_like(p0)
    T[finite] = peak_rate * p0[finite] / (budget * limit[finite])
    i = int(np.argmax(T))
    return float(T[i]), i
