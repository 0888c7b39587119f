"""Reduced model of the tethered space robot in ``xi = (l, alpha, psi)`` (docs/model/tsr.md).

Planar, in the platform's Hill frame ``O xyz`` (x radial outward, y along-track, z orbit
normal; the frame rotates at ``w`` about +z). Out-of-plane motion is neglected.

=====  ============  =====  ==========================================================
index  name          unit   meaning
=====  ============  =====  ==========================================================
0      ``l``         m      deployed tether length ``|OA|``
1      ``alpha``     rad    in-plane tether angle from +x, ``A = l (cos alpha, sin alpha)``
2      ``psi``       rad    gripper yaw; ``R(psi)`` maps body to orbital axes
=====  ============  =====  ==========================================================

Gripper centroid ``r_b = A + R(psi) d_b`` (``d_b``: from ``A`` to the centroid, body axes).
Equations of motion, derived with sympy by ``tools/derive_reduced_model.py`` (a developer tool; the math,
assumptions and the comparison with the chapter's eq. 9.19 are in docs/derivations/reduced-tsr-model.md)::

    M_s(xi) xi'' + N(xi, xi') xi' + G_s(xi) = tau + F_reel(xi')

* ``M_s`` symmetric positive definite (``mass_matrix``);
* ``N = C + W`` (``coriolis_matrix``): ``C`` from the Christoffel symbols of ``M_s``, ``W`` the
  gyroscopic matrix of the frame rotation (skew), so ``Mdot_s - 2 N`` is skew-symmetric;
* ``G_s = dU/dxi`` (``gravity_vector``), ``U`` the effective potential (Hill tidal potential,
  centrifugal part, gravity-gradient potential of the gripper, tether);
* ``tau = (tau_l, tau_alpha, tau_psi)`` the generalised forces conjugate to ``xi`` (N, N m,
  N m), from thrust, torque and tether tension by ``generalized_force``;
* ``F_reel = (rho l'^2 / 2, 0, 0)`` the kinetic-energy flux of tether mass through the reel
  (zero for the default massless tether, ``rho = 0``).

The chapter's form (eq. 9.19) divides the alpha equation by ``l``:
``M xi'' + N xi' + G = Q`` with ``Q = (tau_l, tau_alpha / l, tau_psi)`` (``seed_form``).

Every function evaluates generated plain-``math`` code (``_reduced_model_generated.py``):
cheap enough for every control step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tsrsim.systems.tsr import _reduced_model_generated as _gen

W_ORBIT = 0.001033  # rad/s, docs/model/frames-and-orbit.md


@dataclass(frozen=True)
class TSRParams:
    """Parameters of the reduced model (SI units).

    Attributes:
      m: gripper mass, kg.
      I_z: gripper yaw inertia about its centroid, kg m^2.
      d_b: (d_bx, d_by), from the tether attachment A to the gripper centroid, body axes, m.
      w: orbital rate of the Hill frame, rad/s.
      rho: tether line density, kg/m (tether mass ``rho l``; 0: massless tether).
      I_x, I_y: gripper principal inertias about the body x and y axes, kg m^2. They only enter
        the gravity-gradient torque ``3 w^2 (I_x - I_y) sin(psi) cos(psi)``. Both None (default):
        taken equal, so that torque vanishes (as in the chapter). Give both or neither.
    """

    m: float
    I_z: float
    d_b: tuple[float, float]
    w: float = W_ORBIT
    rho: float = 0.0
    I_x: float | None = None
    I_y: float | None = None
    _args: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        def number(name, value, lower=None, strict=False):
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"TSRParams.{name}: expected a real number, found {value!r}") from None
            if not math.isfinite(v) or (lower is not None and (v <= lower if strict else v < lower)):
                bound = "" if lower is None else f" {'>' if strict else '>='} {lower}"
                raise ValueError(f"TSRParams.{name}: expected a finite number{bound}, found {value!r}")
            object.__setattr__(self, name, v)
            return v

        number("m", self.m, 0.0, strict=True)
        number("I_z", self.I_z, 0.0, strict=True)
        number("w", self.w)
        number("rho", self.rho, 0.0)
        try:
            d_bx, d_by = (float(v) for v in self.d_b)
        except (TypeError, ValueError):
            raise ValueError("TSRParams.d_b: expected 2 real numbers (d_bx, d_by), "
                             f"found {self.d_b!r}") from None
        if not (math.isfinite(d_bx) and math.isfinite(d_by)):
            raise ValueError(f"TSRParams.d_b: expected finite numbers, found {self.d_b!r}")
        object.__setattr__(self, "d_b", (d_bx, d_by))
        if (self.I_x is None) != (self.I_y is None):
            raise ValueError("TSRParams.I_x, I_y: give both or neither "
                             f"(found I_x={self.I_x!r}, I_y={self.I_y!r})")
        if self.I_x is None:
            I_x = I_y = 0.0  # only I_x - I_y enters the dynamics
        else:
            I_x, I_y = number("I_x", self.I_x, 0.0), number("I_y", self.I_y, 0.0)
            # principal moments of a rigid body satisfy the triangle inequalities
            tol = 1e-9 * (I_x + I_y + self.I_z)
            if I_x + I_y < self.I_z - tol or I_y + self.I_z < I_x - tol or I_x + self.I_z < I_y - tol:
                raise ValueError("TSRParams.I_x, I_y, I_z: expected principal inertias of a rigid "
                                 "body (each at most the sum of the other two), found "
                                 f"({I_x}, {I_y}, {self.I_z})")
        object.__setattr__(self, "_args", (self.m, self.I_z, d_bx, d_by, self.w, self.rho, I_x, I_y))


def _three(v, name: str):
    """Three Python floats from a (3,) array or sequence (``tolist`` is the fast path)."""
    if type(v) is np.ndarray and v.shape == (3,) and v.dtype.kind in "fiu":
        return v.tolist()
    try:
        a, b, c = v
        return float(a), float(b), float(c)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected 3 real numbers, found shape {np.shape(v)}") from None


def mass_matrix(xi, p: TSRParams) -> np.ndarray:
    """Symmetric mass matrix ``M_s(xi)``, (3, 3), units of ``tau / xi''``."""
    return np.array(_gen.mass_matrix(*_three(xi, "xi"), *p._args)).reshape(3, 3)


def coriolis_matrix(xi, xid, p: TSRParams) -> np.ndarray:
    """``N = C + W``, (3, 3): Christoffel Coriolis/centrifugal matrix plus the gyroscopic matrix
    of the frame rotation; ``Mdot_s - 2 N`` is skew-symmetric."""
    return np.array(_gen.coriolis_matrix(*_three(xi, "xi"), *_three(xid, "xid"), *p._args)).reshape(3, 3)


def gravity_vector(xi, p: TSRParams) -> np.ndarray:
    """``G_s = dU/dxi``, (3,): tidal, centrifugal and gravity-gradient terms (N, N m, N m)."""
    return np.array(_gen.gravity_vector(*_three(xi, "xi"), *p._args))


def reel_flux_force(xid, p: TSRParams) -> np.ndarray:
    """``F_reel = (rho l'^2 / 2, 0, 0)``: tether kinetic energy carried through the reel, N."""
    l_d = _three(xid, "xid")[0]
    return np.array((0.5 * p.rho * l_d * l_d, 0.0, 0.0))


def _solve_spd3(M, b):
    """Solve the 3x3 symmetric positive definite system M x = b (M row-major flat) by LDL^T."""
    d1 = M[0]
    if not d1 > 0.0:
        raise ValueError(f"mass matrix not positive definite (pivot {d1})")
    l21, l31 = M[3] / d1, M[6] / d1
    d2 = M[4] - l21 * M[3]
    if not d2 > 0.0:
        raise ValueError(f"mass matrix not positive definite (pivot {d2}); is l > 0?")
    l32 = (M[7] - l31 * M[3]) / d2
    d3 = M[8] - l31 * M[6] - l32 * (M[7] - l31 * M[3])
    if not d3 > 0.0:
        raise ValueError(f"mass matrix not positive definite (pivot {d3})")
    y1 = b[0]
    y2 = b[1] - l21 * y1
    y3 = b[2] - l31 * y1 - l32 * y2
    x3 = y3 / d3
    x2 = y2 / d2 - l32 * x3
    x1 = y1 / d1 - l21 * x2 - l31 * x3
    return x1, x2, x3


def forward_dynamics(xi, xid, tau, p: TSRParams) -> np.ndarray:
    """``xi''`` (m/s^2, rad/s^2, rad/s^2) from the state and the generalised forces ``tau``
    (conjugate to xi, see ``generalized_force``), including the reel flux."""
    q, qd = _three(xi, "xi"), _three(xid, "xid")
    t = _three(tau, "tau")
    M, N, G, F = _gen.model_terms(*q, *qd, *p._args)
    b = tuple(t[k] + F[k] - G[k] - (N[3 * k] * qd[0] + N[3 * k + 1] * qd[1] + N[3 * k + 2] * qd[2])
              for k in range(3))
    return np.array(_solve_spd3(M, b))


def seed_form(xi, xid, p: TSRParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(M, N, G)`` of the chapter's eq. 9.19 (the chapter's form): ``M xi'' + N xi' + G = Q``,
    ``Q = (tau_l, tau_alpha / l, tau_psi)``.

    The symmetric form with its second row divided by ``l`` (so ``M`` is not symmetric); the
    reel flux is folded into ``N[0, 0]`` (``rho l'/2 - rho l'/2 = 0``), so this is the complete
    equation of motion.
    """
    M, N, G = seed_form_terms(*_three(xi, "xi"), *_three(xid, "xid"), p)
    return np.array(M).reshape(3, 3), np.array(N).reshape(3, 3), np.array(G)


def seed_form_terms(l, alpha, psi, l_d, alpha_d, psi_d, p: TSRParams) -> tuple[tuple, tuple, tuple]:
    """:func:`seed_form` (the chapter's form) on floats: ``M`` and ``N`` as 9 floats (row-major), ``G`` as 3."""
    M, N, G, _ = _gen.model_terms(l, alpha, psi, l_d, alpha_d, psi_d, *p._args)
    inv_l = 1.0 / l
    M = (*M[:3], M[3] * inv_l, M[4] * inv_l, M[5] * inv_l, *M[6:])
    N = (N[0] - 0.5 * p.rho * l_d, *N[1:3], N[3] * inv_l, N[4] * inv_l, N[5] * inv_l, *N[6:])
    return M, N, (G[0], G[1] * inv_l, G[2])


def jacobi_integral(xi, xid, p: TSRParams) -> float:
    """``h = 1/2 xi'^T M_s xi' + U(xi)`` (J): rotating-frame kinetic energy plus effective
    potential (up to a constant). Constant when ``tau = 0`` and ``rho l' = 0``;
    in general ``dh/dt = xi'^T (tau + F_reel)``."""
    return _gen.jacobi_integral(*_three(xi, "xi"), *_three(xid, "xid"), *p._args)[0]


def centroid_pose(xi, p: TSRParams) -> tuple[np.ndarray, float]:
    """``(r_b, psi)``: gripper centroid position in the orbital frame (m, shape (2,)) and yaw (rad)."""
    x, y, psi = _gen.centroid_pose(*_three(xi, "xi"), *p._args)
    return np.array((x, y)), psi


def centroid_jacobian(xi, p: TSRParams) -> np.ndarray:
    """``J = d(x_b, y_b, psi) / d(l, alpha, psi)``, (3, 3)."""
    return np.array(_gen.centroid_jacobian(*_three(xi, "xi"), *p._args)).reshape(3, 3)


def generalized_force(xi, p: TSRParams, F_O, tau_z: float, T: float) -> np.ndarray:
    """Generalised force ``tau`` conjugate to ``xi`` of the gripper's actuators and the tether.

    Args:
      F_O: (F_x, F_y), thrust at the gripper centroid, orbital axes, N.
      tau_z: torque on the gripper about z, N m.
      T: tether tension, N, ``T >= 0`` (a tether can only pull). It pulls ``A`` toward ``O``
        (with a massive tether: the reel tension at ``O``); conjugate to ``-l``.

    Returns ``tau = J^T (F_x, F_y, tau_z) + (-T, 0, 0)`` (N, N m, N m).
    """
    try:
        fx, fy = (float(v) for v in F_O)
    except (TypeError, ValueError):
        raise ValueError(f"F_O: expected 2 numbers (F_x, F_y), found shape {np.shape(F_O)}") from None
    T = float(T)
    if not T >= 0.0:
        raise ValueError(f"T: the tether can only pull, expected T >= 0, found {T}")
    tz = float(tau_z)
    J = _gen.centroid_jacobian(*_three(xi, "xi"), *p._args)
    return np.array((J[0] * fx + J[3] * fy + J[6] * tz - T,
                     J[1] * fx + J[4] * fy + J[7] * tz,
                     J[2] * fx + J[5] * fy + J[8] * tz))


__all__ = ["TSRParams", "W_ORBIT", "centroid_jacobian", "centroid_pose", "coriolis_matrix",
           "forward_dynamics", "generalized_force", "gravity_vector", "jacobi_integral",
           "mass_matrix", "reel_flux_force", "seed_form", "seed_form_terms"]
