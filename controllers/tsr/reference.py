"""Desired TSR state from the desired capture pose (the chapter, eq. 9.43-9.46, docs/model/tsr.md).

The capture pose ``x = (x, y, psi)`` (orbital frame, m, m, rad) is where the capture-area
centre should be and the gripper's yaw. The reference pose is the handle's
(:func:`capture_pose`); the impedance filters shift it, ``x_d = x_r + sum_i e_i``. From
``x_d`` and its first two derivatives :func:`reference` returns ``xi_d = (l, alpha, psi)``
and its first two derivatives, analytically::

    psi_r = x_d[2]
    L     = x_d[:2] - R(psi_r) c,        c = d_b0 + h  (body axes)          (9.44)
    l_r   = |L|,   alpha_r = atan2(L_y, L_x)                                (9.45-9.46)

(the chapter's ``arcsin(L_y / l)`` is only right for ``|alpha| <= 90 deg``). Chain rule, with
``p = R(psi) c`` and ``Jp = (-p_y, p_x)`` (``dp/dpsi``)::

    L'  = x_d'[:2]  - psi' Jp
    L'' = x_d''[:2] - psi'' Jp + psi'^2 p
    e_r = L / l,  e_a = (-e_r_y, e_r_x)
    l'  = L' . e_r,                     alpha'  = L' . e_a / l
    l'' = L'' . e_r + l alpha'^2,       alpha'' = (L'' . e_a - 2 l' alpha') / l

(polar coordinates: ``L' = l' e_r + l alpha' e_a``,
``L'' = (l'' - l alpha'^2) e_r + (l alpha'' + 2 l' alpha') e_a``).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["capture_pose", "reference", "reference_polar"]


def capture_pose(m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x_r, x_r', x_r'')`` of docs/model/tsr.md from a :class:`~tsrsim.systems.tsr.measurement.TSRMeasurement`:
    the handle axis position in the orbital plane and the target yaw (``psi_r = psi_t``),
    each shape (3,) (m, m, rad and their rates)."""
    r, v, a = m.r_handle_O, m.v_handle_O, m.a_handle_O
    return (np.array((r[0], r[1], m.psi_t), dtype=float),
            np.array((v[0], v[1], m.psid_t), dtype=float),
            np.array((a[0], a[1], m.psidd_t), dtype=float))


def reference(x_d, xd_d, xdd_d, d_b0, h) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Desired TSR state ``(xi_r, xi_r', xi_r'')`` (each (3,): m, rad, rad and rates) for the
    desired capture pose ``x_d`` and its derivatives (each (x, y, psi)), with the nominal
    attachment-to-centroid vector ``d_b0`` and capture-area centre ``h`` (body axes, m).

    ``alpha_r`` is in (-pi, pi]. Raises ValueError if the pose puts the attachment point at
    the origin (``l_r = 0``: alpha undefined).
    """
    x, y, psi = (float(v) for v in x_d)
    vx, vy, psid = (float(v) for v in xd_d)
    ax, ay, psidd = (float(v) for v in xdd_d)
    l, alpha, ld, alphad, ldd, alphadd = reference_polar(
        x, y, psi, vx, vy, psid, ax, ay, psidd, float(d_b0[0]) + float(h[0]), float(d_b0[1]) + float(h[1]))
    return (np.array((l, alpha, psi)),
            np.array((ld, alphad, psid)),
            np.array((ldd, alphadd, psidd)))


def reference_polar(x, y, psi, vx, vy, psid, ax, ay, psidd, cx, cy) -> tuple[float, ...]:
    """:func:`reference` on floats: ``(l_r, alpha_r, l_r', alpha_r', l_r'', alpha_r'')`` for the
    pose ``(x, y, psi)``, its rates and accelerations, and ``c = d_b0 + h = (cx, cy)`` (body
    axes, m); psi and its derivatives are their own references."""
    cs, sn = math.cos(psi), math.sin(psi)
    px, py = cs * cx - sn * cy, sn * cx + cs * cy  # R(psi) c
    jx, jy = -py, px  # dp/dpsi
    Lx, Ly = x - px, y - py
    l = math.hypot(Lx, Ly)
    if not l > 0.0:
        raise ValueError(f"x_d: the attachment point is at the origin (l_r = {l}); alpha undefined")
    erx, ery = Lx / l, Ly / l
    eax, eay = -ery, erx
    Ldx, Ldy = vx - psid * jx, vy - psid * jy
    Lddx = ax - psidd * jx + psid * psid * px
    Lddy = ay - psidd * jy + psid * psid * py
    ld = Ldx * erx + Ldy * ery
    alphad = (Ldx * eax + Ldy * eay) / l
    ldd = Lddx * erx + Lddy * ery + l * alphad * alphad
    alphadd = (Lddx * eax + Lddy * eay - 2.0 * ld * alphad) / l
    return l, math.atan2(Ly, Lx), ld, alphad, ldd, alphadd
