"""Time-delay estimation (TDE) control of the dual-arm robot (the paper, eq. 5-8, docs/model/dual-arm.md).

Also the shared parts of the TDE family: the gain validation helpers, the desired-motion
factory and the dual-arm context checks that :mod:`controllers.dual_arm.tde_asmc` reuses.
"""
from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numpy as np

from controllers import ControllerContext, register
from controllers.dual_arm import tde_law as law
from controllers.base import JointMeasurement
from controllers.params import _BOUND_TESTS, _BOUND_WORDS, gain_scalar, reject_unknown_keys  # noqa: F401 (re-exported)
from controllers.dual_arm.desired_motion import (
    QUINTIC_PEAK_RATE,
    BudgetedRateDecay,
    QuinticRateDecay,
    detumble_time_for_torques,
)

__all__ = [
    "ACCELERATION_MODES",
    "DetumblePlan",
    "TorqueBudgetWarning",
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
#: detumble time of the desired motion, s (docs/model/dual-arm.md)
DEFAULT_T_D = 15.0

# The paper's section 5.1 as read in docs/model/dual-arm.md (the "paper" gain set).
SEED_H_BAR = (1.05, 0.02, 0.02, 0.02, 0.36, 0.36, 0.36)  # kg m^2 (base), kg m^2 (joints)
SEED_K_LAMBDA = tuple(1e-3 * v for v in (3.2, 1.5, 0.9, 0.3, 8.0, 4.8, 1.6))  # 1/s
SEED_BETA = tuple(1e-3 * v for v in (0.5, 0.06, 0.04, 0.01, 0.06, 0.04, 0.01))  # 1/s



#: Changes of the "tuned" parameter set from the paper's printed values (see
#: controllers.dual_arm.tde_asmc and docs/decisions/0017-tde-inertia-estimate.md): a full-matrix inertia estimate.
TUNED_INERTIA = {"inertia_estimate": "nominal_model", "H_bar_scale": 0.05}
#: parameter sets of the TDE law: "paper" (the paper's printed values) and "tuned" (the
#: default; the paper's set diverges in our model)
TDE_GAIN_SETS = {"paper": {}, "tuned": dict(TUNED_INERTIA)}
DEFAULT_GAIN_SET = "tuned"
#: former names of the gain sets, still accepted (not listed in messages): "seed" = "paper"
GAIN_SET_ALIASES = {"seed": "paper"}


def gain_set_values(name: Any, sets: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The values of the gain set ``name`` (a name of ``sets`` or a former one,
    :data:`GAIN_SET_ALIASES`); ValueError listing the names of ``sets`` if unknown."""
    key = GAIN_SET_ALIASES.get(name, name) if isinstance(name, str) else name
    if not isinstance(key, str) or key not in sets:
        raise ValueError(f"'gain_set': expected one of {', '.join(map(repr, sets))}, found {name!r}")
    return dict(sets[key])


def pop_gain_set(params: dict[str, Any], sets: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """Remove ``gain_set`` from ``params``; return that set's values (:func:`gain_set_values`)."""
    return gain_set_values(params.pop("gain_set", DEFAULT_GAIN_SET), sets)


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
    """Gains of the TDE law (docs/model/dual-arm.md), defaults = the paper's printed values.

    Every vector has one entry per coordinate ``base_theta, a1, a2, a3, b1, b2, b3``;
    subclasses add fields with the same ``metadata`` and are validated by the same code.
    """

    H_bar: np.ndarray = field(
        default_factory=lambda: np.array(SEED_H_BAR, dtype=float),
        metadata={"kind": "inertia", "doc": "constant diagonal inertia estimate, kg m^2 (in the gains a "
                                            "controller reports, the full matrix when one acts)"},
    )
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
    #: what acted, filled in by the factories (not parameters: ``from_params`` rejects them)
    T_d: float | None = field(default=None, metadata={
        "kind": "acted", "doc": "detumble time of the desired motion, s: the fastest it may take (the requested one)"})
    T_d_max: float | None = field(default=None, metadata={
        "kind": "acted", "doc": "the slowest it may take, s: T_d, or the feasible one of the torque limits that "
                                "the reference slows down to at most (fit_T_d)"})

    def __post_init__(self):
        for f in fields(self):
            kind = f.metadata.get("kind")
            value = getattr(self, f.name)
            if kind == "inertia":
                value = _inertia_estimate(value, self.inertia_estimate)
            elif kind == "acted" and value is not None:
                value = gain_scalar(f.name, value)
            elif kind == "flag" and not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{f.name!r}: expected true or false, found {value!r}")
            elif kind == "vector":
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
        """The parameter keys :meth:`from_params` accepts (not the ``acted`` records)."""
        return tuple(f.name for f in fields(cls) if f.metadata.get("kind") != "acted")

    @classmethod
    def from_params(cls, params: Mapping[str, Any]):
        """Gains from a scenario's params block; missing keys take the defaults.

        Raises ValueError naming the key for an unknown key, a wrong length or type, or a
        value out of range.
        """
        reject_unknown_keys(params, cls.keys())
        if "H_bar" in params:  # a parameter H_bar is the diagonal (the full matrix is nominal_model's)
            gain_vector("H_bar", params["H_bar"])
        return cls(**params)


def _inertia_estimate(value: Any, estimate: str) -> np.ndarray:
    """H_bar as given: N_COORDS numbers > 0, or (``nominal_model``, the matrix that acts) a
    finite (N_COORDS, N_COORDS) matrix; read-only. ValueError naming H_bar otherwise."""
    if estimate == "nominal_model" and np.ndim(value) == 2 and not _has_bool(value):
        arr = np.array(value, dtype=float)
        if arr.shape != (N_COORDS, N_COORDS) or not np.isfinite(arr).all():
            raise ValueError(f"'H_bar': expected a finite ({N_COORDS}, {N_COORDS}) matrix, found shape {arr.shape}")
        arr.setflags(write=False)
        return arr
    return gain_vector("H_bar", value)


# ------------------------------------------------------------------------------ controller
class TDEController:
    r"""TDE control of the 7 coordinates q = (theta_b, q_a1..3, q_b1..3) (docs/model/dual-arm.md).

    Plant (the paper's eq. 4 in the form of docs/model/dual-arm.md; Gamma lumps everything but the constant estimate
    :math:`\bar H`): :math:`\bar H \ddot q + \Gamma(t) = \tau`. With the desired motion
    :math:`(q_d, \dot q_d, \ddot q_d)` and L the control period:

    .. math::

        e &= q_d - q, \qquad s = \dot e + K_\lambda e                        && (5) \\
        \hat\Gamma(t) &= \tau(t-L) - \bar H \ddot q(t-L)                    && (7) \\
        \tau(t) &= \hat\Gamma(t) + \bar H\,(\ddot q_d + K_\lambda \dot e + \beta s)   && (8)

    If :math:`\hat\Gamma = \Gamma` the closed loop is :math:`\dot s = -\beta s`, i.e. the
    paper's eq. (9) :math:`\ddot e + (K_\lambda + \beta)\dot e + \beta K_\lambda e = 0`. (The paper's
    Gamma is in acceleration units, :math:`\ddot q = \bar H^{-1}\tau + \Gamma`; docs/model/dual-arm.md's,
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
      under the held :math:`\tau_{k-1}`: ``tsrsim.core.loop`` calls ``mj_forward`` after the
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
    ``control_dt`` (checked, relative tolerance 1e-6). A rejected step changes nothing.

    **Implementation.** The law is :func:`controllers.dual_arm.tde_law.tde_step`, compiled, over two
    named records: ``constants`` (packed here from the gains and the desired motion) and
    ``law_state`` (what the law carries between steps; :meth:`state` shows it). A
    :class:`~controllers.dual_arm.desired_motion.QuinticRateDecay` or
    :class:`~controllers.dual_arm.desired_motion.BudgetedRateDecay` (exactly those classes) is
    evaluated inside that step; any other ``desired`` is evaluated here first.

    Args:
      gains: the gains (:class:`TDEGains`).
      desired: reference generator with ``evaluate(t) -> (q_d, qd_d, qdd_d)`` (e.g.
        :class:`~controllers.dual_arm.desired_motion.QuinticRateDecay`); an ``evaluate_into`` method,
        if present, is used to avoid allocations.
      control_dt: control period L, s.
      n: number of coordinates (7).
      H_matrix: full (n, n) inertia estimate replacing the diagonal ``gains.H_bar``, or None.
    """

    name = "tde"
    #: keys of :meth:`state`, in order (fields of the law's state record)
    _state_keys = ("e", "e_dot", "s", "q_d", "qd_d", "qdd_d", "Gamma_hat", "qdd_prev")
    #: the part of :meth:`state` logged every control step (the rest is for inspection)
    log_keys = ("e", "e_dot", "s", "q_d", "qd_d")

    def __init__(self, gains: TDEGains, desired, control_dt: float, n: int = N_COORDS,
                 H_matrix: np.ndarray | None = None):
        if not isinstance(gains, TDEGains):
            raise TypeError(f"gains: expected TDEGains, found {type(gains).__name__}")
        L = float(control_dt)
        if not (math.isfinite(L) and L > 0.0):
            raise ValueError(f"control_dt: expected a finite control period > 0 s, found {control_dt!r}")
        if gains.H_bar.shape not in ((n,), (n, n)):
            raise ValueError(f"gains: expected {n} entries per gain (n = {n}), found {gains.H_bar.shape[0]}")
        if H_matrix is None and gains.H_bar.ndim == 2:  # the gains carry the full estimate
            H_matrix = gains.H_bar
        self.gains = gains
        self.control_dt = L
        self.n = n
        self._shape = (n,)
        if H_matrix is not None:
            H_matrix = np.array(H_matrix, dtype=float)
            if H_matrix.shape != (n, n) or not np.isfinite(H_matrix).all():
                raise ValueError(f"H_matrix: expected a finite ({n}, {n}) matrix, found shape {H_matrix.shape}")
            H_matrix.setflags(write=False)
        #: the inertia estimate that acts: the full matrix, or the diagonal gains.H_bar
        self.H_bar = gains.H_bar if H_matrix is None else H_matrix
        self.constants = np.zeros(1, law.constants_dtype(n))
        self.law_state = np.zeros(1, law.state_dtype(n))
        c = self.constants[0]
        c["L"], c["inv_L"], c["dt_tol"] = L, 1.0 / L, 1e-6 * L
        c["exact"] = self._exact = gains.acceleration == "exact"
        c["full_H"] = H_matrix is not None
        c["K_lambda"], c["beta"] = gains.K_lambda, gains.beta
        if H_matrix is not None:
            c["H"] = H_matrix
        else:
            c["H_diag"] = gains.H_bar
        self._pack_gains(c)
        self.desired = desired  # (packs a quintic's q0, qd0, T_d)
        self._bind()
        self.reset()

    def _pack_gains(self, c) -> None:
        """Hook for subclasses: their constants into the record ``c``."""

    def _bind(self) -> None:
        """Views of the state record used every step (rebuilt after a copy or unpickling)."""
        st = self.law_state[0]
        self._st = st
        self._tau = st["tau_prev"]
        self._q_d, self._qd_d, self._qdd_d = st["q_d"], st["qd_d"], st["qdd_d"]
        self._state_views = tuple((k, st[k]) for k in self._state_keys)
        # the logged vectors are the first fields of the state vectors: one contiguous span
        # (a subclass logging other keys has none: its log takes the state's dicts)
        self._log_span = None
        if tuple(self.log_keys) == law.STATE_VECTORS[:len(self.log_keys)]:
            start = self.law_state.dtype.fields["e"][1]
            span = self.law_state.view(np.uint8)[start:start + 8 * self.n * len(self.log_keys)]
            self._log_span = span.view(np.float64)

    def __getstate__(self):  # views do not survive copy/pickle as views
        state = self.__dict__.copy()
        for name in ("_st", "_tau", "_q_d", "_qd_d", "_qdd_d", "_log_span", "_state_views"):
            state.pop(name, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._bind()

    @property
    def desired(self):
        """The reference generator (assigning one re-packs its constants)."""
        return self._desired

    @desired.setter
    def desired(self, desired) -> None:
        c = self.constants[0]
        budgeted = type(desired) is BudgetedRateDecay
        quintic = budgeted or type(desired) is QuinticRateDecay
        if budgeted and desired.inv_budget.shape != self._shape:
            raise ValueError(f"desired.inv_budget: expected shape {self._shape}, found {desired.inv_budget.shape}")
        self._desired = desired
        self._evaluate_into = None if quintic else getattr(desired, "evaluate_into", None)
        self._desired_given = not quintic
        c["desired"] = law.DESIRED_BUDGETED if budgeted else law.DESIRED_QUINTIC if quintic else law.DESIRED_GIVEN
        if quintic:
            c["T_d"], c["q0"], c["qd0"] = desired.T_d, desired.q0, desired.qd0
        if budgeted:
            c["inv_T"], c["sigma_min"] = 1.0 / desired.T_d, desired.T_d / desired.T_max
            c["inv_budget"] = desired.inv_budget
            self._reset_phase()

    def _reset_phase(self) -> None:
        """The BudgetedRateDecay's phase at its start: x = 0, sigma = 1, c_q = 0, c_qd = 1."""
        st = self.law_state[0]
        st["x"], st["sigma"], st["c_q"], st["c_qd_prev"] = 0.0, 1.0, 0.0, 1.0

    # -------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget the history: the next step is a first step (tau(t-L) = qdd(t-L) = 0)."""
        self.law_state.fill(0)
        self.law_state[0]["t_prev"] = math.nan
        self._history = False  # (mirrors law_state.has_history, cheaper to read)
        if self.constants[0]["desired"] == law.DESIRED_BUDGETED:
            self._reset_phase()

    def state(self) -> dict[str, np.ndarray]:
        """Copies of e, e', s, q_d, qd_d, qdd_d, Gamma_hat and qdd(t-L) of the last step.

        (TDE-ASMC adds k, the gains used in the last command, k_dot and sgn_delta(s).)
        """
        return {k: v.copy() for k, v in self._state_views}

    def log_into(self, out: np.ndarray) -> None:
        """Write the :attr:`log_keys` values of :meth:`state`, flattened in key order, into
        ``out`` (1-D, contiguous): what the log writer records each step, without the dict.
        ValueError where the logged keys are not the state's first vectors (a subclass's own
        ``log_keys``): the writer then logs the dicts."""
        if self._log_span is None:
            raise ValueError(f"{type(self).__name__}.log_keys {self.log_keys} are not one span of the state")
        out[...] = self._log_span

    def record_applied(self, tau_applied) -> None:
        """Use ``tau_applied`` (N m, e.g. after saturation) as tau(t-L) at the next step."""
        u = tau_applied
        if type(u) is not np.ndarray or u.dtype != np.float64:
            u = np.asarray(u, dtype=float)
        if u.shape != self._shape:
            raise ValueError(f"tau_applied: expected shape {self._shape}, found {u.shape}")
        self._tau[...] = u

    # --------------------------------------------------------------------------- law
    def step(self, t: float, measurement: JointMeasurement) -> np.ndarray:
        """The command tau(t) (N m, shape (n,), a new array) for the measurement at ``t`` (s)."""
        q, qd = measurement.q, measurement.qd
        shape = self._shape
        if q.shape != shape or qd.shape != shape:
            raise ValueError(
                f"measurement: expected q and qd of shape {shape}, found {q.shape} and {qd.shape}"
            )
        history = self._history
        qdd = qd  # unused unless exact
        if self._exact and history:
            qdd = measurement.qdd
            if qdd is None or qdd.shape != shape:
                self._check_period(t)  # (the period is reported first)
                raise ValueError(
                    "measurement.qdd: acceleration='exact' expects the simulator's accelerations "
                    f"of shape {shape}, found {None if qdd is None else qdd.shape}"
                )
        if not history:
            self._check_names(measurement)
        tk = t if type(t) is float else float(t)
        if self._desired_given:
            self._evaluate_desired(tk)
        code = law.tde_step(tk, q, qd, qdd, self.constants, self.law_state)
        if code:
            self._raise(code, tk)
        self._history = True
        return self._tau.copy()

    def _evaluate_desired(self, t) -> None:
        """A ``desired`` of another class into the state's q_d, qd_d, qdd_d (period checked
        first, so that a rejected step changes nothing)."""
        if self._history:
            self._check_period(t)
        if self._evaluate_into is not None:
            self._evaluate_into(t, self._q_d, self._qd_d, self._qdd_d)
        else:
            self._q_d[:], self._qd_d[:], self._qdd_d[:] = self.desired.evaluate(t)

    def _check_period(self, t) -> None:
        t_prev = float(self._st["t_prev"])
        if abs(t - t_prev - self.control_dt) > self.constants[0]["dt_tol"]:
            raise ValueError(
                f"t: expected {t_prev + self.control_dt!r} (previous step + control_dt), found {t!r}"
            )

    def _raise(self, code: int, t) -> None:
        if code == law.ERR_PERIOD:
            self._check_period(t)
        elif code == law.ERR_TIME:
            self.desired.coefficients(t)  # raises its own ValueError
        raise RuntimeError(f"TDE law: unexpected return code {code} at t = {t!r}")

    def _check_names(self, measurement: JointMeasurement) -> None:
        names = getattr(measurement, "names", ())
        if names and self.n == N_COORDS and tuple(names) != COORD_NAMES:
            raise ValueError(f"measurement.names: expected {COORD_NAMES}, found {tuple(names)}")

# ------------------------------------------------------------------ shared factory parts
#: the factories' keys of the desired motion (beside the gains)
DESIRED_KEYS = ("T_d", "fit_T_d", "torque_budget")
#: default fraction of each torque limit the planned motion's peak may use
DEFAULT_TORQUE_BUDGET = 0.8


class TorqueBudgetWarning(UserWarning):
    """The requested detumble time asks for more torque than the actuators' limits give."""


@dataclass(frozen=True)
class DetumblePlan:
    """The desired motion's detumble time as requested and as it acts (see :func:`plan_detumble`)."""

    T_requested: float
    T_d: float
    T_feasible: float  # 0.0 without a finite limit
    axis: int | None  # the coordinate whose limit sets T_feasible


def pop_detumble_time(params: dict[str, Any]) -> float:
    """Remove and validate ``T_d`` (s) from ``params``; the default if absent."""
    return gain_scalar("T_d", params.pop("T_d", DEFAULT_T_D))


def pop_desired_params(params: dict[str, Any]) -> tuple[float, bool, float]:
    """Remove and validate ``T_d`` (s), ``fit_T_d`` and ``torque_budget`` from ``params``."""
    T_d = pop_detumble_time(params)
    fit = params.pop("fit_T_d", True)
    if not isinstance(fit, bool):
        raise ValueError(f"'fit_T_d': expected true or false, found {fit!r}")
    budget = gain_scalar("torque_budget", params.pop("torque_budget", DEFAULT_TORQUE_BUDGET))
    if budget > 1.0:
        raise ValueError(f"'torque_budget': expected a fraction of the torque limits in (0, 1], found {budget!r}")
    return T_d, fit, budget


def plan_detumble(context: ControllerContext, controller: str, T_d: float, fit: bool,
                  budget: float) -> DetumblePlan:
    """The detumble time of the desired motion within the torque limits (docs/model/dual-arm.md + limits).

    The feasible T_d (:func:`controllers.dual_arm.desired_motion.detumble_time_for_torques`) uses the
    initial generalized momenta p0 = M_nom qd(0) of the NOMINAL model (the only model the
    controller has; for the nominal target p0[0] is the compound system's angular momentum)
    and the limits of ``context.extra["torque_limit"]`` (inf where unlimited; absent:
    unlimited). Where the requested ``T_d`` is shorter, a :class:`TorqueBudgetWarning` says so
    at construction and names the feasible T_d; ``fit`` (default) then uses it, otherwise
    the requested one stays (and the actuators saturate).
    """
    limit = context.extra.get("torque_limit")
    if limit is None or not np.isfinite(np.asarray(limit, dtype=float)).any():
        return DetumblePlan(T_d, T_d, 0.0, None)
    M = context.extra.get("effective_inertia_nominal")
    if M is None:
        raise ValueError("'T_d': planning within the torque limits needs the system's effective_inertia_nominal")
    p0 = np.asarray(M, dtype=float) @ np.asarray(context.initial.qd, dtype=float)
    T_feas, i = detumble_time_for_torques(p0, limit, budget)
    if T_feas <= T_d:
        return DetumblePlan(T_d, T_d, T_feas, i)
    names = tuple(context.actuator_names)
    need = QUINTIC_PEAK_RATE * abs(p0[i]) / T_d
    what = (f"controller {controller!r}: T_d = {T_d:g} s asks for about {need:.3g} N m of "
            f"{names[i] if i < len(names) else i} (limit {float(limit[i]):g} N m, torque_budget {budget:g}); "
            f"the feasible T_d within the torque limits is {T_feas:.4g} s")
    warnings.warn(what + ("; the reference slows down to at most that where the commands reach the budget "
                          "(fit_T_d: false keeps the requested T_d)" if fit else
                          "; keeping the requested T_d (fit_T_d: false): expect saturation"),
                  TorqueBudgetWarning, stacklevel=2)
    return DetumblePlan(T_d, T_feas if fit else T_d, T_feas, i)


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
    """The full H_bar of ``inertia_estimate="nominal_model"`` (None for ``diagonal``).

    A parameter the chosen estimate does not use, given explicitly in ``context.params``, is
    a ValueError naming it and the option that makes it act (it would be silently ignored).
    """
    given = context.params or {}
    if gains.inertia_estimate == "diagonal":
        if "H_bar_scale" in given:
            raise ValueError("'H_bar_scale': not used by inertia_estimate 'diagonal' (H_bar acts); "
                             "give inertia_estimate: nominal_model for H_bar_scale to act")
        return None
    if "H_bar" in given:
        raise ValueError(f"'H_bar': not used by inertia_estimate {gains.inertia_estimate!r} (the default, "
                         "from gain_set 'tuned': H_bar_scale x the nominal effective inertia); give "
                         "inertia_estimate: diagonal (or gain_set: paper) for H_bar to act")
    M = context.extra.get("effective_inertia_nominal")
    if M is None:
        raise ValueError("'inertia_estimate': nominal_model needs the system's effective_inertia_nominal")
    return gains.H_bar_scale * np.asarray(M, dtype=float)


def desired_from_context(context: ControllerContext, T_d, plan: DetumblePlan | None = None,
                         budget: float = DEFAULT_TORQUE_BUDGET) -> QuinticRateDecay:
    """docs/model/dual-arm.md desired motion: the initial rates decay to zero over ``T_d`` seconds; with a
    ``plan`` whose limits do not allow ``T_d`` (and ``fit_T_d``), the same decay on a phase
    that slows down to keep the commands within ``budget`` x the limits, never slower than
    the plan's feasible T_d (:class:`~controllers.dual_arm.desired_motion.BudgetedRateDecay`)."""
    q0, qd0 = context.initial.q, context.initial.qd
    if plan is None or plan.T_d <= plan.T_requested:
        return QuinticRateDecay(q0, qd0, T_d if plan is None else plan.T_d)
    limit = np.asarray(context.extra["torque_limit"], dtype=float)
    inv_budget = np.where(np.isfinite(limit), 1.0 / (budget * limit), 0.0)
    return BudgetedRateDecay(q0, qd0, plan.T_requested, plan.T_d, inv_budget)


def acted_gains(gains: TDEGains, H_matrix: np.ndarray | None, plan: DetumblePlan, **changes) -> TDEGains:
    """``gains`` as they act: the full inertia estimate in H_bar where one is used, the
    detumble time that acts, and ``changes`` (what the controller reports, e.g. in a log)."""
    if H_matrix is not None:
        changes["H_bar"] = H_matrix
    return dataclasses.replace(gains, T_d=plan.T_requested if plan.T_d > plan.T_requested else plan.T_d,
                               T_d_max=plan.T_d, **changes)


@register("tde", systems=("dual_arm",), summary="time-delay estimation control (the paper, eq. 7-8)")
def _make(context: ControllerContext) -> TDEController:
    check_dual_arm_context(context, "tde")
    params = dict(context.params or {})
    reject_unknown_keys(params, TDEGains.keys() + DESIRED_KEYS + ("gain_set",))
    T_d, fit, budget = pop_desired_params(params)
    base = pop_gain_set(params, TDE_GAIN_SETS)
    gains = TDEGains.from_params({**base, **params})
    H = inertia_matrix_from_context(context, gains)
    plan = plan_detumble(context, "tde", T_d, fit, budget)
    return TDEController(acted_gains(gains, H, plan), desired_from_context(context, T_d, plan, budget),
                         context.control_dt, N_COORDS, H_matrix=H)
