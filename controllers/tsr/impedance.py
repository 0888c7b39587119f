"""Position-based impedance control (PBIC) outer loop of the TSR capture (the chapter, eq. 9.28-9.30, docs/model/tsr.md).

One second-order filter per contact place ``i = 1..7`` on the pose ``(x, y, psi)`` (orbital
frame, m, m, rad)::

    M_d e_i'' + B_d e_i' + K_d e_i = -F_ei            (9.28)
    x_d = x_r + sum_i e_i                             (9.30)

``F_ei = (F_x, F_y, M_z)`` of place i, orbital axes (N, N, N m): the wrench the GRIPPER exerts
on the TARGET (``TSRMeasurement.contact_wrench_O``), moment about the capture-area centre.
With that sign the filter yields: a gripper pushing the target toward +x (F_x > 0, the target
pushing back on the gripper toward -x) moves the desired pose toward -x, away from the target;
a constant push settles at ``e = -F / K_d``.

Also the 3-vector validation shared by the TSR capture laws (:func:`vector3`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numpy as np
from scipy.linalg import expm

from controllers.params import reject_unknown_keys

__all__ = [
    "N_PLACES",
    "POSE_NAMES",
    "ImpedanceFilter",
    "ImpedanceGains",
    "vector3",
]

#: contact places of the gripper (docs/model/tsr.md: 6 finger links + the front plane)
N_PLACES = 7
#: components of the pose x = (x, y, psi) the filters act on, orbital frame
POSE_NAMES = ("x", "y", "psi")

_BOUNDS = {
    "positive": ("finite, > 0", lambda a: np.isfinite(a) & (a > 0.0)),
    "nonnegative": ("finite, >= 0", lambda a: np.isfinite(a) & (a >= 0.0)),
}


def vector3(key: str, value: Any, names: tuple[str, ...], bound: str = "positive") -> np.ndarray:
    """``value`` (3 numbers, one per entry of ``names``; one number = the same for all) as a
    read-only float array; ValueError naming ``key``, the entry and what was expected."""
    words, test = _BOUNDS[bound]
    expected = f"3 {words} numbers (one per {', '.join(names)}) or one such number"
    if isinstance(value, (str, bytes, bool)) or (
        isinstance(value, (list, tuple)) and any(isinstance(v, (bool, np.bool_)) for v in value)
    ):
        raise ValueError(f"{key!r}: expected {expected}, found {value!r}")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{key!r}: expected {expected}, found {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ValueError(f"{key!r}: expected {expected}, found {value!r}")
    bad = ~test(arr)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{key!r}: expected {expected}, found {arr[i]!r} for {names[i]}")
    arr.setflags(write=False)
    return arr


def _vec_field(default, bound: str, doc: str):
    return field(default_factory=lambda: np.array(default, dtype=float),
                 metadata={"bound": bound, "doc": doc})


@dataclass(frozen=True, eq=False)
class ImpedanceGains:
    """Diagonal impedance M_d, B_d, K_d on (x, y, psi) (docs/model/parameters.md = the chapter's Table 9.1)."""

    M_d: np.ndarray = _vec_field((1.0, 1.0, 1.0), "positive", "desired inertia, kg (x, y), kg m^2 (psi)")
    B_d: np.ndarray = _vec_field((5.0, 5.0, 5.0), "nonnegative", "desired damping, N s/m, N m s/rad")
    K_d: np.ndarray = _vec_field((100.0, 100.0, 100.0), "positive", "desired stiffness, N/m, N m/rad")

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, vector3(f.name, getattr(self, f.name), POSE_NAMES, f.metadata["bound"]))

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "ImpedanceGains":
        """Gains from a params block (missing keys: defaults); ValueError names a bad key."""
        reject_unknown_keys(params, cls.keys())
        return cls(**params)


class ImpedanceFilter:
    r"""The 7 filters of eq. (9.28), discretised exactly for a zero-order-hold force.

    Per place i and pose component j, state :math:`z = (e, \dot e)`,
    :math:`\dot z = A z + b F`, :math:`A = [[0, 1], [-K/M, -B/M]]`, :math:`b = (0, -1/M)`.
    With :math:`F` held over the control period L:
    :math:`z_{k+1} = A_d z_k + b_d F_k`, :math:`[A_d\ b_d] ` from
    :math:`\exp([[A, b], [0, 0]]\,L)` (computed once, at construction). The sampled response
    equals the continuous one at every sample: no discretisation error.

    :meth:`update` at :math:`t_k` takes the wrenches :math:`F_k`, returns the sums over the
    places of :math:`e(t_k)`, :math:`\dot e(t_k)` and
    :math:`\ddot e(t_k) = M^{-1}(-F_k - B \dot e - K e)` (the exact continuous values at
    :math:`t_k`, what the reference chain rule needs), then advances the state to
    :math:`t_{k+1}` with :math:`F_k` held. So the state at :math:`t_k` depends on forces
    up to :math:`t_{k-1}`, and :math:`F_k` reaches the pose only through :math:`\ddot e`.

    Attributes (explicit state, shape (7, 3), rows = places, columns = x, y, psi):
      e, e_dot: per-place modification and its rate at the time of the next update.
    """

    def __init__(self, gains: ImpedanceGains, control_dt: float, n_places: int = N_PLACES):
        if not isinstance(gains, ImpedanceGains):
            raise TypeError(f"gains: expected ImpedanceGains, found {type(gains).__name__}")
        L = float(control_dt)
        if not (math.isfinite(L) and L > 0.0):
            raise ValueError(f"control_dt: expected a finite control period > 0 s, found {control_dt!r}")
        self.gains = gains
        self.control_dt = L
        self.n_places = int(n_places)
        ad = np.empty((2, 2, 3))
        bd = np.empty((2, 3))
        for j in range(3):
            M, B, K = gains.M_d[j], gains.B_d[j], gains.K_d[j]
            aug = np.array([[0.0, 1.0, 0.0], [-K / M, -B / M, -1.0 / M], [0.0, 0.0, 0.0]])
            E = expm(aug * L)
            ad[:, :, j] = E[:2, :2]
            bd[:, j] = E[:2, 2]
        self._ad, self._bd = ad, bd
        self._inv_M = 1.0 / gains.M_d
        self._B_over_M = gains.B_d / gains.M_d
        self._K_over_M = gains.K_d / gains.M_d
        self._shape = (self.n_places, 3)
        self.e = np.zeros(self._shape)
        self.e_dot = np.zeros(self._shape)
        self._sum_e, self._sum_ed, self._sum_edd = np.zeros(3), np.zeros(3), np.zeros(3)
        self._at_rest = True  # state exactly 0: update's fast path while there is no contact

    def reset(self) -> None:
        """All modifications and rates back to 0 (no contact history)."""
        for a in (self.e, self.e_dot, self._sum_e, self._sum_ed, self._sum_edd):
            a.fill(0.0)
        self._at_rest = True

    def update(self, wrenches_O) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sums over places of (e, e', e'') at the current sample (each (3,): m, m, rad and
        rates; views of internal arrays, overwritten at the next call), then advance the
        filters one control period with ``wrenches_O`` ((7, 3), N, N, N m) held."""
        F = np.asarray(wrenches_O, dtype=float)
        if F.shape != self._shape:
            raise ValueError(f"contact_wrench_O: expected shape {self._shape}, found {F.shape}")
        if self._at_rest:
            if not F.any():  # no contact and no history: every sum stays exactly 0
                return self._sum_e, self._sum_ed, self._sum_edd
            self._at_rest = False
        e, ed = self.e, self.e_dot
        e.sum(axis=0, out=self._sum_e)
        ed.sum(axis=0, out=self._sum_ed)
        # e'' of the sums: the filters are linear with equal gains, so the sum obeys (9.28)
        # with the summed wrench.
        edd = self._sum_edd
        np.multiply(F.sum(axis=0), -self._inv_M, out=edd)
        edd -= self._B_over_M * self._sum_ed
        edd -= self._K_over_M * self._sum_e
        ad, bd = self._ad, self._bd
        e_new = ad[0, 0] * e + ad[0, 1] * ed + bd[0] * F
        ed *= ad[1, 1]
        ed += ad[1, 0] * e
        ed += bd[1] * F
        e[...] = e_new
        return self._sum_e, self._sum_ed, self._sum_edd

    def sums(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The (e, e', e'') sums returned by the last :meth:`update` (zeros before any)."""
        return self._sum_e, self._sum_ed, self._sum_edd
