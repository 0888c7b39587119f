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
about ``K_j / M_jj``. The seed's ``K = (0.3, 4.5, 0.3)`` has no units. Read literally (N s/m,
N s/rad, N m s/rad: ``K_units: absolute``, and what :class:`TCController` takes) that is
``0.3 / 27`` (l), ``4.5 / 5087`` (alpha: 9e-4 1/s at 200 m) and ``0.3 / 2.6`` (psi) per second,
far slower than the seed's own settling times; the factories (``controllers.make("tc" | "artc")``)
read it per unit mass by default (``K_units: per_unit_mass``): ``K * diag(M0)`` at the desired
state at t = 0, so r decays at 0.3, 4.5 and 0.3 1/s (:func:`build_parts`; docs/decisions.md,
"The units of the seed's K").

``step`` must be called once per control period (the impedance filters are discretised for
it): consecutive times differ by ``control_dt`` (checked, relative tolerance 1e-6).

**Compiled step.** By default (``kernel=True``) steps 1-5, and ARTC's terms, run in two numba
kernels (:func:`_law_terms`, :func:`_law_command`) on preallocated state, around the numpy
calls whose rounding a loop would not reproduce (the BLAS products ``M0 v``, ``N0 w``,
ARTC's ``Theta^T Phi``, ``r . r`` and numpy's ``exp``), called as the numpy path calls them.
The numpy path (``kernel=False``: :mod:`controllers.impedance`, :mod:`controllers.tsr_reference`,
``reduced_model.seed_form``, :mod:`controllers.allocator`, :mod:`controllers.rbf`,
:func:`controllers.artc.adaptive_step`) stays the reference: the kernels follow it operation
by operation (``math.hypot`` as CPython computes it, ``**`` through libm's ``pow``), so the
two give the same bits (tests/test_tsr_controller_kernels.py). Both share the state, so a
controller can switch between them at any step; the kernels run when the parts are the stock
classes (else the numpy path runs) and read the gains, nominal model, ``h``, impedance,
allocator (and ARTC's network) as they were at construction, the last :meth:`reset` or
``kernel`` assignment.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numba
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


# --------------------------------------------------------------------------- compiled step
# The step in two kernels around the numpy calls whose rounding a loop would not reproduce
# (BLAS dot products, numpy's SIMD exp): _law_terms (steps 1-4 up to the matrix products,
# and Phi's exponents), then, in TCController._step_kernel, np.dot(M0, v), N0 @ w and for
# ARTC np.exp, np.dot(Phi, Theta), r @ r exactly as the numpy path calls them, then
# _law_command (the sum, ARTC's terms and adaptation, allocation).
#
# P (float64): the law's constants, filled by TCController._pack (None limits: inf).
_P_LAM, _P_K, _P_DB0, _P_H, _P_NOM, _P_DT = 0, 3, 6, 8, 10, 18  # NOM: TSRParams._args (8)
_P_AD, _P_BD = 19, 31  # impedance A_d entries 00, 01, 10, 11 and b_d 0, 1 (3 each, per pose axis)
_P_INV_M, _P_B_M, _P_K_M = 37, 40, 43
_P_ALLOC, _P_T_MIN, _P_T_MAX, _P_F_MAX, _P_TAU_MAX = 46, 54, 55, 56, 57  # ALLOC: allocator's _args
_P_TWO, _P_THREE = 58, 59  # the exponents 2 and 3 at run time: libm pow, as Python's ** calls it
_P_ARTC, _P_ETA, _P_INV_EPS, _P_F_RHO, _P_K_RHO, _P_Y0, _P_INV_S = 60, 61, 64, 67, 68, 69, 75
_P_SIZE = 81
# S (float64): the last step's values (TCController._x_d ... are views of it); L: l_r of an error
_S_X_D, _S_XI_D, _S_XID_D, _S_XIDD_D, _S_E, _S_ED, _S_R, _S_Q, _S_U = 0, 3, 6, 9, 12, 15, 18, 21, 24
_S_RHO, _S_ETA, _S_L = 28, 31, 34
_S_SIZE = 35
# X (float64): the step's intermediates: M0, N0 (3 x 3 row-major), G0, v = xi_d'' + Lambda e',
# w = xi_d' + Lambda e, N0 w, and (xi_d, xi_d', xi_d'') until the command is made
_X_M0, _X_N0, _X_G0, _X_V, _X_W, _X_NW, _X_XI_D = 0, 9, 18, 21, 24, 27, 30
_X_SIZE = 39
# R (n, 7), one row per RBF neuron: centre (6 columns), -1 / (2 sigma^2)
_R_COLS = 7
_NO_THETA = np.zeros((0, 3))
_NO_RBF = np.zeros((0, _R_COLS))
_NO_PHI = np.zeros(0)
# return codes of the kernels: the error the numpy path raises at the same point
_OK, _ERR_L_R, _ERR_ZERO_L, _ERR_ALLOC_L = 0, 1, 2, 3


@numba.njit(cache=True, inline="always")
def _two_product(a, b):  # pragma: no cover - jitted
    """``(a b, a b - fl(a b))`` exactly (Dekker; what CPython's fma-based dl_mul gives)."""
    p = a * b
    c = 134217729.0 * a  # 2^27 + 1: Veltkamp split
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@numba.njit(cache=True, inline="always")
def _hypot(x, y):  # pragma: no cover - jitted
    """``math.hypot(x, y)`` to the last bit: CPython's vector_norm (lossless scaling, exact
    squares, compensated sum, one differential correction), not libm's hypot."""
    x, y = abs(x), abs(y)
    if math.isinf(x) or math.isinf(y):
        return math.inf
    if math.isnan(x) or math.isnan(y):
        return math.nan
    mx = x if x > y else y
    if mx == 0.0:
        return mx
    factor = 1.0
    _, max_e = math.frexp(mx)
    if max_e < -1023:  # subnormal: lift to normal numbers first (CPython recurses once)
        factor = 2.2250738585072014e-308  # DBL_MIN
        x, y, mx = x / factor, y / factor, mx / factor
        _, max_e = math.frexp(mx)
    scale = math.ldexp(1.0, -max_e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (x, y):
        v = v * scale
        hi, lo = _two_product(v, v)
        total = csum + hi
        frac2 += (csum - total) + hi
        csum = total
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _two_product(-h, h)
    total = csum + hi
    frac2 += (csum - total) + hi
    csum = total
    frac1 += lo
    v = csum - 1.0 + (frac1 + frac2)
    h += v / (2.0 * h)
    return factor * (h / scale)


@numba.njit(cache=True)
def _law_terms(xi, xid, rh, vh, ah, psi_t, psid_t, psidd_t, F, P, S, Z, X, R,
               phi):  # pragma: no cover - jitted
    """Steps 1-4 of the module docstring up to the matrix products, for the measurement (xi,
    xid (3,); handle r, v, a (>= 2,); target yaw, rate, acceleration; wrenches F
    (n_places, 3)).

    Advances the impedance buffer Z (``ImpedanceFilter._z``) in place, writes x_d, e, e', r
    to S and M0, N0, G0, v, w, xi_d (and derivatives) to X; for ARTC (``P[_P_ARTC]``) also
    ``phi[i] = -|y - C_i|^2 / (2 sigma_i^2)`` (R: centres, -1 / (2 sigma^2)), the exponent of
    Phi. Returns ``_OK`` or the code of the numpy path's error, its side effects done. Each
    block follows its numpy counterpart operation by operation (named in the comments).
    """
    # 1. PBIC (9.28), ImpedanceFilter.update: sums at t_k, then advance with F_k held
    n_pl = F.shape[0]
    z_se, z_sed, z_sedd, z_sf, z_flag = 2 * n_pl, 2 * n_pl + 1, 2 * n_pl + 2, 2 * n_pl + 3, 2 * n_pl + 4
    moving = True
    if Z[z_flag, 0] != 0.0:  # at rest: stays so (sums exactly 0) until a wrench is nonzero
        moving = False
        for i in range(n_pl):
            for j in range(3):
                if F[i, j] != 0.0:
                    moving = True
        if moving:
            Z[z_flag, 0] = 0.0
    if moving:
        for j in range(3):
            se, sed, sf = Z[0, j], Z[n_pl, j], F[0, j]  # numpy's order: row by row
            for i in range(1, n_pl):
                se += Z[i, j]
                sed += Z[n_pl + i, j]
                sf += F[i, j]
            edd = sf * -P[_P_INV_M + j]
            edd -= P[_P_B_M + j] * sed
            edd -= P[_P_K_M + j] * se
            Z[z_se, j], Z[z_sed, j], Z[z_sedd, j], Z[z_sf, j] = se, sed, edd, sf
            a00, a01, a10, a11 = P[_P_AD + j], P[_P_AD + 3 + j], P[_P_AD + 6 + j], P[_P_AD + 9 + j]
            b0, b1 = P[_P_BD + j], P[_P_BD + 3 + j]
            for i in range(n_pl):
                ei, edi, fi = Z[i, j], Z[n_pl + i, j], F[i, j]
                Z[i, j] = a00 * ei + a01 * edi + b0 * fi
                Z[n_pl + i, j] = edi * a11 + a10 * ei + b1 * fi
    # x_d = x_r + sum_i e_i (9.30) and its derivatives, tsr_reference.capture_pose
    x, y, psi = rh[0] + Z[z_se, 0], rh[1] + Z[z_se, 1], psi_t + Z[z_se, 2]
    vx, vy, psid = vh[0] + Z[z_sed, 0], vh[1] + Z[z_sed, 1], psid_t + Z[z_sed, 2]
    acx, acy, psidd = ah[0] + Z[z_sedd, 0], ah[1] + Z[z_sedd, 1], psidd_t + Z[z_sedd, 2]
    S[_S_X_D], S[_S_X_D + 1], S[_S_X_D + 2] = x, y, psi

    # 2. desired TSR state (9.43-9.46), tsr_reference.reference
    cx, cy = P[_P_DB0] + P[_P_H], P[_P_DB0 + 1] + P[_P_H + 1]
    cs, sn = math.cos(psi), math.sin(psi)
    px, py = cs * cx - sn * cy, sn * cx + cs * cy
    jx, jy = -py, px
    Lx, Ly = x - px, y - py
    l_r = _hypot(Lx, Ly)
    if not l_r > 0.0:
        S[_S_L] = l_r
        return _ERR_L_R
    erx, ery = Lx / l_r, Ly / l_r
    eax, eay = -ery, erx
    Ldx, Ldy = vx - psid * jx, vy - psid * jy
    Lddx = acx - psidd * jx + psid * psid * px
    Lddy = acy - psidd * jy + psid * psid * py
    ld = Ldx * erx + Ldy * ery
    alphad = (Ldx * eax + Ldy * eay) / l_r
    ldd = Lddx * erx + Lddy * ery + l_r * alphad * alphad
    alphadd = (Lddx * eax + Lddy * eay - 2.0 * ld * alphad) / l_r
    alpha_r = math.atan2(Ly, Lx)
    X[_X_XI_D], X[_X_XI_D + 1], X[_X_XI_D + 2] = l_r, alpha_r, psi
    X[_X_XI_D + 3], X[_X_XI_D + 4], X[_X_XI_D + 5] = ld, alphad, psid
    X[_X_XI_D + 6], X[_X_XI_D + 7], X[_X_XI_D + 8] = ldd, alphadd, psidd

    # 3. errors (9.33-9.34), angles the short way round
    l, alpha, ps = xi[0], xi[1], xi[2]
    l_d, alpha_d, psi_d = xid[0], xid[1], xid[2]
    e0 = l_r - l
    e1 = (alpha_r - alpha + math.pi) % _TWO_PI - math.pi
    e2 = (psi - ps + math.pi) % _TWO_PI - math.pi
    ed0, ed1, ed2 = ld - l_d, alphad - alpha_d, psid - psi_d
    lam0, lam1, lam2 = P[_P_LAM], P[_P_LAM + 1], P[_P_LAM + 2]
    S[_S_E], S[_S_E + 1], S[_S_E + 2] = e0, e1, e2
    S[_S_ED], S[_S_ED + 1], S[_S_ED + 2] = ed0, ed1, ed2
    S[_S_R], S[_S_R + 1], S[_S_R + 2] = lam0 * e0 + ed0, lam1 * e1 + ed1, lam2 * e2 + ed2
    X[_X_V], X[_X_V + 1], X[_X_V + 2] = ldd + lam0 * ed0, alphadd + lam1 * ed1, psidd + lam2 * ed2
    X[_X_W], X[_X_W + 1], X[_X_W + 2] = ld + lam0 * e0, alphad + lam1 * e1, psid + lam2 * e2

    # 4. nominal model, reduced_model.seed_form: _reduced_model_generated.model_terms ...
    if l == 0.0:
        return _ERR_ZERO_L
    m, I_z, d_bx, d_by = P[_P_NOM], P[_P_NOM + 1], P[_P_NOM + 2], P[_P_NOM + 3]
    w, rho, I_x, I_y = P[_P_NOM + 4], P[_P_NOM + 5], P[_P_NOM + 6], P[_P_NOM + 7]
    two, three = P[_P_TWO], P[_P_THREE]
    x0 = l*rho
    x1 = alpha - ps
    x2 = math.sin(x1)
    x3 = math.cos(x1)
    x4 = -d_bx*x2 + d_by*x3
    x5 = m*x4
    x6 = -x5
    x7 = math.pow(l, two)
    x8 = d_bx*x3 + d_by*x2
    x9 = m*x8
    x10 = l*x9
    x11 = (1.0/2.0)*rho
    x12 = l*(m + (1.0/2.0)*x0)
    x13 = 2.0*w
    x14 = alpha_d*x12 + x12*x13
    x15 = x13*x9
    x16 = l*x5
    x17 = x13*x16
    x18 = math.pow(w, two)
    x19 = math.cos(alpha)
    x20 = x18*x19
    x21 = math.cos(ps)
    x22 = math.sin(ps)
    x23 = 3.0*m*(d_bx*x21 - d_by*x22 + l*x19)
    x24 = math.sin(alpha)
    x25 = x18*x23
    # ... in the seed's form: the reel flux folded into N[0, 0], the alpha row over l
    inv_l = 1.0 / l
    X[_X_M0], X[_X_M0 + 1], X[_X_M0 + 2] = m + x0, 0.0, x6
    X[_X_M0 + 3], X[_X_M0 + 4], X[_X_M0 + 5] = 0.0 * inv_l, x7*(m + (1.0/3.0)*x0) * inv_l, x10 * inv_l
    X[_X_M0 + 6], X[_X_M0 + 7], X[_X_M0 + 8] = x6, x10, I_z + m*(math.pow(d_bx, two) + math.pow(d_by, two))
    X[_X_N0], X[_X_N0 + 1], X[_X_N0 + 2] = l_d*x11 - 0.5 * rho * l_d, -x14, -psi_d*x9 - x15
    X[_X_N0 + 3], X[_X_N0 + 4], X[_X_N0 + 5] = x14 * inv_l, l_d*x12 * inv_l, (-psi_d*x16 - x17) * inv_l
    X[_X_N0 + 6], X[_X_N0 + 7], X[_X_N0 + 8] = alpha_d*x9 + x15, m*(alpha_d*l*x4 + l_d*x8) + x17, 0.0
    X[_X_G0] = -3.0/2.0*rho*x18*math.pow(x19, two)*x7 - x20*x23
    X[_X_G0 + 1] = (math.pow(l, three)*rho*x20*x24 + l*x24*x25) * inv_l
    X[_X_G0 + 2] = -3.0*x18*x21*x22*(I_x - I_y) + x25*(d_bx*x22 + d_by*x21)

    if P[_P_ARTC] != 0.0:
        # ARTC, RBFNetwork.phi up to the exp (9.40): y = (Y - Y_0) / S, -|y - C_i|^2 / (2 sigma_i^2)
        y0 = (l - P[_P_Y0]) * P[_P_INV_S]
        y1 = (alpha - P[_P_Y0 + 1]) * P[_P_INV_S + 1]
        y2 = (ps - P[_P_Y0 + 2]) * P[_P_INV_S + 2]
        y3 = (l_d - P[_P_Y0 + 3]) * P[_P_INV_S + 3]
        y4 = (alpha_d - P[_P_Y0 + 4]) * P[_P_INV_S + 4]
        y5 = (psi_d - P[_P_Y0 + 5]) * P[_P_INV_S + 5]
        for i in range(R.shape[0]):
            d = R[i, 0] - y0
            s = d * d
            d = R[i, 1] - y1
            s += d * d
            d = R[i, 2] - y2
            s += d * d
            d = R[i, 3] - y3
            s += d * d
            d = R[i, 4] - y4
            s += d * d
            d = R[i, 5] - y5
            s += d * d
            phi[i] = s * R[i, 6]
    return _OK


@numba.njit(cache=True)
def _law_command(xi, P, S, X, sat, Theta, phi, rr, u):  # pragma: no cover - jitted
    """The rest of the step after ``Q = M0 v`` (in S), ``N0 w`` (in X) and, for ARTC, Phi
    (phi), ``rho_hat = Theta^T Phi`` (in S) and ``rr = r . r``: Q (9.37), ARTC's robust term
    and the adaptation of Theta (in place), the allocation (flags to sat, the command to u
    and S). Returns ``_OK`` or ``_ERR_ALLOC_L`` (after Q and Theta, as the numpy path)."""
    r0, r1, r2 = S[_S_R], S[_S_R + 1], S[_S_R + 2]
    # Q = M0 v + N0 w + G0 + K r (TCController._step_numpy)
    Q0 = S[_S_Q] + X[_X_NW]
    Q1 = S[_S_Q + 1] + X[_X_NW + 1]
    Q2 = S[_S_Q + 2] + X[_X_NW + 2]
    Q0 += X[_X_G0]
    Q1 += X[_X_G0 + 1]
    Q2 += X[_X_G0 + 2]
    Q0 += P[_P_K] * r0
    Q1 += P[_P_K + 1] * r1
    Q2 += P[_P_K + 2] * r2
    if P[_P_ARTC] != 0.0:
        # ARTC (ARTCController._add_terms): + rho_hat + eta_delta sat(r / epsilon) (9.42)
        et0, et1, et2 = r0 * P[_P_INV_EPS], r1 * P[_P_INV_EPS + 1], r2 * P[_P_INV_EPS + 2]
        if et0 > 1.0:  # np.minimum(., 1) then np.maximum(., -1): NaN stays NaN
            et0 = 1.0
        elif et0 < -1.0:
            et0 = -1.0
        if et1 > 1.0:
            et1 = 1.0
        elif et1 < -1.0:
            et1 = -1.0
        if et2 > 1.0:
            et2 = 1.0
        elif et2 < -1.0:
            et2 = -1.0
        et0, et1, et2 = et0 * P[_P_ETA], et1 * P[_P_ETA + 1], et2 * P[_P_ETA + 2]
        S[_S_ETA], S[_S_ETA + 1], S[_S_ETA + 2] = et0, et1, et2
        Q0 += S[_S_RHO]
        Q1 += S[_S_RHO + 1]
        Q2 += S[_S_RHO + 2]
        Q0 += et0
        Q1 += et1
        Q2 += et2
        # Theta_hat over the period (9.41), artc.adaptive_step
        f, L = P[_P_F_RHO], P[_P_DT]
        c = P[_P_K_RHO] * f * math.sqrt(rr)
        cL = c * L
        decayed = cL > 1e-12
        decay, gain = 1.0, L
        if decayed:
            decay = math.exp(-cL)
            gain = -math.expm1(-cL) / c
        gf = gain * f
        for i in range(Theta.shape[0]):
            p = phi[i] * gf
            if decayed:
                Theta[i, 0] = Theta[i, 0] * decay + p * r0
                Theta[i, 1] = Theta[i, 1] * decay + p * r1
                Theta[i, 2] = Theta[i, 2] * decay + p * r2
            else:
                Theta[i, 0] += p * r0
                Theta[i, 1] += p * r1
                Theta[i, 2] += p * r2
    S[_S_Q], S[_S_Q + 1], S[_S_Q + 2] = Q0, Q1, Q2

    # 5. allocation, Allocator.allocate (with reduced_model.centroid_jacobian)
    l, alpha, ps = xi[0], xi[1], xi[2]
    if not l > 0.0:
        return _ERR_ALLOC_L
    tau_l, tau_a, tau_p = Q0, l * Q1, Q2
    T = P[_P_T_MIN]
    if -tau_l > T:  # max(T_min, -tau_l)
        T = -tau_l
    sat_T = T > P[_P_T_MAX]
    if sat_T:
        T = P[_P_T_MAX]
    a_dbx, a_dby = P[_P_ALLOC + 2], P[_P_ALLOC + 3]
    ca, sa, sp, cp = math.cos(alpha), math.sin(alpha), math.sin(ps), math.cos(ps)
    j00, j01, j02 = ca, -l*sa, -a_dbx*sp - a_dby*cp
    j10, j11, j12 = sa, l*ca, a_dbx*cp - a_dby*sp
    b0, b1 = tau_l + T, tau_a
    det = j00 * j11 - j10 * j01
    Fx = (j11 * b0 - j10 * b1) / det
    Fy = (j00 * b1 - j01 * b0) / det
    sat_F = False
    F_max = P[_P_F_MAX]
    if F_max < math.inf:
        nF = _hypot(Fx, Fy)
        if nF > F_max:
            Fx, Fy, sat_F = Fx * F_max / nF, Fy * F_max / nF, True
    tz = tau_p - (j02 * Fx + j12 * Fy)
    sat_tau = abs(tz) > P[_P_TAU_MAX]
    if sat_tau:
        tz = math.copysign(P[_P_TAU_MAX], tz)
    sat[0], sat[1], sat[2] = sat_T, sat_F, sat_tau
    u[0], u[1], u[2], u[3] = T, Fx, Fy, tz
    S[_S_U], S[_S_U + 1], S[_S_U + 2], S[_S_U + 3] = T, Fx, Fy, tz
    for k in range(9):
        S[_S_XI_D + k] = X[_X_XI_D + k]
    return _OK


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
      kernel: run the step compiled (default) or on the numpy parts (the reference); the
        results are the same bits (module docstring, "Compiled step").
    """

    name = "tc"

    #: the part of :meth:`state` logged every control step (the rest is for inspection)
    log_keys = ("xi_d", "e", "r", "Q")

    def __init__(self, gains: TCGains, nominal: TSRParams, h, control_dt: float,
                 impedance: ImpedanceFilter | None = None, allocator: Allocator | None = None,
                 kernel: bool = True):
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
        self._kernel = bool(kernel)
        self._Lambda, self._K = gains.Lambda, gains.K
        self._dt_tol = 1e-6 * L
        # last step's values (read by state()): views of one buffer, which the kernel writes
        self._S = np.zeros(_S_SIZE)
        self._X = np.zeros(_X_SIZE)  # the compiled step's intermediates
        self._bind()
        self._kargs = None
        self._t_prev = math.nan
        self._has_history = False
        self.reset()

    @property
    def kernel(self) -> bool:
        """Whether :meth:`step` runs compiled (when the parts allow it); settable at any step."""
        return self._kernel

    @kernel.setter
    def kernel(self, value: bool) -> None:
        self._kernel = bool(value)
        self._pack()

    def _bind(self) -> None:
        """The views of the state buffer ``_S`` (layout: the ``_S_*`` offsets)."""
        S = self._S
        self._x_d = S[_S_X_D:_S_X_D + 3]
        self._xi_d, self._xid_d = S[_S_XI_D:_S_XI_D + 3], S[_S_XID_D:_S_XID_D + 3]
        self._xidd_d = S[_S_XIDD_D:_S_XIDD_D + 3]
        self._e, self._ed, self._r = S[_S_E:_S_E + 3], S[_S_ED:_S_ED + 3], S[_S_R:_S_R + 3]
        self._Q, self._u = S[_S_Q:_S_Q + 3], S[_S_U:_S_U + 4]
        self._rho_hat, self._eta = S[_S_RHO:_S_RHO + 3], S[_S_ETA:_S_ETA + 3]

    _VIEWS = ("_x_d", "_xi_d", "_xid_d", "_xidd_d", "_e", "_ed", "_r", "_Q", "_u", "_rho_hat", "_eta", "_kargs")

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._bind()
        self._pack()

    # -------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Impedance filters to rest; forget the last step (the next may be at any time)."""
        self.impedance.reset()
        self._t_prev = math.nan
        self._has_history = False
        self._S.fill(0.0)
        self._pack()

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
        if self._kargs is None:
            return self._step_numpy(t, m)
        return self._step_kernel(t, m)

    def _step_kernel(self, t: float, m: TSRMeasurement) -> np.ndarray:
        """:meth:`step` compiled: :func:`_law_terms`, numpy's products (and ARTC's exp), :func:`_law_command`."""
        P, S, Z, X, R, phi, sat, Theta, artc, M0, v, N0, w, N0w, Q, rho_hat, r = self._kargs
        xi, xid = np.asarray(m.xi, dtype=float), np.asarray(m.xid, dtype=float)
        if xi.shape != (3,) or xid.shape != (3,):
            raise ValueError(f"measurement: expected xi and xid of shape (3,), found {xi.shape} and {xid.shape}")
        F = np.asarray(m.contact_wrench_O, dtype=float)
        if F.shape != self._F_shape:  # as ImpedanceFilter.update
            raise ValueError(f"contact_wrench_O: expected shape {self._F_shape}, found {F.shape}")
        rh = np.asarray(m.r_handle_O, dtype=float)
        vh = np.asarray(m.v_handle_O, dtype=float)
        ah = np.asarray(m.a_handle_O, dtype=float)
        if rh.ndim != 1 or vh.ndim != 1 or ah.ndim != 1 or min(rh.shape[0], vh.shape[0], ah.shape[0]) < 2:
            return self._step_numpy(t, m)  # whatever capture_pose makes of them
        code = _law_terms(xi, xid, rh, vh, ah, float(m.psi_t), float(m.psid_t), float(m.psidd_t), F,
                          P, S, Z, X, R, phi)
        if code:
            self._raise(code, xi)
        # the numpy path's BLAS calls (np.dot and @ of these shapes both call the same gemv,
        # dot; np.dot is the cheaper entry), so the same rounding
        np.dot(M0, v, out=Q)
        np.dot(N0, w, out=N0w)
        rr = 0.0
        if artc:
            np.exp(phi, out=phi)  # (9.40)
            np.dot(phi, Theta, out=rho_hat)  # (9.39)
            rr = float(r.dot(r))
        u = np.empty(4)
        code = _law_command(xi, P, S, X, sat, Theta, phi, rr, u)
        if code:
            self._raise(code, xi)
        self._t_prev = t
        self._has_history = True
        return u

    def _raise(self, code: int, xi: np.ndarray) -> None:
        """The exception of the numpy path for the kernel's error ``code``."""
        if code == _ERR_L_R:
            l = float(self._S[_S_L])
            raise ValueError(f"x_d: the attachment point is at the origin (l_r = {l}); alpha undefined")
        if code == _ERR_ZERO_L:
            raise ZeroDivisionError("float division by zero")
        raise ValueError(f"xi: expected a tether length l > 0, found {float(xi[0])}")

    def _pack(self) -> None:
        """The compiled step's constants and buffers (``_kargs``), or None: the numpy path runs
        (``kernel=False``, or a part that is not the stock class)."""
        self._kargs = None
        imp, alloc = self.impedance, self.allocator
        if not self._kernel or type(imp) is not ImpedanceFilter or type(alloc) is not Allocator:
            return
        if alloc.saturated.shape != (3,) or alloc.saturated.dtype != bool:
            return
        P = np.zeros(_P_SIZE)
        P[_P_LAM:_P_LAM + 3], P[_P_K:_P_K + 3] = self._Lambda, self._K
        P[_P_DB0:_P_DB0 + 2], P[_P_H:_P_H + 2] = self.d_b0, self.h
        P[_P_NOM:_P_NOM + 8] = self.nominal._args
        P[_P_DT] = self.control_dt
        for i, a in enumerate((imp._ad[0, 0], imp._ad[0, 1], imp._ad[1, 0], imp._ad[1, 1], imp._bd[0], imp._bd[1])):
            P[_P_AD + 3 * i:_P_AD + 3 * i + 3] = a  # _P_BD follows _P_AD
        P[_P_INV_M:_P_INV_M + 3], P[_P_B_M:_P_B_M + 3], P[_P_K_M:_P_K_M + 3] = imp._inv_M, imp._B_over_M, imp._K_over_M
        P[_P_ALLOC:_P_ALLOC + 8] = alloc.params._args
        lim = alloc.limits
        P[_P_T_MIN] = lim.T_min
        for i, v in ((_P_T_MAX, lim.T_max), (_P_F_MAX, lim.F_max), (_P_TAU_MAX, lim.tau_max)):
            P[i] = math.inf if v is None else v
        P[_P_TWO], P[_P_THREE] = 2.0, 3.0
        terms = self._kernel_terms(P)
        if terms is None:
            return
        Theta, R, phi = terms
        X = self._X
        self._F_shape = imp._shape
        self._kargs = (P, self._S, imp._z, X, R, phi, alloc.saturated, Theta, bool(P[_P_ARTC]),
                       X[_X_M0:_X_M0 + 9].reshape(3, 3), X[_X_V:_X_V + 3], X[_X_N0:_X_N0 + 9].reshape(3, 3),
                       X[_X_W:_X_W + 3], X[_X_NW:_X_NW + 3], self._Q, self._rho_hat, self._r)

    def _kernel_terms(self, P: np.ndarray):
        """``(Theta, R, phi)`` of the law's extra terms for the compiled step (filling their
        entries of ``P``), or None if the law has no compiled form. TC: none."""
        if type(self)._add_terms is not TCController._add_terms:
            return None
        return _NO_THETA, _NO_RBF, _NO_PHI

    def _step_numpy(self, t: float, m: TSRMeasurement) -> np.ndarray:
        """:meth:`step` on the numpy parts (the reference of the compiled step)."""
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


#: readings of the inner-loop gain ``K`` in a params block (``K_units``); docs/decisions.md
#: "The units of the seed's K"
K_UNITS = ("per_unit_mass", "absolute")


def initial_desired_state(context: ControllerContext, nominal: TSRParams, h) -> np.ndarray:
    """``xi_d`` at t = 0 with no contact: the reference (9.43-9.46) of ``context.initial``'s
    capture pose with the nominal ``d_b0`` and ``h``."""
    x_r, xd_r, xdd_r = capture_pose(context.initial)
    xi_r, _, _ = reference(x_r, xd_r, xdd_r, nominal.d_b, h)
    return xi_r


def nominal_mass_diagonal(xi_ref, nominal: TSRParams) -> np.ndarray:
    """``diag(M0(xi_ref))`` of the seed-form nominal model at rest (kg, kg m (the alpha row is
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
    22900 N s/rad, 0.78 N m s/rad) for the seed's K). ``"absolute"`` takes ``K`` as N s/m,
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


@register("tc", systems=("tsr",), summary="target capture control, the seed's baseline without adaptation (SPEC 1.4)")
def _make(context: ControllerContext) -> TCController:
    gains, nominal, h, impedance, allocator = build_parts(context, TCGains, "tc")
    return TCController(gains, nominal, h, context.control_dt, impedance=impedance, allocator=allocator)
