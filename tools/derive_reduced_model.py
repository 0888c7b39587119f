"""Derive the planar reduced model of the tethered space robot (docs/model/tsr.md) and generate its code.

Usage::

    python tools/derive_reduced_model.py            # derive, check, rewrite the generated file
    python tools/derive_reduced_model.py --check    # fail if the generated file is stale
    python tools/derive_reduced_model.py --print    # print M_s, C, W, G_s, U
    python tools/derive_reduced_model.py --compare-chapter   # ours beside the chapter's eq. 9.19

Everything lives in the platform's Hill frame ``O xyz`` (x radial, y along-track, rotating at
``w`` about +z); planar, out-of-plane motion neglected. Coordinates ``xi = (l, alpha, psi)``::

    e_r = (cos alpha, sin alpha),  A = l e_r,  d = R(psi) d_b,  r_b = A + d

Lagrangian, per unit mass of every material element (``hill_lagrangian_density``; reproduces
the Clohessy-Wiltshire equations exactly, see ``point_mass_cw_residual``)::

    1/2 |r' + w ez x r|^2 + w^2/2 (2 x^2 - y^2 - z^2)

(the platform's orbital velocity ``w ez x R0`` and the linear term of the gravity expansion
cancel, the constant and total-derivative terms are dropped). Summed over the bodies:

* gripper: ``1/2 m |r_b' + w ez x r_b|^2 + 1/2 I_z (psi' + w)^2 + m w^2/2 (2 x_b^2 - y_b^2)
  - 3/2 w^2 c^T I c`` with ``c = R(psi)^T ex`` the radial unit vector in body axes and
  ``I = diag(I_x, I_y, I_z)`` (body axes principal). The last term is the gravity-gradient
  potential; it gives ``tau_gg = 3 w^2 (I_x - I_y) sin(psi) cos(psi)``, the z-component of
  ``3 w^2 c x (I c)``.
* tether: straight, inextensible, uniform (density ``rho``), paid out by a reel at ``O``. A
  material point is labelled by its distance ``sigma`` from ``A`` (constant while it is
  deployed), ``r(sigma) = (l - sigma) e_r``: every deployed point slides outward with ``l'``
  and turns with ``alpha'``.

Lagrange's equations of this open system (mass enters and leaves through the reel) differ from
d'Alembert's principle with the instantaneous material accelerations by the kinetic-energy
flux through the reel: ``EL - dAlembert = (rho l'^2 / 2, 0, 0)`` (``dalembert_residual``). The
physical equations of motion are therefore::

    M_s xi'' + (C + W) xi' + G_s = tau + F_reel,   F_reel = (rho l'^2 / 2, 0, 0)

``M_s`` symmetric (Hessian of L in xi'), ``C`` from the Christoffel symbols of ``M_s``,
``W`` the gyroscopic matrix of the frame rotation (skew), ``G_s = dU/dxi`` with ``U`` the
effective potential (Hill potential minus the centrifugal part of the kinetic energy) and
``tau`` the generalised forces conjugate to ``xi``. Jacobi integral: ``h = 1/2 xi'^T M_s xi' + U``,
``dh/dt = xi'^T (tau + F_reel)``.

The generated module contains plain ``math`` code only (no sympy, no numpy) so the model can
be evaluated every control step; ``tsrsim.systems.tsr.reduced_model`` wraps it.
"""
from __future__ import annotations

import argparse
import difflib
import sys
from dataclasses import dataclass
from pathlib import Path

import sympy as sp
from sympy.printing.pycode import pycode

GENERATED_PATH = Path(__file__).resolve().parents[1] / "tsrsim" / "systems" / "tsr" / "_reduced_model_generated.py"

# Symbols. Names are the argument names of the generated functions.
l, alpha, psi = sp.symbols("l alpha psi", real=True)
l_d, alpha_d, psi_d = sp.symbols("l_d alpha_d psi_d", real=True)
l_dd, alpha_dd, psi_dd = sp.symbols("l_dd alpha_dd psi_dd", real=True)
m, I_z, d_bx, d_by, w, rho, I_x, I_y = sp.symbols("m I_z d_bx d_by w rho I_x I_y", real=True)
sigma = sp.Symbol("sigma", real=True)

Q = sp.Matrix([l, alpha, psi])
QD = sp.Matrix([l_d, alpha_d, psi_d])
QDD = sp.Matrix([l_dd, alpha_dd, psi_dd])
CONFIG_ARGS = (l, alpha, psi, m, I_z, d_bx, d_by, w, rho, I_x, I_y)
STATE_ARGS = (l, alpha, psi, l_d, alpha_d, psi_d, m, I_z, d_bx, d_by, w, rho, I_x, I_y)


def rot(a) -> sp.Matrix:
    """Planar rotation R(a), body -> orbital (the notation of docs/model/tsr.md)."""
    return sp.Matrix([[sp.cos(a), -sp.sin(a)], [sp.sin(a), sp.cos(a)]])


def time_derivative(expr, q=Q, qd=QD, qdd=QDD):
    """d/dt of an expression (or matrix) in (q, qd) along the motion."""
    return sum((sp.diff(expr, a) * b for a, b in zip(list(q) + list(qd), list(qd) + list(qdd))),
               sp.zeros(*expr.shape) if isinstance(expr, sp.MatrixBase) else sp.S.Zero)


def hill_lagrangian_density(r: sp.Matrix, v_rel: sp.Matrix, omega) -> sp.Expr:
    """Lagrangian per unit mass of a particle at r (2-D or 3-D) with rotating-frame velocity v_rel."""
    r3 = sp.Matrix(list(r) + [0] * (3 - len(r)))
    v3 = sp.Matrix(list(v_rel) + [0] * (3 - len(v_rel)))
    v_abs = v3 + sp.Matrix([0, 0, omega]).cross(r3)
    x, y, z = r3
    return v_abs.dot(v_abs) / 2 + omega**2 / 2 * (2 * x**2 - y**2 - z**2)


def cw_acceleration(r: sp.Matrix, v_rel: sp.Matrix, omega) -> sp.Matrix:
    """Clohessy-Wiltshire acceleration per unit mass (docs/model/frames-and-orbit.md), planar."""
    return sp.Matrix([2 * omega * v_rel[1] + 3 * omega**2 * r[0], -2 * omega * v_rel[0]])


def point_mass_cw_residual() -> sp.Matrix:
    """Euler-Lagrange equations of ``m * hill_lagrangian_density`` for a free point mass in
    Cartesian (x, y, z), minus m times the CW equations. Identically zero."""
    x, y, z, xd, yd, zd, xdd, ydd, zdd = sp.symbols("x y z xd yd zd xdd ydd zdd", real=True)
    q, qd, qdd = sp.Matrix([x, y, z]), sp.Matrix([xd, yd, zd]), sp.Matrix([xdd, ydd, zdd])
    lag = m * hill_lagrangian_density(q, qd, w)
    p = sp.Matrix([sp.diff(lag, a) for a in qd])
    el = time_derivative(p, q, qd, qdd) - sp.Matrix([sp.diff(lag, a) for a in q])
    cw = sp.Matrix([xdd - 2 * w * yd - 3 * w**2 * x, ydd + 2 * w * xd, zdd + w**2 * z])
    return (el - m * cw).applyfunc(sp.expand)


@dataclass(frozen=True)
class Derivation:
    """The derived model; every matrix is a sympy expression in the symbols of this module."""

    lagrangian: sp.Expr
    M: sp.Matrix        # symmetric mass matrix M_s(xi)
    C: sp.Matrix        # Christoffel Coriolis/centrifugal matrix C(xi, xi')
    W: sp.Matrix        # gyroscopic matrix of the frame rotation, skew, linear in w
    G: sp.Matrix        # dU/dxi
    U: sp.Expr          # effective potential
    F_reel: sp.Matrix   # reel kinetic-energy flux, a generalised force (rho l'^2/2, 0, 0)
    jacobi: sp.Expr     # Jacobi integral 1/2 xi'^T M_s xi' + U
    pose: sp.Matrix     # (x_b, y_b, psi)
    J: sp.Matrix        # d pose / d xi
    tau_gg: sp.Expr     # gravity-gradient torque on the gripper about z


def _bodies():
    """Kinematics shared by the Lagrangian and the d'Alembert derivation."""
    e_r = sp.Matrix([sp.cos(alpha), sp.sin(alpha)])
    r_b = l * e_r + rot(psi) * sp.Matrix([d_bx, d_by])
    r_t = (l - sigma) * e_r           # tether material point sigma (distance from A)
    c = rot(psi).T * sp.Matrix([1, 0])  # radial unit vector in body axes
    I_c = sp.Matrix([I_x * c[0], I_y * c[1]])
    tau_gg = 3 * w**2 * (c[0] * I_c[1] - c[1] * I_c[0])
    V_gg = sp.Rational(3, 2) * w**2 * (c[0] * I_c[0] + c[1] * I_c[1])
    return r_b, r_t, tau_gg, V_gg


def derive(verify: bool = True) -> Derivation:
    """Derive the model from the Lagrangian. ``verify`` re-assembles Lagrange's equations from
    (M_s, C, W, G_s) and checks them against the direct Euler-Lagrange expansion."""
    r_b, r_t, tau_gg, V_gg = _bodies()
    v_b = r_b.jacobian(Q) * QD
    v_t = r_t.jacobian(Q) * QD
    lag = (m * hill_lagrangian_density(r_b, v_b, w) + I_z / 2 * (psi_d + w) ** 2 - V_gg
           + sp.integrate(sp.expand(rho * hill_lagrangian_density(r_t, v_t, w)), (sigma, 0, l)))
    lag = sp.expand(lag)

    M = sp.hessian(lag, QD).applyfunc(sp.trigsimp)
    at_rest = {l_d: 0, alpha_d: 0, psi_d: 0}
    a = sp.Matrix([sp.diff(lag, v) for v in QD]).subs(at_rest)  # linear (gyroscopic) part
    W = sp.Matrix(3, 3, lambda k, j: sp.trigsimp(sp.diff(a[k], Q[j]) - sp.diff(a[j], Q[k])))
    U = sp.trigsimp(-lag.subs(at_rest))
    G = sp.Matrix([sp.diff(U, v) for v in Q]).applyfunc(sp.trigsimp)
    C = sp.zeros(3, 3)
    for k in range(3):
        for j in range(3):
            C[k, j] = sp.trigsimp(sp.expand(sum(
                (sp.diff(M[k, j], Q[i]) + sp.diff(M[k, i], Q[j]) - sp.diff(M[i, j], Q[k]))
                * QD[i] for i in range(3)) / 2))
    if verify:
        p = sp.Matrix([sp.diff(lag, v) for v in QD])
        el = time_derivative(p) - sp.Matrix([sp.diff(lag, v) for v in Q])
        if not _is_zero(el - (M * QDD + (C + W) * QD + G)):
            raise AssertionError("M xi'' + (C+W) xi' + G does not reproduce Lagrange's equations")
    pose = sp.Matrix([r_b[0], r_b[1], psi])
    return Derivation(
        lagrangian=lag, M=M, C=C, W=W, G=G, U=U,
        F_reel=sp.Matrix([rho * l_d**2 / 2, 0, 0]),
        jacobi=sp.expand((QD.T * M * QD)[0] / 2 + U),
        pose=pose, J=pose.jacobian(Q), tau_gg=sp.trigsimp(tau_gg))


def dalembert_residual(der: Derivation) -> sp.Matrix:
    """Lagrange's left-hand side minus d'Alembert's (instantaneous Newton-Euler with the CW
    accelerations of every element, projected on each coordinate's virtual displacement).

    Equals ``F_reel`` = (rho l'^2/2, 0, 0): the kinetic energy carried through the reel.
    """
    r_b, r_t, tau_gg, _ = _bodies()
    inertial = sp.zeros(3, 1)
    for r, density, along_tether in ((r_b, m, False), (r_t, rho, True)):
        v = time_derivative(r)            # material velocity (sigma fixed), rotating frame
        f = density * (time_derivative(v) - cw_acceleration(r, v, w))
        proj = r.jacobian(Q).T * f        # virtual displacement of the material point
        if along_tether:
            proj = proj.applyfunc(lambda e: sp.integrate(sp.expand(e), (sigma, 0, l)))
        inertial += proj
    inertial[2] += I_z * psi_dd - tau_gg
    lhs = der.M * QDD + (der.C + der.W) * QD + der.G
    return (lhs - inertial).applyfunc(_canonical)


# Compact closed form (the form written in docs/derivations/reduced-tsr-model.md). d_par and d_perp are
# the components of d = R(psi) d_b along the tether (e_r) and across it (e_a).
d_par = d_bx * sp.cos(psi - alpha) - d_by * sp.sin(psi - alpha)
d_perp = d_bx * sp.sin(psi - alpha) + d_by * sp.cos(psi - alpha)
x_b = l * sp.cos(alpha) + d_bx * sp.cos(psi) - d_by * sp.sin(psi)
y_b = l * sp.sin(alpha) + d_bx * sp.sin(psi) + d_by * sp.cos(psi)
m_l = m + rho * l / 2   # m + half the tether mass: Coriolis/centrifugal weight of (l, alpha)


def compact_form() -> dict[str, sp.Basic]:
    """The model as written in the docs; ``check_compact_form`` proves it equals ``derive()``."""
    M = sp.Matrix([
        [m + rho * l, 0, -m * d_perp],
        [0, (m + rho * l / 3) * l**2, m * l * d_par],
        [-m * d_perp, m * l * d_par, I_z + m * (d_bx**2 + d_by**2)]])
    C = sp.Matrix([
        [rho * l_d / 2, -l * m_l * alpha_d, -m * d_par * psi_d],
        [l * m_l * alpha_d, l * m_l * l_d, -m * l * d_perp * psi_d],
        [m * d_par * alpha_d, m * (d_par * l_d + l * d_perp * alpha_d), 0]])
    W = 2 * w * sp.Matrix([
        [0, -l * m_l, -m * d_par],
        [l * m_l, 0, -m * l * d_perp],
        [m * d_par, m * l * d_perp, 0]])
    U = (-sp.Rational(3, 2) * m * w**2 * x_b**2 - rho * w**2 * l**3 / 2 * sp.cos(alpha) ** 2
         + sp.Rational(3, 2) * w**2 * (I_x * sp.cos(psi) ** 2 + I_y * sp.sin(psi) ** 2)
         - I_z * w**2 / 2)
    G = sp.Matrix([
        -3 * m * w**2 * x_b * sp.cos(alpha) - sp.Rational(3, 2) * rho * w**2 * l**2 * sp.cos(alpha) ** 2,
        3 * m * w**2 * x_b * l * sp.sin(alpha) + rho * w**2 * l**3 * sp.sin(alpha) * sp.cos(alpha),
        3 * m * w**2 * x_b * (d_bx * sp.sin(psi) + d_by * sp.cos(psi))
        - 3 * w**2 * (I_x - I_y) * sp.sin(psi) * sp.cos(psi)])
    return {"M": M, "C": C, "W": W, "U": U, "G": G}


def _canonical(e):
    """Canonical form of a polynomial in sin/cos of the model's angles: expand the angle sums,
    then reduce with sin^2 = 1 - cos^2 (a basis of the trigonometric polynomial ring), so an
    identity holds iff the canonical forms are equal."""
    e = sp.expand(sp.expand_trig(e))
    for a in _ANGLES:
        s_, c_ = sp.Dummy(), sp.Dummy()
        e = sp.expand(e.xreplace({sp.sin(a): s_, sp.cos(a): c_}))
        e = e.replace(lambda x: x.is_Pow and x.base == s_ and x.exp.is_Integer and x.exp >= 2,
                      lambda x: s_ ** (x.exp % 2) * (1 - c_**2) ** (x.exp // 2))
        e = sp.expand(e).xreplace({s_: sp.sin(a), c_: sp.cos(a)})
    return e


def _is_zero(e) -> bool:
    """True iff the expression (or every matrix entry) vanishes identically."""
    if isinstance(e, sp.MatrixBase):
        return all(_canonical(x) == 0 for x in e)
    return _canonical(e) == 0


def check_compact_form(der: Derivation) -> None:
    """Raise AssertionError unless the compact form equals the derived model entry by entry."""
    cf = compact_form()
    for name in ("M", "C", "W", "U", "G"):
        if not _is_zero(getattr(der, name) - cf[name]):
            raise AssertionError(f"compact form of {name} differs from the derivation")


# ----------------------------------------------------------------------------------------------
# Comparison with the chapter (documentation aid; the tests never look at the chapter's matrices).
psi_s = sp.Symbol("psi_s", real=True)      # the chapter's yaw: d = R(psi)^T d_b (eq. 9.5) => psi_s = -psi
psi_s_d = sp.Symbol("psi_s_d", real=True)
_ANGLES = (alpha, psi, psi_s)


def chapter_printed() -> dict[str, sp.Matrix]:
    """The chapter's eq. 9.19 as printed (rows already in the chapter's form, row 2 divided by l)."""
    d1x = -d_bx * sp.sin(psi_s + alpha) + d_by * sp.cos(psi_s + alpha)
    d2y = d_bx * sp.cos(psi_s + alpha) + d_by * sp.sin(psi_s + alpha)
    d1 = -d_bx * sp.sin(psi_s) + d_by * sp.cos(psi_s)
    d2 = d_bx * sp.cos(psi_s) + d_by * sp.sin(psi_s)
    M = sp.Matrix([[m, 0, m * d1x], [0, m * l, -m * d2y],
                   [m * d1x, -m * l * d2y, I_z + m * d_bx**2 + m * d_by**2]])
    N = sp.Matrix([
        [0, -m * l * (alpha_d + 2 * w), m * d2 * (-psi_s_d + 2 * w)],
        [m * (alpha_d + 2 * w), m * l_d, -m * d1 * (psi_s_d + 2 * w)],
        [m * (-alpha_d - 2 * w) * d2, m * d1 * (l_d - l * alpha_d - 2 * l * w * alpha_d), 0]])
    G = sp.Matrix([-3 * m * w**2 * sp.cos(alpha) * (d2 + l * sp.cos(alpha)),
                   3 * m * w**2 * sp.sin(alpha) * (d2 + l * sp.cos(alpha)),
                   -3 * m * w**2 * d1 * d2 - 3 * m * w**2 * d1 * l * sp.cos(alpha)])
    return {"M": M, "N": N, "G": G}


def ours_in_chapter_convention(der: Derivation) -> dict[str, sp.Matrix]:
    """Our model (rho = 0, I_x = I_y, no reel flux) in the chapter's variables: psi = -psi_s, the
    psi equation negated, row 2 divided by l. S M S, S (C+W) S, S G with S = diag(1, 1, -1)."""
    sub = {psi: -psi_s, psi_d: -psi_s_d, rho: 0, I_x: I_y}
    S = sp.diag(1, 1, -1)
    row2 = sp.diag(1, 1 / l, 1)
    out = {"M": row2 * S * der.M * S, "N": row2 * S * (der.C + der.W) * S, "G": row2 * S * der.G}
    return {k: v.subs(sub).applyfunc(lambda e: sp.trigsimp(sp.expand(e))) for k, v in out.items()}


def compare_chapter(der: Derivation) -> str:
    """Entry-by-entry report: the chapter's, ours (the chapter's convention), difference; plus the
    vector N xi'."""
    ours, chapter = ours_in_chapter_convention(der), chapter_printed()
    lines = []
    for name in ("M", "N", "G"):
        cols = 1 if name == "G" else 3
        for idx in [(i, j) for i in range(3) for j in range(cols)]:
            o, s = ours[name][idx], chapter[name][idx]
            mark = "same" if _is_zero(o - s) else "DIFFERENT"
            lines.append(f"{name}{idx[0] + 1}{idx[1] + 1 if name != 'G' else ''}: {mark}\n"
                         f"    chapter: {s}\n    ours:    {o}")
    qd_s = sp.Matrix([l_d, alpha_d, psi_s_d])
    dv = (ours["N"] * qd_s - chapter["N"] * qd_s).applyfunc(lambda e: sp.trigsimp(_canonical(e)))
    lines.append(f"(N_ours - N_chapter) xi'_s = {list(dv)}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# Code generation.
_HEADER = '''"""GENERATED by ``python tools/derive_reduced_model.py`` -- do not edit by hand.

Plain ``math`` code of the derived TSR reduced model (docs/model/tsr.md). Public API and units:
``tsrsim.systems.tsr.reduced_model``. Arguments: configuration (l, alpha, psi), rates (l_d, alpha_d,
psi_d), parameters (m, I_z, d_bx, d_by, w, rho, I_x, I_y). Matrices are returned row-major as
flat tuples.
"""
from math import cos, sin


'''


def _emit(name: str, args, outputs: list[tuple[str, list[sp.Expr]]], doc: str) -> str:
    """One function: shared common subexpressions, then one flat tuple per output."""
    flat = [e for _, exprs in outputs for e in exprs]
    used = set().union(*(sp.sympify(e).free_symbols for e in flat))
    unknown = used - set(args)
    if unknown:
        raise AssertionError(f"{name}: free symbols {unknown} are not arguments")
    repl, reduced = sp.cse(flat, symbols=sp.numbered_symbols("x"), order="canonical")
    pr = pycode
    body = [f"def {name}({', '.join(str(a) for a in args)}):", f'    """{doc}"""']
    for sym, e in repl:
        body.append(f"    {sym} = {pr(e)}")
    k, parts = 0, []
    for _, exprs in outputs:
        n = len(exprs)
        parts.append("(" + ", ".join(pr(e) for e in reduced[k:k + n]) + ("," if n == 1 else "") + ")")
        k += n
    body.append("    return " + (parts[0] if len(parts) == 1 else ", ".join(parts)))
    return "\n".join(body).replace("math.", "") + "\n"


def generate_code(der: Derivation) -> str:
    """Source of ``_reduced_model_generated.py``.

    The code is printed from the compact form (lean: the tether-frame components d_par, d_perp
    and the radial coordinate x_b are computed once), which ``check_compact_form`` has proved
    equal to the derivation before this is called.
    """
    check_compact_form(der)
    cf = compact_form()
    flat = lambda A: [A[i, j] for i in range(A.rows) for j in range(A.cols)]  # noqa: E731
    N = cf["C"] + cf["W"]
    jacobi = (QD.T * cf["M"] * QD)[0] / 2 + cf["U"]
    funcs = [
        _emit("mass_matrix", CONFIG_ARGS, [("M", flat(cf["M"]))], "M_s(xi), 9 entries row-major."),
        _emit("coriolis_matrix", STATE_ARGS, [("N", flat(N))],
              "C + W (Christoffel + gyroscopic), 9 entries row-major."),
        _emit("gravity_vector", CONFIG_ARGS, [("G", list(cf["G"]))], "G_s = dU/dxi."),
        _emit("model_terms", STATE_ARGS,
              [("M", flat(cf["M"])), ("N", flat(N)), ("G", list(cf["G"])), ("F", list(der.F_reel))],
              "(M_s, C + W, G_s, F_reel) with shared subexpressions."),
        _emit("jacobi_integral", STATE_ARGS, [("h", [jacobi])], "(h,) = 1/2 xi'^T M_s xi' + U."),
        _emit("centroid_pose", CONFIG_ARGS, [("pose", list(der.pose))], "(x_b, y_b, psi)."),
        _emit("centroid_jacobian", CONFIG_ARGS, [("J", flat(der.J))],
              "d(x_b, y_b, psi)/d(l, alpha, psi), row-major."),
    ]
    return _HEADER + "\n\n".join(funcs)


def _check_generated_names(src: str) -> None:
    """The generated code may only call sin and cos."""
    code = compile(src, str(GENERATED_PATH), "exec")
    allowed = {"cos", "sin"}
    for const in code.co_consts:
        if hasattr(const, "co_names") and set(const.co_names) - allowed:
            raise AssertionError(f"generated {const.co_name} uses {set(const.co_names) - allowed}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python tools/derive_reduced_model.py",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="only check the generated file is current")
    ap.add_argument("--print", action="store_true", dest="show", help="print the derived matrices")
    ap.add_argument("--compare-chapter", action="store_true", help="compare with the chapter's eq. 9.19")
    # --compare-seed: the former name of --compare-chapter, deprecated (hidden from --help)
    ap.add_argument("--compare-seed", action="store_true", dest="compare_seed", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    if point_mass_cw_residual() != sp.zeros(3, 1):
        raise AssertionError("the Hill Lagrangian does not reproduce the CW equations")
    der = derive()
    check_compact_form(der)
    if not _is_zero(dalembert_residual(der) - der.F_reel):
        raise AssertionError("Lagrange - d'Alembert is not the reel flux")
    src = generate_code(der)
    _check_generated_names(src)

    if args.show:
        for name in ("M", "C", "W", "G"):
            print(f"{name} =")
            sp.pprint(getattr(der, name), wrap_line=False)
        print("U =", der.U)
    if args.compare_seed:
        print("--compare-seed is deprecated: use --compare-chapter", file=sys.stderr)
    if args.compare_chapter or args.compare_seed:
        print(compare_chapter(der))
    current = GENERATED_PATH.read_text() if GENERATED_PATH.exists() else ""
    if args.check:
        if current != src:
            sys.stdout.writelines(difflib.unified_diff(
                current.splitlines(True), src.splitlines(True), str(GENERATED_PATH), "derived"))
            print(f"{GENERATED_PATH} is stale: run python tools/derive_reduced_model.py")
            return 1
        print(f"{GENERATED_PATH.name} is current")
        return 0
    if current != src:
        GENERATED_PATH.write_text(src)
        print(f"wrote {GENERATED_PATH}")
    else:
        print(f"{GENERATED_PATH.name} unchanged")
    return 0


if __name__ == "__main__":
    sys.exit(main())
