"""Time-delay estimation (TDE) control of the dual-arm robot (seed eq. 5-8, SPEC 2.3).

Also the shared parts of the TDE family: the gain validation helpers, the desired-motion
factory and the dual-arm context checks that :mod:`controllers.tde_asmc` reuses.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numpy as np

from controllers import ControllerContext, register
from controllers.base import JointMeasurement
from controllers.desired_motion import QuinticRateDecay

__all__ = [
    "ACCELERATION_MODES",
    "COORD_NAMES",
    "DEFAULT_T_D",
    "N_COORDS",
    "TDEController",
    "TDEGains",
]

#: controlled coordinates of the dual-arm system, in measurement (and gain) order
COORD_NAMES = ("base_theta", "a1", "a2", "a3", "b1", "b2", "b3")
N_COORDS = len(COORD_NAMES)
#: where qdd(t-L) comes from: backward difference of measured rates, or the simulator's qacc
ACCELERATION_MODES = ("finite_difference", "exact")
#: how the constant inertia estimate H_bar is formed
INERTIA_ESTIMATES = ("diagonal", "nominal_model")
#: detumble time of the desired motion, s (SPEC 2.3)
DEFAULT_T_D = 15.0

# Seed section 5.1 as read in SPEC 2.3.
SEED_H_BAR = (1.05, 0.02, 0.02, 0.02, 0.36, 0.36, 0.36)  # kg m^2 (base), kg m^2 (joints)
SEED_K_LAMBDA = tuple(1e-3 * v for v in (3.2, 1.5, 0.9, 0.3, 8.0, 4.8, 1.6))  # 1/s
SEED_BETA = tuple(1e-3 * v for v in (0.5, 0.06, 0.04, 0.01, 0.06, 0.04, 0.01))  # 1/s


#: Changes of the "tuned" parameter set from the seed's printed values (see
#: controllers.tde_asmc and docs/decisions.md): a full-matrix inertia estimate.
TUNED_INERTIA = {"inertia_estimate": "nominal_model", "H_bar_scale": 0.05}
#: parameter sets of the TDE law; "tuned" is the default (the seed set diverges in our model)
TDE_GAIN_SETS = {"seed": {}, "tuned": dict(TUNED_INERTIA)}
DEFAULT_GAIN_SET = "tuned"


def pop_gain_set(params: dict[str, Any], sets: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """Remove ``gain_set`` from ``params``; return that set's values (ValueError if unknown)."""
    name = params.pop("gain_set", DEFAULT_GAIN_SET)
    if name not in sets:
        raise ValueError(f"'gain_set': expected one of {', '.join(map(repr, sets))}, found {name!r}")
    return dict(sets[name])


# ----------------------------------------------------------------------------- validation
def gain_vector(key: str, value: Any, bound: str = "positive", n: int = N_COORDS) -> np.ndarray:
    """``value`` as a read-only float array of ``n`` numbers, each > 0 (or >= 0).

    Raises ValueError naming ``key`` and what was expected.
    """
    expected = f"a list of {n} {_BOUND_WORDS[bound]} numbers (one per coordinate {', '.join(COORD_NAMES)})"
    if isinstance(value, (str, bytes, bool)) or _has_bool(value):
        raise ValueError(f"{key!r}: expected {expected}, found {value!r}")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{key!r}: expected {expected}, found {value!r}") from None
    if arr.ndim != 1:
        raise ValueError(f"{key!r}: expected {expected}, found {value!r}")
    if arr.shape[0] != n:
        raise ValueError(f"{key!r}: expected {expected}, found {arr.shape[0]} numbers")
    bad = ~_BOUND_TESTS[bound](arr)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(
            f"{key!r}: expected {expected}, found {arr[i]!r} for {COORD_NAMES[i] if n == N_COORDS else i}"
        )
    arr.setflags(write=False)
    return arr


def gain_scalar(key: str, value: Any, bound: str = "positive") -> float:
    """``value`` as a float > 0 (or >= 0); ValueError naming ``key`` otherwise."""
    expected = f"one {_BOUND_WORDS[bound]} number"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{key!r}: expected {expected}, found {value!r}")
    x = float(value)
    if not _BOUND_TESTS[bound](np.array(x)):
        raise ValueError(f"{key!r}: expected {expected}, found {x!r}")
    return x


_BOUND_WORDS = {"positive": "finite, > 0", "nonnegative": "finite, >= 0"}
_BOUND_TESTS = {
    "positive": lambda a: np.isfinite(a) & (a > 0.0),
    "nonnegative": lambda a: np.isfinite(a) & (a >= 0.0),
}


def reject_unknown_keys(params: Mapping[str, Any], known: tuple[str, ...]) -> None:
    """ValueError naming the first key of ``params`` not in ``known``."""
    for key in params:
        if key not in known:
            raise ValueError(f"{key!r}: unknown parameter; expected some of {', '.join(known)}")


def _has_bool(value: Any) -> bool:
    if isinstance(value, np.ndarray):
        return value.dtype == bool
    try:
        return any(isinstance(v, (bool, np.bool_)) for v in value)
    except TypeError:
        return False


def vector_field(default, bound: str = "positive", doc: str = ""):
    return field(
        default_factory=lambda: np.array(default, dtype=float),
        metadata={"kind": "vector", "bound": bound, "doc": doc},
    )


def scalar_field(default: float, bound: str = "positive", doc: str = ""):
    return field(default=default, metadata={"kind": "scalar", "bound": bound, "doc": doc})


# ---------------------------------------------------------------------------------- gains
@dataclass(frozen=True, eq=False)
class TDEGains:
    """Gains of the TDE law (SPEC 2.3), defaults = the seed's printed values.

    Every vector has one entry per coordinate ``base_theta, a1, a2, a3, b1, b2, b3``;
    subclasses add fields with the same ``metadata`` and are validated by the same code.
    """

    H_bar: np.ndarray = vector_field(SEED_H_BAR, doc="constant diagonal inertia estimate, kg m^2")
    K_lambda: np.ndarray = vector_field(SEED_K_LAMBDA, doc="sliding-surface slope, 1/s")
    beta: np.ndarray = vector_field(SEED_BETA, doc="sliding-variable decay rate, 1/s")
    acceleration: str = field(
        default="finite_difference",
        metadata={"kind": "choice", "choices": ACCELERATION_MODES, "doc": "source of qdd(t-L)"},
    )
    inertia_estimate: str = field(
        default="diagonal",
        metadata={"kind": "choice", "choices": INERTIA_ESTIMATES,
                  "doc": "diagonal: H_bar as given; nominal_model: H_bar_scale x the robot's effective "
                         "inertia with the NOMINAL target at the grasp configuration (a full matrix)"},
    )
    H_bar_scale: float = scalar_field(1.0, doc="scale c of the nominal_model estimate (stability needs "
                                                "||I - M^-1 c M_nom|| < 1 over the motion)")

    def __post_init__(self):
        for f in fields(self):
            kind = f.metadata.get("kind")
            value = getattr(self, f.name)
            if kind == "vector":
                value = gain_vector(f.name, value, f.metadata["bound"])
            elif kind == "scalar":
                value = gain_scalar(f.name, value, f.metadata["bound"])
            elif kind == "choice" and value not in f.metadata["choices"]:
                raise ValueError(
                    f"{f.name!r}: expected one of {', '.join(map(repr, f.metadata['choices']))}, found {value!r}"
                )
            object.__setattr__(self, f.name, value)

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        """The parameter keys :meth:`from_params` accepts."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_params(cls, params: Mapping[str, Any]):
        """Gains from a scenario's params block; missing keys take the defaults.

        Raises ValueError naming the key for an unknown key, a wrong length or type, or a
        value out of range.
        """
        reject_unknown_keys(params, cls.keys())
        return cls(**params)


# ------------------------------------------------------------------------------ controller
class TDEController:
    r"""TDE control of the 7 coordinates q = (theta_b, q_a1..3, q_b1..3) (SPEC 2.3).

    Plant (SPEC form of seed eq. 4; Gamma lumps everything but the constant estimate
    :math:`\bar H`): :math:`\bar H \ddot q + \Gamma(t) = \tau`. With the desired motion
    :math:`(q_d, \dot q_d, \ddot q_d)` and L the control period:

    .. math::

        e &= q_d - q, \qquad s = \dot e + K_\lambda e                        && (5) \\
        \hat\Gamma(t) &= \tau(t-L) - \bar H \ddot q(t-L)                    && (7) \\
        \tau(t) &= \hat\Gamma(t) + \bar H\,(\ddot q_d + K_\lambda \dot e + \beta s)   && (8)

    If :math:`\hat\Gamma = \Gamma` the closed loop is :math:`\dot s = -\beta s`, i.e. seed
    eq. (9) :math:`\ddot e + (K_\lambda + \beta)\dot e + \beta K_\lambda e = 0`. (The seed's
    Gamma is in acceleration units, :math:`\ddot q = \bar H^{-1}\tau + \Gamma`; SPEC's,
    used here, is :math:`-\bar H` times it.) All gains are diagonal, stored as 7-vectors.

    **Which acceleration pairs with which torque.** ``step`` at :math:`t_k = t` returns
    :math:`\tau_k`, held (zero-order hold) over :math:`[t_k, t_{k+1})`. So the previous
    command :math:`\tau(t-L) = \tau_{k-1}` acted over :math:`[t-L, t)`, and the acceleration
    of (7) must be the plant's response to it, over that same interval:

    * ``acceleration="finite_difference"`` (default, as a real robot would):
      :math:`\ddot q(t-L) := (\dot q(t) - \dot q(t-L)) / L`, the *mean* acceleration over
      :math:`[t-L, t)` (its value at the midpoint :math:`t - L/2` to O(L^2)), hence
      :math:`\hat\Gamma(t)` is the mean of :math:`\Gamma` over that interval, an O(L) estimate
      of :math:`\Gamma(t)`. Both operands belong to the interval that ends now; pairing the
      difference with :math:`\tau_k` or :math:`\tau_{k-2}` would mix a torque with an
      acceleration it did not cause.
    * ``acceleration="exact"``: ``measurement.qdd`` must be the simulator's acceleration
      under the held :math:`\tau_{k-1}`: ``tsrsim.sim`` calls ``mj_forward`` after the
      period's ``mj_step``\ s, so ``data.qacc`` is the acceleration at the state of time t
      with the control still :math:`\tau_{k-1}`, and :math:`\hat\Gamma(t) = \Gamma(t)`
      exactly when :math:`\bar H` is the true inertia. (Without that ``mj_forward``,
      ``qacc`` would be from the start of the last physics step, t - h.)

    **First step** (after construction or :meth:`reset`, no history):
    :math:`\tau(t-L) = 0` and :math:`\ddot q(t-L) = 0`, so :math:`\hat\Gamma = 0` and the
    first command is the feedback term alone (``measurement.qdd`` is ignored then: at t = 0
    no command of ours produced it).

    If the plant saturates commands, call :meth:`record_applied` with the torque actually
    applied so that (7) pairs the acceleration with the torque that caused it.

    ``step`` must be called once per control period: consecutive times must differ by
    ``control_dt`` (checked, relative tolerance 1e-6).

    Args:
      gains: the gains (:class:`TDEGains`).
      desired: reference generator with ``evaluate(t) -> (q_d, qd_d, qdd_d)`` (e.g.
        :class:`~controllers.desired_motion.QuinticRateDecay`); an ``evaluate_into`` method,
        if present, is used to avoid allocations.
      control_dt: control period L, s.
      n: number of coordinates (7).
    """

    name = "tde"

    def __init__(self, gains: TDEGains, desired, control_dt: float, n: int = N_COORDS,
                 H_matrix: np.ndarray | None = None):
        if not isinstance(gains, TDEGains):
            raise TypeError(f"gains: expected TDEGains, found {type(gains).__name__}")
        L = float(control_dt)
        if not (math.isfinite(L) and L > 0.0):
            raise ValueError(f"control_dt: expected a finite control period > 0 s, found {control_dt!r}")
        if gains.H_bar.shape != (n,):
            raise ValueError(f"gains: expected {n} entries per gain (n = {n}), found {gains.H_bar.shape[0]}")
        self.gains = gains
        self.desired = desired
        self.control_dt = L
        self.n = n
        self._evaluate_into = getattr(desired, "evaluate_into", None)
        self._exact = gains.acceleration == "exact"
        if H_matrix is not None:
            H_matrix = np.array(H_matrix, dtype=float)
            if H_matrix.shape != (n, n) or not np.isfinite(H_matrix).all():
                raise ValueError(f"H_matrix: expected a finite ({n}, {n}) matrix, found shape {H_matrix.shape}")
            H_matrix.setflags(write=False)
            self._H = H_matrix
            self._Hmul = lambda x, out, H=H_matrix: np.dot(H, x, out=out)
        else:
            self._H = gains.H_bar
            self._Hmul = lambda x, out, H=gains.H_bar: np.multiply(H, x, out=out)
        self._K_lambda = gains.K_lambda
        self._beta = gains.beta
        self._shape = (n,)
        self._inv_L = 1.0 / L
        self._dt_tol = 1e-6 * L
        # Working arrays, reused every step (the law's explicit state is below in reset()).
        self._q_d, self._qd_d, self._qdd_d = np.zeros(n), np.zeros(n), np.zeros(n)
        self._e, self._ed, self._s = np.zeros(n), np.zeros(n), np.zeros(n)
        self._v = np.zeros(n)  # desired closed-loop acceleration, rad/s^2
        self._tmp = np.zeros(n)
        self._Gamma_hat = np.zeros(n)
        # Explicit state: the previous command, rate and time (the TDE's one-sample memory).
        self._tau_prev = np.zeros(n)
        self._qd_prev = np.zeros(n)
        self._qdd_prev = np.zeros(n)
        self._t_prev = math.nan
        self._has_history = False
        self.reset()

    # -------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget the history: the next step is a first step (tau(t-L) = qdd(t-L) = 0)."""
        self._has_history = False
        self._t_prev = math.nan
        for a in (self._tau_prev, self._qd_prev, self._qdd_prev, self._Gamma_hat,
                  self._q_d, self._qd_d, self._qdd_d, self._e, self._ed, self._s, self._v):
            a.fill(0.0)

    def state(self) -> dict[str, np.ndarray]:
        """Copies of e, e', s, q_d, qd_d, qdd_d, Gamma_hat and qdd(t-L) of the last step."""
        return {
            "e": self._e.copy(),
            "e_dot": self._ed.copy(),
            "s": self._s.copy(),
            "q_d": self._q_d.copy(),
            "qd_d": self._qd_d.copy(),
            "qdd_d": self._qdd_d.copy(),
            "Gamma_hat": self._Gamma_hat.copy(),
            "qdd_prev": self._qdd_prev.copy(),
        }

    #: the part of :meth:`state` logged every control step (the rest is for inspection)
    log_keys = ("e", "e_dot", "s", "q_d", "qd_d")

    def record_applied(self, tau_applied) -> None:
        """Use ``tau_applied`` (N m, e.g. after saturation) as tau(t-L) at the next step."""
        u = np.asarray(tau_applied, dtype=float)
        if u.shape != self._shape:
            raise ValueError(f"tau_applied: expected shape {self._shape}, found {u.shape}")
        self._tau_prev[:] = u

    # --------------------------------------------------------------------------- law
    def step(self, t: float, measurement: JointMeasurement) -> np.ndarray:
        """The command tau(t) (N m, shape (n,), a new array) for the measurement at ``t`` (s)."""
        q, qd = measurement.q, measurement.qd
        if q.shape != self._shape or qd.shape != self._shape:
            raise ValueError(
                f"measurement: expected q and qd of shape {self._shape}, found {q.shape} and {qd.shape}"
            )
        qdd_prev, tau_prev, tmp = self._qdd_prev, self._tau_prev, self._tmp
        if self._has_history:
            if abs(t - self._t_prev - self.control_dt) > self._dt_tol:
                raise ValueError(
                    f"t: expected {self._t_prev + self.control_dt!r} (previous step + control_dt), found {t!r}"
                )
            if self._exact:
                qdd = measurement.qdd
                if qdd is None or qdd.shape != self._shape:
                    raise ValueError(
                        "measurement.qdd: acceleration='exact' expects the simulator's accelerations "
                        f"of shape {self._shape}, found {None if qdd is None else qdd.shape}"
                    )
                qdd_prev[:] = qdd
            else:
                np.subtract(qd, self._qd_prev, out=qdd_prev)
                qdd_prev *= self._inv_L
        else:
            self._check_names(measurement)
            qdd_prev.fill(0.0)  # and tau_prev is 0 (reset)

        q_d, qd_d, qdd_d = self._q_d, self._qd_d, self._qdd_d
        if self._evaluate_into is not None:
            self._evaluate_into(t, q_d, qd_d, qdd_d)
        else:
            q_d[:], qd_d[:], qdd_d[:] = self.desired.evaluate(t)

        e, ed, s, v = self._e, self._ed, self._s, self._v
        np.subtract(q_d, q, out=e)
        np.subtract(qd_d, qd, out=ed)
        np.multiply(self._K_lambda, e, out=s)
        s += ed  # (5)
        np.multiply(self._K_lambda, ed, out=v)
        v += qdd_d
        np.multiply(self._beta, s, out=tmp)
        v += tmp
        self._add_robust_term(s, v)

        Gamma_hat = self._Gamma_hat
        self._Hmul(qdd_prev, Gamma_hat)
        np.subtract(tau_prev, Gamma_hat, out=Gamma_hat)  # (7)
        self._Hmul(v, tau_prev)
        tau_prev += Gamma_hat  # (8); tau_prev now holds tau(t) for the next step

        self._qd_prev[:] = qd
        self._t_prev = t
        self._has_history = True
        return tau_prev.copy()

    def _add_robust_term(self, s: np.ndarray, v: np.ndarray) -> None:
        """Hook for subclasses: add a robust acceleration term to ``v`` in place (none here)."""

    def _check_names(self, measurement: JointMeasurement) -> None:
        names = getattr(measurement, "names", ())
        if names and self.n == N_COORDS and tuple(names) != COORD_NAMES:
            raise ValueError(f"measurement.names: expected {COORD_NAMES}, found {tuple(names)}")


# ------------------------------------------------------------------ shared factory parts
def pop_detumble_time(params: dict[str, Any]) -> float:
    """Remove and validate ``T_d`` (s) from ``params``; the default if absent."""
    return gain_scalar("T_d", params.pop("T_d", DEFAULT_T_D))


def check_dual_arm_context(context: ControllerContext, controller: str) -> None:
    """The context's coordinates, actuators and initial measurement fit the 7-axis laws."""
    if tuple(context.coord_names) != COORD_NAMES:
        raise ValueError(
            f"controller {controller!r}: coord_names: expected {COORD_NAMES}, found {tuple(context.coord_names)}"
        )
    if len(context.actuator_names) != N_COORDS:
        raise ValueError(
            f"controller {controller!r}: actuator_names: expected {N_COORDS} actuators "
            f"(one per coordinate), found {len(context.actuator_names)}"
        )
    ini = context.initial
    if ini is None or not hasattr(ini, "q") or not hasattr(ini, "qd"):
        raise ValueError(
            f"controller {controller!r}: initial: expected the JointMeasurement at t = 0, found {ini!r}"
        )
    for key in ("q", "qd"):
        shape = np.shape(getattr(ini, key))
        if shape != (N_COORDS,):
            raise ValueError(f"controller {controller!r}: initial.{key}: expected shape ({N_COORDS},), found {shape}")


def inertia_matrix_from_context(context: ControllerContext, gains: TDEGains) -> np.ndarray | None:
    """The full H_bar of ``inertia_estimate="nominal_model"`` (None for ``diagonal``)."""
    if gains.inertia_estimate == "diagonal":
        return None
    M = context.extra.get("effective_inertia_nominal")
    if M is None:
        raise ValueError("'inertia_estimate': nominal_model needs the system's effective_inertia_nominal")
    return gains.H_bar_scale * np.asarray(M, dtype=float)


def desired_from_context(context: ControllerContext, T_d: float) -> QuinticRateDecay:
    """SPEC 2.3 desired motion: the initial rates decay to zero over ``T_d`` seconds."""
    return QuinticRateDecay(context.initial.q, context.initial.qd, T_d)


@register("tde", systems=("dual_arm",), summary="time-delay estimation control (seed eq. 7-8)")
def _make(context: ControllerContext) -> TDEController:
    check_dual_arm_context(context, "tde")
    params = dict(context.params or {})
    reject_unknown_keys(params, TDEGains.keys() + ("T_d", "gain_set"))
    T_d = pop_detumble_time(params)
    base = pop_gain_set(params, TDE_GAIN_SETS)
    gains = TDEGains.from_params({**base, **params})
    return TDEController(gains, desired_from_context(context, T_d), context.control_dt, N_COORDS,
                         H_matrix=inertia_matrix_from_context(context, gains))
