r"""Target capture control (TC) of the tethered space robot, the chapter's baseline (docs/model/tsr.md).

Also the parts every TSR capture law shares (:class:`TCController` is the base of
:class:`controllers.tsr.artc.ARTCController`): gains validation, nominal model from the context,
the impedance + reference + allocation pipeline.

Per control period, from a :class:`~tsrsim.systems.tsr.measurement.TSRMeasurement` ``m``:

1. PBIC (eq. 9.28-9.30, :mod:`controllers.tsr.impedance`): ``x_d = x_r + sum_i e_i`` with
   ``x_r = (handle x, handle y, psi_t)``, and the same for the first two derivatives;
2. desired TSR state (eq. 9.43-9.46, :mod:`controllers.tsr.reference`):
   ``(xi_d, xi_d', xi_d'')`` from ``x_d`` with the nominal ``d_b0`` and ``h``;
3. errors (9.33-9.34) ``e = xi_d - xi`` (alpha and psi entries wrapped to (-pi, pi]),
   ``r = e' + Lambda e``;
4. the law, with the nominal model in the chapter's form (``reduced_model.seed_form`` at the
   measured state: ``M0 = M(xi; p0)``, ``N0 = N(xi, xi'; p0)``, ``G0 = G(xi; p0)``):

   .. math::

       Q = K r + M_0(\ddot\xi_d + \Lambda\dot e) + N_0(\dot\xi_d + \Lambda e) + G_0

   ``Q = (Q_l, Q_alpha / l, Q_psi)`` (N, N, N m); subclasses add terms (:meth:`_add_terms`);
5. allocation (:mod:`controllers.tsr.allocator`, nominal model): ``u = (T, F_x_O, F_y_O, tau_z)``.

With a perfect model the closed loop is ``M r' + (N + K) r = 0`` (the chapter's form): r decays at
about ``K_j / M_jj``. The chapter's ``K = (0.3, 4.5, 0.3)`` has no units. Read literally (N s/m,
N s/rad, N m s/rad: ``K_units: absolute``, and what :class:`TCController` takes) that is
``0.3 / 27`` (l), ``4.5 / 5087`` (alpha: 9e-4 1/s at 200 m) and ``0.3 / 2.6`` (psi) per second,
far slower than the chapter's own settling times; the factories (``controllers.make("tc" | "artc")``)
read it per unit mass by default (``K_units: per_unit_mass``): ``K * diag(M0)`` at the desired
state at t = 0, so r decays at 0.3, 4.5 and 0.3 1/s (:func:`build_parts`; docs/derivations/k-units.md,
docs/decisions/0046-k-per-unit-mass.md).

``step`` must be called once per control period (the impedance filters are discretised for
it): consecutive times differ by ``control_dt`` (checked, relative tolerance 1e-6).

The step is written once, on Python floats with numpy's BLAS products (record
docs/decisions/0231-one-capture-law.md; its cost: ``benchmarks/bench_tsr_controllers.py``).
The last step's values are a named :class:`TCState` (``controller.last``).
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numpy as np

from controllers import ControllerContext, register
from controllers.tsr.allocator import ACTUATOR_NAMES, Allocator, AllocatorLimits
from tsrsim.systems.tsr.measurement import TSRMeasurement
from controllers.tsr.impedance import N_PLACES, ImpedanceFilter, ImpedanceGains, vector3
from controllers.params import gain_scalar, reject_unknown_keys
from controllers.tsr.reference import capture_pose, reference, reference_polar
from tsrsim.systems.tsr.reduced_model import TSRParams, seed_form, seed_form_terms

__all__ = [
    "COORD_NAMES",
    "DEFAULT_H",
    "DEFAULT_NOMINAL",
    "TCController",
    "TCGains",
    "TCState",
    "check_tsr_context",
    "nominal_from_context",
    "validated_fields",
]

#: controlled coordinates of the TSR, in measurement (and gain) order
COORD_NAMES = ("l", "alpha", "psi")
#: nominal gripper model the controller uses (docs/model/parameters.md), overridden by context.extra["nominal"]
DEFAULT_NOMINAL = {"m": 25.0, "I_z": 0.36, "d_b": (0.0, 0.30), "rho": 0.01, "w": 0.001033}
#: capture-area centre in body axes, m (docs/model/tsr.md), overridden by context.extra["h"]
DEFAULT_H = (0.0, 0.45)

_TWO_PI = 2.0 * math.pi
_PI = math.pi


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
    """Inner-loop gains of TC (docs/model/parameters.md = the chapter's Table 9.1), per coordinate (l, alpha, psi).

    ``K`` acts on the ``Q`` of the chapter's form (its alpha entry is ``Q_alpha / l``, in N).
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
@dataclass
class TCState:
    """The values of the last step (zeros before the first), each (3,) unless noted."""

    x_d: np.ndarray = field(default_factory=lambda: np.zeros(3))     # desired capture pose (9.30)
    xi_d: np.ndarray = field(default_factory=lambda: np.zeros(3))    # desired TSR state (9.43-9.46)
    xid_d: np.ndarray = field(default_factory=lambda: np.zeros(3))
    xidd_d: np.ndarray = field(default_factory=lambda: np.zeros(3))
    e: np.ndarray = field(default_factory=lambda: np.zeros(3))       # (9.33), angles wrapped
    e_dot: np.ndarray = field(default_factory=lambda: np.zeros(3))
    r: np.ndarray = field(default_factory=lambda: np.zeros(3))       # (9.34)
    Q: np.ndarray = field(default_factory=lambda: np.zeros(3))       # (9.37), the chapter's form
    u: np.ndarray = field(default_factory=lambda: np.zeros(4))       # (T, F_x_O, F_y_O, tau_z)


class TCController:
    """TC capture law (see the module docstring): ``step(t, m) -> u = (T, F_x_O, F_y_O, tau_z)``.

    Args:
      gains: :class:`TCGains` (or a subclass).
      nominal: the controller's model of the gripper and tether (:class:`TSRParams`).
      h: capture-area centre in body axes, m.
      control_dt: control period, s.
      impedance: the PBIC filters (default: :class:`ImpedanceGains` defaults at control_dt).
      allocator: the allocation (default: exact for ``nominal``, :class:`AllocatorLimits` defaults).

    Attributes:
      last: the last step's :class:`TCState`.
    """

    name = "tc"

    #: the part of :meth:`state` logged every control step (the rest is for inspection)
    log_keys = ("xi_d", "e", "r", "Q")
    _row_keys = log_keys  # the keys log_into writes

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
        self._dt_tol = 1e-6 * L
        self.reset()

    def _new_state(self) -> TCState:
        return TCState()

    # -------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Impedance filters to rest; forget the last step (the next may be at any time)."""
        self.impedance.reset()
        self._t_prev = math.nan
        self._has_history = False
        self.last = self._new_state()

    def state(self) -> dict[str, np.ndarray]:
        """The last step's desired pose and state, errors, Q, u (the step makes new arrays:
        these are not overwritten), the impedance sum and the allocator's saturation flags."""
        s = self.last
        return {
            "x_d": s.x_d,
            "xi_d": s.xi_d,
            "xid_d": s.xid_d,
            "xidd_d": s.xidd_d,
            "e": s.e,
            "e_dot": s.e_dot,
            "r": s.r,
            "Q": s.Q,
            "u": s.u,
            "E_impedance": self.impedance.sums()[0].copy(),
            "saturated": self.allocator.saturated.astype(float),
        }

    def log_into(self, out: np.ndarray) -> None:
        """The :attr:`log_keys` values of :meth:`state` (xi_d, e, r, Q), flattened in key order,
        into ``out``: what the log records each step, without the dict. (A subclass that logs
        other keys without its own log_into: ValueError, and the log takes the dicts.)"""
        if self.log_keys != self._row_keys:
            raise ValueError(f"{type(self).__name__}.log_keys is not {self._row_keys}")
        s, i = self.last, 0
        for key in TCController._row_keys:  # (3-vectors of the last step's state)
            out[i:i + 3] = getattr(s, key)
            i += 3

    # --------------------------------------------------------------------------- law
    def step(self, t: float, m: TSRMeasurement) -> np.ndarray:
        """The command ``u = (T, F_x_O, F_y_O, tau_z)`` (N, N, N, N m; a new array) at ``t`` (s)."""
        if self._has_history and abs(t - self._t_prev - self.control_dt) > self._dt_tol:
            raise ValueError(f"t: expected {self._t_prev + self.control_dt!r} (previous step + control_dt), "
                             f"found {t!r}")
        xi, xid = np.asarray(m.xi, dtype=float), np.asarray(m.xid, dtype=float)
        if xi.shape != (3,) or xid.shape != (3,):
            raise ValueError(f"measurement: expected xi and xid of shape (3,), found {xi.shape} and {xid.shape}")
        s = self.last

        E, Ed, Edd = self.impedance.update(m.contact_wrench_O)  # (9.28)
        # x_d = x_r + sum_i e_i (9.30) and its derivatives; x_r: the handle axis and target yaw
        rh, vh, ah = m.r_handle_O, m.v_handle_O, m.a_handle_O
        E0, E1, E2 = E.tolist()
        x, y, psi = float(rh[0]) + E0, float(rh[1]) + E1, float(m.psi_t) + E2
        E0, E1, E2 = Ed.tolist()
        vx, vy, psid = float(vh[0]) + E0, float(vh[1]) + E1, float(m.psid_t) + E2
        E0, E1, E2 = Edd.tolist()
        ax, ay, psidd = float(ah[0]) + E0, float(ah[1]) + E1, float(m.psidd_t) + E2
        s.x_d = np.array((x, y, psi))
        d_b0, h = self.d_b0, self.h
        l_r, alpha_r, ld, alphad, ldd, alphadd = reference_polar(  # (9.43-9.46)
            x, y, psi, vx, vy, psid, ax, ay, psidd, float(d_b0[0]) + float(h[0]), float(d_b0[1]) + float(h[1]))

        # errors (9.33-9.34), angles the short way round
        l, alpha, ps = xi.tolist()
        l_d, alpha_d, psi_d = xid.tolist()
        e0 = l_r - l
        e1 = (alpha_r - alpha + _PI) % _TWO_PI - _PI
        e2 = (psi - ps + _PI) % _TWO_PI - _PI
        ed0, ed1, ed2 = ld - l_d, alphad - alpha_d, psid - psi_d
        lam0, lam1, lam2 = self.gains.Lambda.tolist()
        r0, r1, r2 = lam0 * e0 + ed0, lam1 * e1 + ed1, lam2 * e2 + ed2

        # (9.37) without rho_hat, eta: M0 (xi_d'' + Lambda e') + N0 (xi_d' + Lambda e) + G0 + K r
        M, N, G = seed_form_terms(l, alpha, ps, l_d, alpha_d, psi_d, self.nominal)
        v0, v1, v2 = ldd + lam0 * ed0, alphadd + lam1 * ed1, psidd + lam2 * ed2
        w0, w1, w2 = ld + lam0 * e0, alphad + lam1 * e1, psid + lam2 * e2
        # the products in BLAS (np.dot), as the law has always computed them: the captures'
        # contact events are sensitive to their last bits (docs/decisions/0231-one-capture-law.md)
        Q = np.dot(np.array(M).reshape(3, 3), np.array((v0, v1, v2)))
        Q += np.dot(np.array(N).reshape(3, 3), np.array((w0, w1, w2)))
        Q += G
        r = np.array((r0, r1, r2))
        Q += self.gains.K * r
        self._add_terms(xi, xid, r, Q)

        u = self.allocator.allocate(xi, Q)
        s.xi_d, s.xid_d, s.xidd_d = np.array((l_r, alpha_r, psi)), np.array((ld, alphad, psid)), \
            np.array((ldd, alphadd, psidd))
        s.e, s.e_dot, s.r, s.Q, s.u = np.array((e0, e1, e2)), np.array((ed0, ed1, ed2)), r, Q, u.copy()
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
    """The nominal TSRParams and ``h`` from ``context.extra`` (the values of docs/model/parameters.md where absent)."""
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


#: readings of the inner-loop gain ``K`` in a params block (``K_units``); docs/decisions/0046-k-per-unit-mass.md,
#: docs/derivations/k-units.md
K_UNITS = ("per_unit_mass", "absolute")


def initial_desired_state(context: ControllerContext, nominal: TSRParams, h) -> np.ndarray:
    """``xi_d`` at t = 0 with no contact: the reference (9.43-9.46) of ``context.initial``'s
    capture pose with the nominal ``d_b0`` and ``h``."""
    x_r, xd_r, xdd_r = capture_pose(context.initial)
    xi_r, _, _ = reference(x_r, xd_r, xdd_r, nominal.d_b, h)
    return xi_r


def nominal_mass_diagonal(xi_ref, nominal: TSRParams) -> np.ndarray:
    """``diag(M0(xi_ref))`` of the nominal model in the chapter's form at rest (kg, kg m (the alpha row is
    divided by l), kg m^2): the factor from a per-unit-mass K (1/s) to an absolute one."""
    M0, _, _ = seed_form(np.asarray(xi_ref, dtype=float), np.zeros(3), nominal)
    return np.diag(M0).copy()


def split_params(params: Mapping[str, Any], gains_cls) -> tuple[dict, dict, dict]:
    """Split a capture law's params into (gains, impedance, allocator limits) keyword dicts;
    ValueError naming the first unknown key (with every accepted key listed). ``K_units``
    stays in the gains dict (:func:`build_parts` resolves it)."""
    params = dict(params or {})
    imp_keys, lim_keys = ImpedanceGains.keys(), AllocatorLimits.keys()
    reject_unknown_keys(params, gains_cls.keys() + ("K_units",) + imp_keys + lim_keys)
    imp = {k: params.pop(k) for k in imp_keys if k in params}
    lim = {k: params.pop(k) for k in lim_keys if k in params}
    return params, imp, lim


def build_parts(context: ControllerContext, gains_cls, controller: str):
    """Gains, nominal model, h, impedance filter and allocator of a capture law from ``context``.

    ``K_units`` (params): ``"per_unit_mass"`` (default) reads ``K`` in 1/s, the rate at which
    each entry of r decays on the nominal model; the controller's gain is then
    ``K * diag(M0(xi_r0))`` with ``xi_r0`` the desired state at t = 0 (about (8.1 N s/m,
    22900 N s/rad, 0.78 N m s/rad) for the chapter's K). ``"absolute"`` takes ``K`` as N s/m,
    N s/rad, N m s/rad (the literal reading; the controllers' own default when built directly).

    The allocator's tension floor: ``params["T_min"]`` if given, else
    ``context.extra["tension_min_N"]`` (the scenario's ``tsr.actuators.tension_min_N``, which the
    TSR system passes there), else the :class:`AllocatorLimits` default."""
    check_tsr_context(context, controller)
    g, imp, lim = split_params(context.params, gains_cls)
    if "T_min" not in lim:  # the scenario's floor (tsr.actuators.tension_min_N); params win
        t_min = (context.extra or {}).get("tension_min_N")
        if t_min is not None:
            lim["T_min"] = t_min
    units = g.pop("K_units", "per_unit_mass")
    if units not in K_UNITS:
        raise ValueError(f"'K_units': expected one of {', '.join(map(repr, K_UNITS))}, found {units!r}")
    gains = gains_cls.from_params(g)
    nominal, h = nominal_from_context(context)
    if units == "per_unit_mass":  # K (1/s) times the nominal masses at the desired state at t = 0
        xi_ref = initial_desired_state(context, nominal, h)
        gains = dataclasses.replace(gains, K=gains.K * nominal_mass_diagonal(xi_ref, nominal))
    impedance = ImpedanceFilter(ImpedanceGains.from_params(imp), context.control_dt, N_PLACES)
    allocator = Allocator(nominal, AllocatorLimits.from_params(lim))
    return gains, nominal, h, impedance, allocator


@register("tc", systems=("tsr",), summary="target capture control, the chapter's baseline without adaptation (docs/model/tsr.md)")
def _make(context: ControllerContext) -> TCController:
    gains, nominal, h, impedance, allocator = build_parts(context, TCGains, "tc")
    return TCController(gains, nominal, h, context.control_dt, impedance=impedance, allocator=allocator)
