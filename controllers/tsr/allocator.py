"""Allocation of a commanded generalised force to tether tension, thrust and torque (docs/model/tsr.md).

The capture laws command ``Q`` in the chapter's form (eq. 9.19), ``Q = (tau_l, tau_alpha / l,
tau_psi)``. The actuators: reel tension ``T >= 0`` (N, pulls the attachment point A toward
the platform), a thrust ``F = (F_x, F_y)`` at the gripper centroid in ORBITAL axes (N) and a
torque ``tau_z`` about z (N m). Their generalised force (``reduced_model.generalized_force``)::

    tau = J^T (F_x, F_y, tau_z) - (T, 0, 0),     J = d(x_b, y_b, psi) / d(l, alpha, psi)

``J`` has the rows ``(cos a, -l sin a, dx_b/dpsi)``, ``(sin a, l cos a, dy_b/dpsi)``,
``(0, 0, 1)`` (det J = l), so ``J^T w = tau + (T, 0, 0)`` is solved in closed form: the l and
alpha rows fix F (radial part ``F . e_r = tau_l + T``, across the tether ``F . e_a =
tau_alpha / l = Q_2``), the psi row then fixes ``tau_z``.

**Policy.** The tether can only pull, and a slack tether is useless (a chain tether must stay
taut to stay straight), so the tension never drops below ``T_min``::

    T = max(T_min, -tau_l)       (then clipped to T_max if given)

An inward demand (``tau_l < -T_min``) is met by the tether alone (no radial thrust); otherwise
``T = T_min`` and the radial thrust is ``tau_l + T_min >= 0`` (outward, cancelling the minimum
tension). Thrust does everything the tether cannot.

**Model.** ``J`` depends on ``d_b`` (through ``dx_b/dpsi``, ``dy_b/dpsi``: the thrust's moment
about A). The allocator only knows the NOMINAL ``d_b0``; on the real gripper the realised
``tau_psi`` differs by ``(dR/dpsi (d_b - d_b0)) . F``, part of the uncertainty the capture law
sees. ``allocate`` reproduces ``Q`` exactly (to rounding) for the model it is given.

**Limits** (default None = unlimited, as in the chapter): ``T_max`` (then the thrust takes the
rest of an inward demand, Q still exact), ``F_max`` on the norm of F (direction kept) and
``tau_max`` on ``|tau_z|``. A clipped F or tau_z no longer reproduces Q; :attr:`Allocator.saturated`
says which limit acted in the last call.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

import numpy as np

from controllers.params import gain_scalar, reject_unknown_keys
from tsrsim.systems.tsr import _reduced_model_generated as _gen
from tsrsim.systems.tsr.reduced_model import TSRParams, generalized_force

__all__ = ["ACTUATOR_NAMES", "Allocator", "AllocatorLimits"]

#: command order of a capture controller (docs/model/tsr.md)
ACTUATOR_NAMES = ("T", "F_x_O", "F_y_O", "tau_z")
#: default minimum tether tension, N (see AllocatorLimits)
DEFAULT_T_MIN = 1.0


@dataclass(frozen=True)
class AllocatorLimits:
    """Tension floor and optional actuator limits (N, N, N m; None = unlimited).

    ``T_min`` default 1 N: keeps the tether taut at no cost to the reduced model (the thrust
    cancels it). For a chain tether it sets the transverse wave speed ``sqrt(T / rho)``
    (10 m/s at rho = 0.01 kg/m: 20 s along 200 m); raise it if the chain must straighten faster.
    """

    T_min: float = DEFAULT_T_MIN
    T_max: float | None = None
    F_max: float | None = None
    tau_max: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "T_min", gain_scalar("T_min", self.T_min, "nonnegative"))
        for key in ("T_max", "F_max", "tau_max"):
            value = getattr(self, key)
            if value is not None:
                object.__setattr__(self, key, gain_scalar(key, value, "positive"))
        if self.T_max is not None and self.T_max < self.T_min:
            raise ValueError(f"'T_max': expected a number >= T_min = {self.T_min}, found {self.T_max!r}")

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "AllocatorLimits":
        """Limits from a params block (missing keys: defaults); ValueError names a bad key."""
        reject_unknown_keys(params, cls.keys())
        return cls(**params)


class Allocator:
    """``Q`` (the chapter's form) -> ``u = (T, F_x_O, F_y_O, tau_z)`` for the model ``params``.

    Args:
      params: the model the allocation is exact for (the controller's NOMINAL parameters).
      limits: :class:`AllocatorLimits`.

    Attributes:
      saturated: after each :meth:`allocate`, flags (T_max, F_max, tau_max): which limit acted.
    """

    def __init__(self, params: TSRParams, limits: AllocatorLimits | None = None):
        if not isinstance(params, TSRParams):
            raise TypeError(f"params: expected TSRParams, found {type(params).__name__}")
        self.params = params
        self.limits = limits if limits is not None else AllocatorLimits()
        if not isinstance(self.limits, AllocatorLimits):
            raise TypeError(f"limits: expected AllocatorLimits, found {type(self.limits).__name__}")
        self.saturated = np.zeros(3, dtype=bool)

    def allocate(self, xi, Q) -> np.ndarray:
        """The command u (a new (4,) array: N, N, N, N m) realising ``Q`` (N, N, N m) at ``xi``."""
        l = float(xi[0])
        if not l > 0.0:
            raise ValueError(f"xi: expected a tether length l > 0, found {l}")
        lim = self.limits
        tau_l, Q2, tau_p = float(Q[0]), float(Q[1]), float(Q[2])
        tau_a = l * Q2
        T = max(lim.T_min, -tau_l)
        sat_T = lim.T_max is not None and T > lim.T_max
        if sat_T:
            T = lim.T_max
        j00, j01, j02, j10, j11, j12, _, _, _ = _gen.centroid_jacobian(l, float(xi[1]), float(xi[2]),
                                                                      *self.params._args)
        # J^T w = tau + (T, 0, 0): the (l, alpha) rows involve F only (J[2, :2] = 0).
        b0, b1 = tau_l + T, tau_a
        det = j00 * j11 - j10 * j01  # = l
        Fx = (j11 * b0 - j10 * b1) / det
        Fy = (j00 * b1 - j01 * b0) / det
        sat_F = False
        if lim.F_max is not None:
            nF = math.hypot(Fx, Fy)
            if nF > lim.F_max:
                Fx, Fy, sat_F = Fx * lim.F_max / nF, Fy * lim.F_max / nF, True
        tz = tau_p - (j02 * Fx + j12 * Fy)
        sat_tau = lim.tau_max is not None and abs(tz) > lim.tau_max
        if sat_tau:
            tz = math.copysign(lim.tau_max, tz)
        self.saturated[:] = (sat_T, sat_F, sat_tau)
        return np.array((T, Fx, Fy, tz))

    def realised_Q(self, xi, u) -> np.ndarray:
        """The ``Q`` (the chapter's form) that the command ``u`` produces in the allocator's model."""
        tau = generalized_force(xi, self.params, (u[1], u[2]), u[3], u[0])
        tau[1] /= float(xi[0])
        return tau
