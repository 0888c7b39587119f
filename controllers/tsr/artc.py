r"""Adaptive robust target capture control (ARTC), the chapter's controller (eq. 9.37-9.42, docs/model/tsr.md).

:class:`ARTCController` is :class:`controllers.tsr.tc.TCController` plus two terms:

.. math::

    Q &= Q_{TC} + \hat\rho + \eta                                            && (9.37) \\
    \hat\rho &= \hat\Theta^T \Phi(Y), \quad Y = (\xi, \dot\xi)               && (9.39, 9.40) \\
    \dot{\hat\Theta} &= F_\rho \Phi r^T - k_\rho F_\rho \|r\| \hat\Theta     && (9.41) \\
    \eta &= \eta_\delta \,\mathrm{sat}(r / \epsilon)\ \text{(per component)} && (9.42)

``F_rho = f I`` (a scalar f), ``|r|`` the Euclidean norm of r (mixed units, as in the chapter).
``Phi`` is :class:`controllers.tsr.rbf.RBFNetwork` (64 neurons on a grid by default).

**Integration of (9.41)** (explicit state ``Theta_hat``, (n, 3), 0 at reset): the command at
:math:`t_k` uses :math:`\hat\Theta_k`; then, with :math:`\Phi_k, r_k` held over the period
(zero-order hold), (9.41) is linear in :math:`\hat\Theta` and is integrated exactly:
:math:`\hat\Theta_{k+1} = e^{-cL}\hat\Theta_k + \frac{1 - e^{-cL}}{c} f \Phi_k r_k^T`,
:math:`c = k_\rho f \|r_k\|` (:math:`L f \Phi_k r_k^T` for c = 0). Stable for any L.

**Leakage bound** (holds for any plant): with F_rho = f I,
:math:`\frac{d}{dt}\tfrac12\|\hat\Theta\|_F^2 = f(r^T\hat\Theta^T\Phi - k_\rho\|r\|\,\|\hat\Theta\|_F^2)
\le f\|r\|\,\|\hat\Theta\|_F(\|\Phi\| - k_\rho\|\hat\Theta\|_F)`, negative whenever
:math:`\|\hat\Theta\|_F > \Phi_{sup}/k_\rho`. Hence
:math:`\|\hat\Theta(t)\|_F \le \max(\|\hat\Theta(0)\|_F, \Phi_{sup}/k_\rho)` (and
:math:`\|\hat\rho\| \le \Phi_{sup}^2/k_\rho`), with :math:`\Phi_{sup}` = ``rbf.phi_sup()``
(3.78 for the default network: 378 and 1428 N). The exact discrete update keeps it.

**Ultimate bound of r** (the chapter's Lyapunov argument, eq. 9.47-9.55, corrected). The chapter's
form is the symmetric form row-scaled by :math:`S = \mathrm{diag}(1, 1/l, 1)`, and only the
symmetric form has :math:`\dot M - 2N` skew (docs/derivations/reduced-tsr-model.md). Write the
plant as :math:`M_0\ddot\xi + N_0\dot\xi + G_0 + \rho = Q` (nominal model at the measured
state plus everything else, :math:`\rho`), and :math:`\rho = \Theta^{*T}\Phi + \delta` for
some ideal weights :math:`\Theta^*`. The error equation (9.38)
:math:`M_0\dot r = -(N_0 + K) r + \tilde\rho - \eta` times :math:`W = S^{-1} = \mathrm{diag}(1, l, 1)`
is :math:`M_{s0}\dot r = -(N_{s0} + WK) r + W(\tilde\rho - \eta)`. With l taken constant over
the argument (:math:`|\dot l|/l \approx 5\cdot 10^{-5}` 1/s in capture) and
:math:`V = \tfrac12 r^T M_{s0} r + \tfrac1{2f}\sum_j w_j |\tilde\theta_j|^2`
(columns :math:`\tilde\theta_j` of :math:`\Theta^* - \hat\Theta`; the chapter's V has no
:math:`w_j`, and then the adaptation term does not cancel for l != 1):

.. math::

    \dot V \le -\sum_j w_j K_j r_j^2 + k_\rho \|r\| B + C, \qquad
    B = \tfrac14 \sum_j w_j |\theta^*_j|^2, \quad
    C = \tfrac14 \sum_j w_j \eta_{\delta,j}\epsilon_j

using :math:`\tilde\theta_j^T\hat\theta_j \le |\tilde\theta_j|(|\theta^*_j| - |\tilde\theta_j|) \le |\theta^*_j|^2/4`
(9.52, 9.55) and, where :math:`|\delta_j| \le \eta_{\delta,j}`,
:math:`r_j(\delta_j - \eta_{\delta,j}\mathrm{sat}(r_j/\epsilon_j)) \le \eta_{\delta,j}\epsilon_j/4`
(the saturated robust term leaves this residual inside the boundary layer; the chapter's
(9.53) holds for the signum only). With :math:`\kappa = \min_j w_j K_j` (the chapter writes
:math:`K_{max}`; it must be the smallest gain), :math:`\dot V < 0` whenever

.. math::

    \|r\| > r_b = \frac{k_\rho B + \sqrt{k_\rho^2 B^2 + 4\kappa C}}{2\kappa}

(:func:`ultimate_bound`). The chapter's values: :math:`\kappa = 0.3`, :math:`C = 10^{-3}` at l = 198 m, so
:math:`r_b \ge 0.058` with K read literally (the :math:`k_\rho B` part is tiny); with K read per
unit mass (the factory's default, :func:`controllers.tsr.tc.build_parts`) :math:`\kappa = 0.78` and
:math:`r_b = 0.036`. Like the chapter's, this is the set
outside which V decreases; the level set of V that contains it (the strict ultimate bound) is
larger by the spread of :math:`M_{s0}` and the weight-error term.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from controllers import ControllerContext, register
from controllers.tsr.rbf import DEFAULT_SCALES, INPUT_NAMES, RBFNetwork
from controllers.tsr.tc import (
    TCController,
    TCGains,
    TCState,
    build_parts,
    initial_desired_state,
    scalar_field,
    vec3_field,
)

__all__ = ["ARTCController", "ARTCGains", "ARTCState", "adaptive_step", "rbf_from_gains", "ultimate_bound"]

RBF_LAYOUTS = ("grid", "random")


@dataclass(frozen=True, eq=False)
class ARTCGains(TCGains):
    """TC gains plus the robust term, adaptive law and RBF layout (docs/model/parameters.md reading of Table 9.1)."""

    eta_delta: np.ndarray = vec3_field((0.02, 0.02, 0.02), bound="nonnegative",
                                       doc="robust-term amplitude: N, N (Q_alpha / l), N m")
    epsilon: np.ndarray = vec3_field((0.001, 0.001, 0.001), doc="boundary layer of sat(r/eps): m/s, rad/s, rad/s")
    F_rho: float = scalar_field(0.01, doc="adaptation gain f, F_rho = f I")
    k_rho: float = scalar_field(0.01, bound="nonnegative", doc="leakage (e-modification) gain")
    rbf_centres: str = field(default="grid", metadata={"kind": "choice", "choices": RBF_LAYOUTS,
                                                       "doc": "grid: levels^6 on [-1, 1]^6; random: uniform, seeded"})
    rbf_levels: int = field(default=2, metadata={"kind": "integer", "lo": 1, "doc": "grid points per input"})
    rbf_neurons: int = field(default=64, metadata={"kind": "integer", "lo": 1, "doc": "neurons (random layout)"})
    rbf_seed: int = field(default=0, metadata={"kind": "integer", "lo": 0, "doc": "seed (random layout)"})
    rbf_sigma: float = scalar_field(2.0, doc="neuron width, normalised units")
    rbf_scale: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_SCALES),
                                  metadata={"kind": "vector", "n": 6, "names": INPUT_NAMES,
                                            "doc": "input scales S: m, rad, rad, m/s, rad/s, rad/s"})


def rbf_from_gains(gains: ARTCGains, offset) -> RBFNetwork:
    """The network of ``gains`` around the operating point ``offset`` (Y_0, (6,))."""
    if gains.rbf_centres == "grid":
        return RBFNetwork.grid(gains.rbf_levels, gains.rbf_sigma, offset, gains.rbf_scale)
    return RBFNetwork.random(gains.rbf_neurons, gains.rbf_seed, gains.rbf_sigma, offset, gains.rbf_scale)


def adaptive_step(Theta: np.ndarray, phi: np.ndarray, r, f: float, k_rho: float, L: float) -> None:
    """Advance ``Theta`` ((n, 3) float array, in place) over L seconds of (9.41) with ``phi``
    ((n,)) and ``r`` ((3,)) held (exact)."""
    if not (isinstance(Theta, np.ndarray) and Theta.dtype == np.float64 and Theta.ndim == 2
            and Theta.shape[1] == 3 and Theta.flags.writeable):
        raise ValueError("Theta: expected a writeable (n, 3) float64 array")
    phi = np.asarray(phi, dtype=float)
    if phi.shape != (Theta.shape[0],):
        raise ValueError(f"phi: expected shape ({Theta.shape[0]},), found {phi.shape}")
    r = np.asarray(r, dtype=float)
    if r.shape != (3,):
        raise ValueError(f"r: expected shape (3,), found {r.shape}")
    r0, r1, r2 = r.tolist()
    _adaptive_step(Theta, phi, r0, r1, r2, float(r @ r), float(f), float(k_rho), float(L))


@numba.njit(cache=True)
def _adaptive_step(Theta, phi, r0, r1, r2, rr, f, k_rho, L):  # pragma: no cover - jitted
    """:func:`adaptive_step` with ``rr = r . r`` (numba: docs/decisions/0232-compiled-rbf-and-adaptation.md)."""
    c = k_rho * f * math.sqrt(rr)
    cL = c * L
    decay, gain = 1.0, L
    if cL > 1e-12:
        decay = math.exp(-cL)
        gain = -math.expm1(-cL) / c
    gf = gain * f
    for i in range(Theta.shape[0]):
        p = phi[i] * gf
        Theta[i, 0] = Theta[i, 0] * decay + p * r0
        Theta[i, 1] = Theta[i, 1] * decay + p * r1
        Theta[i, 2] = Theta[i, 2] * decay + p * r2


def ultimate_bound(gains: ARTCGains, l: float, Theta_star=None) -> float:
    """``r_b`` of the module docstring for tether length ``l`` (m) and ideal weights
    ``Theta_star`` ((n, 3); None: B = 0)."""
    w = np.array((1.0, float(l), 1.0))
    kappa = float(np.min(w * gains.K))
    C = 0.25 * float(np.sum(w * gains.eta_delta * gains.epsilon))
    B = 0.0 if Theta_star is None else 0.25 * float(np.sum(w * np.sum(np.asarray(Theta_star) ** 2, axis=0)))
    kB = gains.k_rho * B
    return (kB + math.sqrt(kB * kB + 4.0 * kappa * C)) / (2.0 * kappa)


@dataclass
class ARTCState(TCState):
    """:class:`~controllers.tsr.tc.TCState` plus ARTC's terms of the last command."""

    rho_hat: np.ndarray = field(default_factory=lambda: np.zeros(3))  # Theta_hat^T Phi (9.39)
    eta: np.ndarray = field(default_factory=lambda: np.zeros(3))      # robust term (9.42)


class ARTCController(TCController):
    """TC + RBF uncertainty estimate + saturated robust term (see the module docstring).

    Args: as :class:`~controllers.tsr.tc.TCController`, plus ``rbf`` (:class:`RBFNetwork`).

    Attributes:
      Theta_hat: the adaptive weights, (n, 3), advanced in place every step (9.41).
      last: the last step's :class:`ARTCState`.
    """

    name = "artc"

    log_keys = TCController.log_keys + ("rho_hat", "Theta_hat_norm")
    _row_keys = log_keys

    def __init__(self, gains: ARTCGains, nominal, h, control_dt: float, rbf: RBFNetwork,
                 impedance=None, allocator=None):
        if not isinstance(gains, ARTCGains):
            raise TypeError(f"gains: expected ARTCGains, found {type(gains).__name__}")
        if not isinstance(rbf, RBFNetwork):
            raise TypeError(f"rbf: expected RBFNetwork, found {type(rbf).__name__}")
        self.rbf = rbf
        self.Theta_hat = np.zeros((rbf.n_neurons, 3))
        self._inv_eps = 1.0 / gains.epsilon
        super().__init__(gains, nominal, h, control_dt, impedance=impedance, allocator=allocator)

    def _new_state(self) -> ARTCState:
        return ARTCState()

    def reset(self) -> None:
        """TC reset; adaptive weights back to 0."""
        super().reset()
        self.Theta_hat.fill(0.0)

    def state(self) -> dict[str, Any]:
        """TC state plus rho_hat and eta of the last command and |Theta_hat|_F (after its update)."""
        out = super().state()
        out["rho_hat"] = self.last.rho_hat
        out["eta"] = self.last.eta
        th = self.Theta_hat.reshape(-1)  # np.linalg.norm's own computation, without its overhead
        out["Theta_hat_norm"] = math.sqrt(float(th.dot(th)))
        return out

    def log_into(self, out: np.ndarray) -> None:
        """TC's logged values, then rho_hat and |Theta_hat|_F (:attr:`log_keys` order)."""
        super().log_into(out)
        n, th = 3 * len(TCController._row_keys), self.Theta_hat.reshape(-1)
        out[n:n + 3] = self.last.rho_hat
        out[n + 3] = math.sqrt(float(th.dot(th)))  # (as state() computes it)

    def _add_terms(self, xi: np.ndarray, xid: np.ndarray, r: np.ndarray, Q: np.ndarray) -> None:
        g = self.gains
        phi = self.rbf.phi(xi, xid)  # (9.40)
        rho_hat = np.dot(phi, self.Theta_hat)  # (9.39)
        eta = []
        for rj, inv_e, amp in zip(r.tolist(), self._inv_eps.tolist(), g.eta_delta.tolist()):
            x = rj * inv_e  # sat(r / epsilon): NaN stays NaN
            eta.append(amp * (1.0 if x > 1.0 else -1.0 if x < -1.0 else x))
        eta = np.array(eta)  # (9.42)
        Q += rho_hat
        Q += eta
        self.last.rho_hat, self.last.eta = rho_hat, eta
        adaptive_step(self.Theta_hat, phi, r, g.F_rho, g.k_rho, self.control_dt)  # (9.41)


def operating_point(context: ControllerContext, nominal, h) -> np.ndarray:
    """``Y_0`` of the RBF input: the desired state at t = 0 (no contact) with zero rates."""
    return np.concatenate((initial_desired_state(context, nominal, h), np.zeros(3)))


@register("artc", systems=("tsr",), summary="adaptive robust target capture control, the chapter's law (eq. 9.37-9.42)")
def _make(context: ControllerContext) -> ARTCController:
    gains, nominal, h, impedance, allocator = build_parts(context, ARTCGains, "artc")
    rbf = rbf_from_gains(gains, operating_point(context, nominal, h))
    return ARTCController(gains, nominal, h, context.control_dt, rbf, impedance=impedance, allocator=allocator)
