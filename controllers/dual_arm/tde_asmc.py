"""TDE + adaptive sliding-mode control, the paper's controller (the paper, eq. 10-12, docs/model/dual-arm.md).

The TDE part is :class:`controllers.dual_arm.tde.TDEController`; this module adds the switching term
``H_bar K_l(t) sgn_delta(s)`` with its adaptive gains.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Mapping

import numpy as np

from controllers import ControllerContext, register
from controllers.dual_arm import tde_law as law
from controllers.dual_arm.tde import (
    N_COORDS,
    SEED_BETA,
    SEED_H_BAR,
    SEED_K_LAMBDA,
    TUNED_INERTIA,
    DEFAULT_GAIN_SET,
    DESIRED_KEYS,
    TDEController,
    TDEGains,
    acted_gains,
    scalar_field,
    vector_field,
    check_dual_arm_context,
    desired_from_context,
    gain_set_values,
    gain_vector,
    inertia_matrix_from_context,
    plan_detumble,
    pop_desired_params,
    reject_unknown_keys,
)

__all__ = [
    "GAIN_SETS",
    "TDEASMCController",
    "TDEASMCGains",
    "adaptive_gain_rate",
    "k_max_for_limits",
    "sat_signum",
]

# The paper's section 5.1 as read in docs/model/dual-arm.md (axis order base_theta, a1, a2, a3, b1, b2, b3).
SEED_DELTA = 0.001  # boundary-layer width, rad/s
SEED_EPS = (0.12,) + (0.08,) * 6  # band of the adaptive law, rad/s
SEED_PHI = (1.004,) + (360.0,) * 3 + (300.0,) * 3  # while k > 0
SEED_ALPHA = (0.005,) + (30.5,) * 6  # while k > 0
SEED_PHI0 = (1.004,) + (0.001,) * 3 + (0.005,) * 3  # at k = 0
SEED_ALPHA0 = (0.005,) + (0.005,) * 3 + (0.001,) * 3  # at k = 0

#: Named parameter sets (same keys as TDEASMCGains): "paper" and "tuned" ("seed", the former name
#: of "paper", is accepted too: tde.GAIN_SET_ALIASES). Explicit params override a set's values.
GAIN_SETS: dict[str, dict[str, Any]] = {
    "paper": {
        "H_bar": SEED_H_BAR,
        "K_lambda": SEED_K_LAMBDA,
        "beta": SEED_BETA,
        "delta": SEED_DELTA,
        "eps": SEED_EPS,
        "phi": SEED_PHI,
        "alpha": SEED_ALPHA,
        "phi0": SEED_PHI0,
        "alpha0": SEED_ALPHA0,
    },
}
# "tuned" = the "paper" set with the entries changed after running the MuJoCo plant (docs/model/dual-arm.md:
# keep both sets; docs/decisions/0017-tde-inertia-estimate.md says why). The paper's diagonal H_bar violates the TDE
# stability condition ||I - M^-1 H_bar|| < 1 in our geometry (2.12 at the grasp: arm b's
# H_bar = 0.36 exceeds twice its smallest effective inertia, 0.115 kg m^2), and the loop
# diverges within 0.15 s. The tuned estimate is a constant full matrix: 0.05 x the robot's
# effective inertia with the NOMINAL target at the grasp configuration (the same matrix for
# cases A-E, which the controller is not told). Every other gain is the paper's.
_TUNED_OVERRIDES: dict[str, Any] = dict(TUNED_INERTIA)
GAIN_SETS["tuned"] = {**GAIN_SETS["paper"], **_TUNED_OVERRIDES}

# |s_i| is floored at S_FLOOR = 1e-12 rad/s (controllers.dual_arm.tde_law) in the 1/|s_i| branch so
# that the rate stays finite; any rate below -k_i/L empties the gain within one period, so the
# floor changes nothing else.


@dataclass(frozen=True, eq=False)
class TDEASMCGains(TDEGains):
    """TDE gains plus the switching and adaptive-law parameters; defaults = the "paper" set."""

    delta: float = scalar_field(SEED_DELTA, doc="boundary-layer width of sgn_delta, rad/s")
    eps: np.ndarray = vector_field(SEED_EPS, doc="adaptive-law band: k grows while |s| >= eps, rad/s")
    phi: np.ndarray = vector_field(SEED_PHI, doc="adaptation gain while k > 0")
    alpha: np.ndarray = vector_field(SEED_ALPHA, doc="adaptation scale while k > 0, rad/s")
    phi0: np.ndarray = vector_field(SEED_PHI0, doc="adaptation gain at k = 0")
    alpha0: np.ndarray = vector_field(SEED_ALPHA0, doc="adaptation scale at k = 0, rad/s")
    k0: np.ndarray = vector_field((0.0,) * N_COORDS, bound="nonnegative", doc="initial switching gains, rad/s^2")
    k_max: np.ndarray | None = field(default=None, metadata={
        "kind": "k_max", "doc": "upper bound of each switching gain, rad/s^2 (k is projected onto [0, k_max]); "
                                "null: tau_max_i / H_bar_ii from the torque limits (unbounded where unlimited)"})
    anti_windup: bool = field(default=True, metadata={
        "kind": "flag", "doc": "no growth of the switching gains over a control period whose command the "
                               "actuators saturated (the applied torque, record_applied, differs from the command)"})

    def __post_init__(self):
        super().__post_init__()
        if self.k_max is not None:  # N_COORDS numbers >= 0; +inf allowed (no bound on that axis)
            k_max = np.array(self.k_max, dtype=float) if not _bad_k_max(self.k_max) else None
            if k_max is None or k_max.shape != (N_COORDS,) or np.isnan(k_max).any() or (k_max < 0.0).any():
                gain_vector("k_max", self.k_max, "nonnegative")  # raises naming k_max
                raise ValueError(f"'k_max': expected a list of {N_COORDS} numbers >= 0, found {self.k_max!r}")
            k_max.setflags(write=False)
            object.__setattr__(self, "k_max", k_max)

    @classmethod
    def from_params(cls, params: Mapping[str, Any]):
        """Gains from ``params``: ``gain_set`` ("paper" | "tuned", default "tuned"; "seed", the
        former name of "paper", is accepted too) picks the base values, every other key
        overrides that set's value. ValueError names bad keys."""
        params = dict(params)
        base = gain_set_values(params.pop("gain_set", DEFAULT_GAIN_SET), GAIN_SETS)
        reject_unknown_keys(params, cls.keys() + ("gain_set",))
        return super().from_params({**base, **params})

    # Constant products of the adaptive law (cached on the frozen instance).
    @cached_property
    def _phi_over_alpha(self) -> np.ndarray:
        return self.phi / self.alpha

    @cached_property
    def _minus_phi_alpha(self) -> np.ndarray:
        return -self.phi * self.alpha

    @cached_property
    def _phi0_over_alpha0(self) -> np.ndarray:
        return self.phi0 / self.alpha0


def _bad_k_max(value) -> bool:
    """Strings, booleans or anything numpy cannot read as floats."""
    if isinstance(value, (str, bytes, bool)):
        return True
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        return True
    return arr.ndim != 1 or any(isinstance(v, (bool, np.bool_)) for v in np.ravel(np.asarray(value, dtype=object)))


def k_max_for_limits(H_bar: np.ndarray, limit) -> np.ndarray:
    """The switching-gain bound at which the switching term alone asks an axis for its
    actuator's limit: tau_max_i / H_bar_ii (H_bar diagonal or the full matrix); inf where
    unlimited (or no ``limit``)."""
    h = np.diag(H_bar) if np.ndim(H_bar) == 2 else np.asarray(H_bar, dtype=float)
    if limit is None:
        return np.full(h.shape, np.inf)
    return np.asarray(limit, dtype=float) / h


def sat_signum(s: np.ndarray, delta: float, out: np.ndarray | None = None) -> np.ndarray:
    """Boundary-layer signum (the paper, eq. 11, as read in docs/model/dual-arm.md): sat(s_i / delta), in [-1, 1]
    (:func:`controllers.dual_arm.tde_law.sat_signum_into`, the law's own)."""
    s = np.ascontiguousarray(s, dtype=float)
    out = np.empty_like(s) if out is None else out
    law.sat_signum_into(s, 1.0 / delta, out)
    return out


def adaptive_gain_rate(k: np.ndarray, s: np.ndarray, gains: TDEASMCGains, out: np.ndarray | None = None) -> np.ndarray:
    r"""The adaptive law (the paper's eq. 12 as read in docs/model/dual-arm.md): dk_i/dt per axis.

    .. math::

        \theta_i = \operatorname{sign}(|s_i| - \varepsilon_i)\ (+1 \text{ at } |s_i| = \varepsilon_i),
        \qquad
        \dot k_i = \begin{cases}
            \varphi_i\,(|s_i|/\alpha_i)^{\theta_i}\,\theta_i & k_i > 0 \\
            \varphi_{0,i}\,|s_i| / \alpha_{0,i} & k_i = 0
        \end{cases}

    i.e. for k_i > 0: ``+phi |s|/alpha`` outside the band (|s_i| >= eps_i), ``-phi alpha/|s|``
    inside; at k_i = 0 (``k_i <= 0`` is read as 0): ``+phi0 |s|/alpha0`` (never negative).
    theta is per axis (docs/model/dual-arm.md), not the paper's infinity norm of s. In the ``1/|s|`` branch
    |s_i| is floored at 1e-12 rad/s to keep the rate finite.

    Args:
      k: current switching gains (rad/s^2), shape (n,).
      s: sliding variables (rad/s), shape (n,).
      gains: eps, phi, alpha, phi0, alpha0.
      out: optional array for the result (not ``k`` or ``s`` themselves).
    Returns:
      dk/dt (rad/s^3), shape (n,).
    """
    k, s = np.ascontiguousarray(k, dtype=float), np.ascontiguousarray(s, dtype=float)
    out = np.empty_like(s) if out is None else out
    law.gain_rate_into(k, s, gains.eps, gains._phi_over_alpha, gains._minus_phi_alpha,
                       gains._phi0_over_alpha0, out)  # the law's own (controllers.dual_arm.tde_law)
    return out


class TDEASMCController(TDEController):
    r"""TDE + adaptive sliding mode (the paper, eq. 10-12, docs/model/dual-arm.md).

    .. math::

        \tau(t) = \tau(t-L) - \bar H \ddot q(t-L)
                  + \bar H\,\big(\ddot q_d + K_\lambda \dot e + \beta s
                  + K_l(t)\,\mathrm{sgn}_\delta(s)\big)                           && (10) \\
        \mathrm{sgn}_\delta(s_i) = \mathrm{sat}(s_i/\delta)                      && (11)

    with :math:`K_l = \mathrm{diag}(k_1..k_7)` adapted by :func:`adaptive_gain_rate` (12).
    Everything of :class:`~controllers.dual_arm.tde.TDEController` holds (e, s, the pairing of
    tau(t-L) with qdd(t-L), the first step).

    **Gain integration** (explicit state ``k``, starting at ``k0``, default 0): the command at
    :math:`t_j` uses :math:`k_j`; the rate :math:`\dot k_j` = eq. (12) at :math:`(k_j, s_j)`;
    at the next step :math:`k_{j+1} = \min(\max(k_j + L\,\dot k_j,\ 0),\ k_{max})`
    (explicit Euler over one control period, then projected onto [0, k_max]; a clipped gain
    is exactly 0, so its next rate uses the k = 0 rule).

    **Anti-windup** (beyond the paper, for saturated actuators): if the torque applied over
    the period just ended (what :meth:`record_applied` reported) differs from the command
    :math:`\tau_j` on any axis, no gain grows over it (:math:`\dot k_j` is replaced by
    :math:`\min(\dot k_j, 0)`; every axis, as the full-matrix H_bar couples them). Without
    saturation both are the same floats and the law is the paper's. ``k_max`` (default from
    the torque limits, :func:`k_max_for_limits`; inf where unlimited) bounds each gain.
    """

    name = "tde_asmc"

    def __init__(self, gains: TDEASMCGains, desired, control_dt: float, n: int = N_COORDS,
                 H_matrix: np.ndarray | None = None):
        if not isinstance(gains, TDEASMCGains):
            raise TypeError(f"gains: expected TDEASMCGains, found {type(gains).__name__}")
        super().__init__(gains, desired, control_dt, n, H_matrix=H_matrix)

    #: state(): the TDE state plus k (the gains used in the last command), k_dot and sgn_delta(s)
    _state_keys = TDEController._state_keys + ("k", "k_dot", "sgn_delta")
    log_keys = TDEController.log_keys + ("k",)

    def _pack_gains(self, c) -> None:
        g = self.gains
        c["asmc"] = True
        c["inv_delta"] = 1.0 / g.delta
        c["anti_windup"] = g.anti_windup
        c["k_max"] = np.inf if g.k_max is None else g.k_max
        c["eps"], c["phi_over_alpha"], c["minus_phi_alpha"], c["phi0_over_alpha0"] = (
            g.eps, g._phi_over_alpha, g._minus_phi_alpha, g._phi0_over_alpha0)

    def reset(self) -> None:
        """Forget the TDE history; switching gains back to ``k0``."""
        super().reset()  # (zeroes k_dot and sgn_delta too)
        self.law_state[0]["k"] = self.gains.k0


@register("tde_asmc", systems=("dual_arm",), summary="TDE + adaptive sliding mode, the paper's law (eq. 10-12)")
def _make(context: ControllerContext) -> TDEASMCController:
    check_dual_arm_context(context, "tde_asmc")
    params = dict(context.params or {})
    reject_unknown_keys(params, TDEASMCGains.keys() + ("gain_set",) + DESIRED_KEYS)
    T_d, fit, budget = pop_desired_params(params)
    gains = TDEASMCGains.from_params(params)
    H = inertia_matrix_from_context(context, gains)
    plan = plan_detumble(context, "tde_asmc", T_d, fit, budget)
    k_max = gains.k_max
    if k_max is None:
        k_max = k_max_for_limits(gains.H_bar if H is None else H, context.extra.get("torque_limit"))
    return TDEASMCController(acted_gains(gains, H, plan, k_max=k_max), desired_from_context(context, T_d, plan, budget),
                             context.control_dt, N_COORDS, H_matrix=H)
