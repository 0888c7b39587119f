r"""Target capture control (TC) of the tethered space robot, the seed's baseline (SPEC 1.4).

Also the parts every TSR capture law shares (:class:`TCController` is the base of
:class:`controllers.artc.ARTCController`): gains validation, nominal model from the context,
the impedance + reference + allocation pipeline.

Per control period, from a :class:`~controllers.base.TSRMeasurement` ``m``:

1. PBIC (eq. 9.28-9.30, :mod:`controllers.impedance`): ``x_d = x_r + sum_i e_i`` with
   ``x_r = (handle x, handle y, psi_t)``, and the same for the first two derivatives;
2. desired TSR state (eq. 9.43-9.46, :mod:`controllers.tsr_reference`):
   ``(xi_d, xi_d', xi_d'')`` from ``x_d`` with the nominal ``d_b0`` and ``h``;
3. errors (9.33-9.34) ``e = xi_d - xi`` (alpha and psi entries wrapped to (-pi, pi]),
   ``r = e' + Lambda e``;
4. the law, with the nominal model in the seed's form (``reduced_model.seed_form`` at the
   measured state: ``M0 = M(xi; p0)``, ``N0 = N(xi, xi'; p0)``, ``G0 = G(xi; p0)``):

   .. math::

       Q = K r + M_0(\ddot\xi_d + \Lambda\dot e) + N_0(\dot\xi_d + \Lambda e) + G_0

   ``Q = (Q_l, Q_alpha / l, Q_psi)`` (N, N, N m); subclasses add terms (:meth:`_add_terms`);
5. allocation (:mod:`controllers.allocator`, nominal model): ``u = (T, F_x_O, F_y_O, tau_z)``.

With a perfect model the closed loop is ``M r' + (N + K) r = 0`` (seed form): r decays at
about ``K_j / M_jj``, i.e. ``0.3 / 25`` (l), ``4.5 / (25 l)`` (alpha: 1e-3 1/s at 200 m) and
``0.3 / 2.6`` (psi) per second with the seed's gains. The alpha loop is therefore mainly a
damper on alpha' (``M0 Lambda e'``), with a very weak stiffness ``K_2 Lambda_2 = 2.25 N/rad``
on ``Q_alpha / l``; see docs/decisions.md, "TSR capture control".

``step`` must be called once per control period (the impedance filters are discretised for
it): consecutive times differ by ``control_dt`` (checked, relative tolerance 1e-6).
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numpy as np

from controllers import ControllerContext, register
from controllers.allocator import ACTUATOR_NAMES, Allocator, AllocatorLimits
from controllers.base import TSRMeasurement
from controllers.impedance import N_PLACES, ImpedanceFilter, ImpedanceGains, vector3
from controllers.tde import gain_scalar, reject_unknown_keys
from controllers.tsr_reference import capture_pose, reference
from tsrsim.tsr.reduced_model import TSRParams, seed_form

__all__ = [
    "COORD_NAMES",
    "DEFAULT_H",
    "DEFAULT_NOMINAL",
    "TCController",
    "TCGains",
    "check_tsr_context",
    "nominal_from_context",
    "validated_fields",
]

#: controlled coordinates of the TSR, in measurement (and gain) order
COORD_NAMES = ("l", "alpha", "psi")
#: nominal gripper model the controller uses (SPEC 1.2), overridden by context.extra["nominal"]
DEFAULT_NOMINAL = {"m": 25.0, "I_z": 0.36, "d_b": (0.0, 0.30), "rho": 0.01, "w": 0.001033}
#: capture-area centre in body axes, m (SPEC 1.1), overridden by context.extra["h"]
DEFAULT_H = (0.0, 0.45)

_TWO_PI = 2.0 * math.pi


# ----------------------------------------------------------------------------- validation
def vec3_field(default, bound: str = "positive", doc: str = ""):
    """A gain with one entry per coordinate (l, alpha, psi)."""
    return field(default_factory=lambda: np.array(default, dtype=float),
                 metadata={"kind": "vec3", "bound": bound, "doc": doc})


def scalar_field(default: float, bound: str = "positive", doc: str = ""):
    return field(default=default, metadata={"kind": "scalar", "bound": bound, "doc": doc})


def validated_fields(obj) -> None:
    """Validate and normalise the fields of a frozen gains dataclass from their metadata.

    Kinds: ``vec3`` (3 numbers per coordinate, or one), ``scalar``, ``integer`` (``>= lo``),
    ``choice`` (one of ``choices``), ``vector`` (``n`` numbers > 0). ValueError names the key.
    """
    for f in fields(obj):
        kind = f.metadata.get("kind")
        value = getattr(obj, f.name)
        if kind == "vec3":
            value = vector3(f.name, value, COORD_NAMES, f.metadata["bound"])
        elif kind == "scalar":
            value = gain_scalar(f.name, value, f.metadata["bound"])
        elif kind == "integer":
            lo = f.metadata["lo"]
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < lo:
                raise ValueError(f"{f.name!r}: expected an integer >= {lo}, found {value!r}")
            value = int(value)
        elif kind == "choice":
            if value not in f.metadata["choices"]:
                raise ValueError(f"{f.name!r}: expected one of "
                                 f"{', '.join(map(repr, f.metadata['choices']))}, found {value!r}")
        elif kind == "vector":
            n, names = f.metadata["n"], f.metadata["names"]
            expected = f"{n} finite numbers > 0 (one per {', '.join(names)})"
            if isinstance(value, (str, bytes, bool)):
                raise ValueError(f"{f.name!r}: expected {expected}, found {value!r}")
            try:
                arr = np.array(value, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"{f.name!r}: expected {expected}, found {value!r}") from None
            if arr.shape != (n,) or not (np.isfinite(arr).all() and (arr > 0).all()):
                raise ValueError(f"{f.name!r}: expected {expected}, found {value!r}")
            arr.setflags(write=False)
            value = arr
        object.__setattr__(obj, f.name, value)


# ---------------------------------------------------------------------------------- gains
@dataclass(frozen=True, eq=False)
class TCGains:
    """Inner-loop gains of TC (SPEC 1.2 = seed Table 9.1), per coordinate (l, alpha, psi).

    ``K`` acts on the seed-form ``Q`` (its alpha entry is ``Q_alpha / l``, in N).
    """

    Lambda: np.ndarray = vec3_field((2.0, 0.5, 1.0), doc="error-function slope, 1/s")
    K: np.ndarray = vec3_field((0.3, 4.5, 0.3), doc="feedback gain on r: N s/m, N s/rad, N m s/rad")

    def __post_init__(self):
        validated_fields(self)

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        """The parameter keys :meth:`from_params` accepts."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_params(cls, params: Mapping[str, Any]):
        """Gains from a params block (missing keys: defaults); ValueError names a bad key."""
        reject_unknown_keys(params, cls.keys())
        return cls(**params)


# ------------------------------------------------------------------------------ controller
class TCController:
    """TC capture law (see the module docstring): ``step(t, m) -> u = (T, F_x_O, F_y_O, tau_z)``.

    Args:
      gains: :class:`TCGains` (or a subclass).
      nominal: the controller's model of the gripper and tether (:class:`TSRParams`).
      h: capture-area centre in body axes, m.
      control_dt: control period, s.
      impedance: the PBIC filters (default: :class:`ImpedanceGains` defaults at control_dt).
      allocator: the allocation (default: exact for ``nominal``, :class:`AllocatorLimits` defaults).
    """

    name = "tc"

    #: the part of :meth:`state` logged every control step (the rest is for inspection)
    log_keys = ("xi_d", "e", "r", "Q")

    def __init__(self, gains: TCGains, nominal: TSRParams, h, control_dt: float,
                 impedance: ImpedanceFilter | None = None, allocator: Allocator | None = None):
        if not isinstance(gains, TCGains):
            raise TypeError(f"gains: expected TCGains, found {type(gains).__name__}")
        if not isinstance(nominal, TSRParams):
            raise TypeError(f"nominal: expected TSRParams, found {type(nominal).__name__}")
        L = float(control_dt)
        if not (math.isfinite(L) and L > 0.0):
            raise ValueError(f"control_dt: expected a finite control period > 0 s, found {control_dt!r}")
        h = np.array(h, dtype=float)
        if h.shape != (2,) or not np.isfinite(h).all():
            raise ValueError(f"h: expected 2 finite numbers (body x, y), m, found {h!r}")
        self.gains = gains
        self.nominal = nominal
        self.h = h
        self.d_b0 = np.array(nominal.d_b)
        self.control_dt = L
        self.impedance = impedance if impedance is not None else ImpedanceFilter(ImpedanceGains(), L)
        if abs(self.impedance.control_dt - L) > 1e-12 * L:
            raise ValueError(f"impedance: discretised for {self.impedance.control_dt} s, "
                             f"expected control_dt = {L} s")
        self.allocator = allocator if allocator is not None else Allocator(nominal)
        self._Lambda, self._K = gains.Lambda, gains.K
        self._dt_tol = 1e-6 * L
        # last step's values (read by state()); working arrays reused every step
        self._x_d = np.zeros(3)
        self._xi_d, self._xid_d, self._xidd_d = np.zeros(3), np.zeros(3), np.zeros(3)
        self._e, self._ed, self._r = np.zeros(3), np.zeros(3), np.zeros(3)
        self._Q, self._u = np.zeros(3), np.zeros(4)
        self._t_prev = math.nan
        self._has_history = False
        self.reset()

    # -------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Impedance filters to rest; forget the last step (the next may be at any time)."""
        self.impedance.reset()
        self._t_prev = math.nan
        self._has_history = False
        for a in (self._x_d, self._xi_d, self._xid_d, self._xidd_d, self._e, self._ed, self._r,
                  self._Q, self._u):
            a.fill(0.0)

    def state(self) -> dict[str, np.ndarray]:
        """Copies of the last step's desired pose and state, errors, Q, u and the impedance sum."""
        E, _, _ = self.impedance.sums()
        return {
            "x_d": self._x_d.copy(),
            "xi_d": self._xi_d.copy(),
            "xid_d": self._xid_d.copy(),
            "xidd_d": self._xidd_d.copy(),
            "e": self._e.copy(),
            "e_dot": self._ed.copy(),
            "r": self._r.copy(),
            "Q": self._Q.copy(),
            "u": self._u.copy(),
            "E_impedance": E.copy(),
            "saturated": self.allocator.saturated.astype(float),
        }

    # --------------------------------------------------------------------------- law
    def step(self, t: float, m: TSRMeasurement) -> np.ndarray:
        """The command ``u = (T, F_x_O, F_y_O, tau_z)`` (N, N, N, N m; a new array) at ``t`` (s)."""
        if self._has_history and abs(t - self._t_prev - self.control_dt) > self._dt_tol:
            raise ValueError(f"t: expected {self._t_prev + self.control_dt!r} (previous step + control_dt), "
                             f"found {t!r}")
        xi, xid = np.asarray(m.xi, dtype=float), np.asarray(m.xid, dtype=float)
        if xi.shape != (3,) or xid.shape != (3,):
            raise ValueError(f"measurement: expected xi and xid of shape (3,), found {xi.shape} and {xid.shape}")

        E, Ed, Edd = self.impedance.update(m.contact_wrench_O)  # (9.28)
        x_r, xd_r, xdd_r = capture_pose(m)
        x_r += E  # (9.30) and its derivatives
        xd_r += Ed
        xdd_r += Edd
        self._x_d[:] = x_r
        xi_d, xid_d, xidd_d = reference(x_r, xd_r, xdd_r, self.d_b0, self.h)  # (9.43-9.46)

        Lam = self._Lambda
        e = np.subtract(xi_d, xi, out=self._e)  # (9.33)
        e[1:] = (e[1:] + math.pi) % _TWO_PI - math.pi  # angles: the short way round
        ed = np.subtract(xid_d, xid, out=self._ed)
        r = np.multiply(Lam, e, out=self._r)
        r += ed  # (9.34)

        M0, N0, G0 = seed_form(xi, xid, self.nominal)
        Q = self._Q
        np.dot(M0, xidd_d + Lam * ed, out=Q)
        Q += N0 @ (xid_d + Lam * e)
        Q += G0
        Q += self._K * r  # (9.37) without rho_hat, eta
        self._add_terms(xi, xid, r, Q)

        u = self.allocator.allocate(xi, Q)
        self._u[:] = u
        self._xi_d[:], self._xid_d[:], self._xidd_d[:] = xi_d, xid_d, xidd_d
        self._t_prev = t
        self._has_history = True
        return u

    def _add_terms(self, xi: np.ndarray, xid: np.ndarray, r: np.ndarray, Q: np.ndarray) -> None:
        """Hook for subclasses: add terms to ``Q`` in place (none in TC)."""


# ------------------------------------------------------------------ shared factory parts
def check_tsr_context(context: ControllerContext, controller: str) -> None:
    """The context's coordinates, actuators, period and initial measurement fit a capture law."""
    if tuple(context.coord_names) != COORD_NAMES:
        raise ValueError(f"controller {controller!r}: coord_names: expected {COORD_NAMES}, "
                         f"found {tuple(context.coord_names)}")
    if tuple(context.actuator_names) != ACTUATOR_NAMES:
        raise ValueError(f"controller {controller!r}: actuator_names: expected {ACTUATOR_NAMES}, "
                         f"found {tuple(context.actuator_names)}")
    ini = context.initial
    if ini is None or not all(hasattr(ini, k) for k in ("xi", "r_handle_O", "psi_t")):
        raise ValueError(f"controller {controller!r}: initial: expected the TSRMeasurement at t = 0, found {ini!r}")


def nominal_from_context(context: ControllerContext) -> tuple[TSRParams, np.ndarray]:
    """The nominal TSRParams and ``h`` from ``context.extra`` (SPEC values where absent)."""
    extra = dict(context.extra or {})
    nominal = dict(extra.get("nominal") or {})
    known = ("m", "I_z", "d_b", "w", "rho", "I_x", "I_y")
    for key in nominal:
        if key not in known:
            raise ValueError(f"context.extra['nominal'][{key!r}]: unknown parameter; "
                             f"expected some of {', '.join(known)}")
    p = TSRParams(**{**DEFAULT_NOMINAL, **nominal})
    h = np.array(extra.get("h", DEFAULT_H), dtype=float)
    if h.shape != (2,) or not np.isfinite(h).all():
        raise ValueError(f"context.extra['h']: expected 2 finite numbers (body x, y), m, found {extra.get('h')!r}")
    return p, h


def split_params(params: Mapping[str, Any], gains_cls) -> tuple[dict, dict, dict]:
    """Split a capture law's params into (gains, impedance, allocator limits) keyword dicts;
    ValueError naming the first unknown key (with every accepted key listed)."""
    params = dict(params or {})
    imp_keys, lim_keys = ImpedanceGains.keys(), AllocatorLimits.keys()
    reject_unknown_keys(params, gains_cls.keys() + imp_keys + lim_keys)
    imp = {k: params.pop(k) for k in imp_keys if k in params}
    lim = {k: params.pop(k) for k in lim_keys if k in params}
    return params, imp, lim


def build_parts(context: ControllerContext, gains_cls, controller: str):
    """Gains, nominal model, h, impedance filter and allocator of a capture law from ``context``."""
    check_tsr_context(context, controller)
    g, imp, lim = split_params(context.params, gains_cls)
    gains = gains_cls.from_params(g)
    nominal, h = nominal_from_context(context)
    impedance = ImpedanceFilter(ImpedanceGains.from_params(imp), context.control_dt, N_PLACES)
    allocator = Allocator(nominal, AllocatorLimits.from_params(lim))
    return gains, nominal, h, impedance, allocator


@register("tc", systems=("tsr",), summary="target capture control, the seed's baseline without adaptation (SPEC 1.4)")
def _make(context: ControllerContext) -> TCController:
    gains, nominal, h, impedance, allocator = build_parts(context, TCGains, "tc")
    return TCController(gains, nominal, h, context.control_dt, impedance=impedance, allocator=allocator)
