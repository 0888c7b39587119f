"""Gripper-handle contact models (docs/model/contact.md; the chapter, eq. 9.23-9.26).

Contact places are gripper geoms that can touch the target's handle cylinder: finger-link
capsules (their axis segment is the contact geometry) and the front plane (one face of a
geom, see :class:`PlaneFace`). Both models report, per place and in a fixed order, the
same :class:`ContactReport`: whether it touches, the penetration, the force the GRIPPER
exerts ON THE TARGET (world = orbital frame O), the contact point and the planar wrench
``(F_x, F_y, M_z)`` of that force about a reference point (the capture-area centre).

**Analytic** (:class:`AnalyticContact`). For a link of radius ``r_g`` and the handle of
radius ``r_t``, with ``p_g``, ``p_t`` the closest points of the two axis segments::

    d = |p_t - p_g|,   delta = d - (r_g + r_t)   (delta < 0: collision),   n = (p_t - p_g) / d
    F = max(0, k_g |delta| - k_c deltadot) n      on the target (eq. 9.23); -F on the link (9.24)
    T_target = d_t x F,  T_link = d_g x (-F)       d_*: CoM -> contact point (9.25, 9.26)

``deltadot = n . (v_t - v_g)`` is d(delta)/dt from the velocities of the two bodies at the
contact point, negative while the bodies approach; the chapter's ``k_c deltadot`` is read as
damping that opposes the approach (``-k_c deltadot`` with this sign). A penalty force never
pulls: when the damping term would make the total tensile it is clipped to zero. For the
front plane the place is the palm block (the box behind the face, ``max_depth`` thick, its
edges, side walls and back face included): ``delta`` is the least signed distance from the
block to the handle axis, minimised exactly over the axis (:func:`_segment_box_min`), minus
``r_t``; the handle may be longer than the face (the bundled one is), its deepest point over
the face's interior counts. Where the nearest feature at that point is the face itself,
``n`` is the plane's outward normal and the contact point is placed along the axis at the
centroid of the (linear) penetration profile over the part of the axis that lies over the
face, so a handle lying parallel to the plane is pushed at the middle of the line contact
and the point moves continuously as the handle tilts; elsewhere (an edge, a side wall, the
back) ``n`` points from the block to the axis, so a handle arriving from the side or from
behind is pushed off from zero penetration instead of meeting the face's full depth at
once. The contact point is midway between the two surfaces along ``n``. The handle's flat
end faces are treated as rounded (segment distance), i.e. exact except for a finger
touching the handle beyond its end.

**MuJoCo native** (:class:`MujocoContact`, :func:`add_mujoco_pairs`). Explicit ``<pair>``
elements between each place geom and the handle, with ``solref``/``solimp`` from
:func:`mujoco_contact_params` (derivation in ``docs/derivations/mujoco-contact-stiffness.md``)::

    static force / penetration = -solref[0] / ((1 - d) * efc_diagA),   solimp = (d, d, ...)
    efc_diagA = body_invweight0[b1, 0] + body_invweight0[b2, 0]   (fixed at compile time)

so ``solref[0] = -k (1 - d) / (n_points m_eff)`` with ``m_eff = 1 / efc_diagA``, exact and
independent of the configuration. ``d`` is set to MuJoCo's minimum (1e-4): larger
impedance inflates the contact's apparent inertia by ``1 + d/(1-d) A/efc_diagA``
(``A`` the exact inverse inertia along the normal): 10x for ``d = 0.9`` when
``efc_diagA = A``, and the impact lasts sqrt(10) times longer than the spring's.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numba
import numpy as np
from llvmlite import ir as _llvm_ir
from numba.core import cgutils as _cgutils
from numba.core import types as _nb_types
from numba.extending import intrinsic as _intrinsic

MIN_IMPEDANCE = float(mujoco.mjMINIMP)  # 1e-4: the smallest solimp d MuJoCo accepts

_PARALLEL_SIN2 = 1e-12  # sin^2 of the angle below which two axes count as parallel
_TINY_LEN2 = 1e-24      # m^2: a segment shorter than 1e-12 m is a point


@_intrinsic
def _fma(typingctx, a, b, c):
    """``a * b + c`` with one rounding (LLVM ``llvm.fma.f64``), in jitted code.

    NumPy's small dot and matrix-vector products (BLAS, ``A @ x``) accumulate with fused
    multiply-adds from a zero start, ``fma(a2, b2, fma(a1, b1, fma(a0, b0, 0)))``: the
    kernels that replace them use the same chain so that their results agree bit for bit.
    """
    sig = _nb_types.float64(_nb_types.float64, _nb_types.float64, _nb_types.float64)

    def codegen(context, builder, signature, args):
        f64 = _llvm_ir.DoubleType()
        fn = _cgutils.get_or_insert_function(builder.module, _llvm_ir.FunctionType(f64, [f64, f64, f64]),
                                             "llvm.fma.f64")
        a_, b_, c_ = (context.cast(builder, v, t, _nb_types.float64) for v, t in zip(args, signature.args))
        return builder.call(fn, [a_, b_, c_])

    return sig, codegen


# ---------------------------------------------------------------------------------------
# Places

@dataclass(frozen=True)
class PlaneFace:
    """A plane contact face of a gripper geom, in that geom's frame G.

    The face is ``{x_G : n_G . x_G = offset_m}`` with outward normal ``n_G`` (pointing from
    the gripper toward the target), bounded to ``|t1 . x_G| <= e1, |t2 . x_G| <= e2``.
    A handle-axis point counts if it lies over the face (widened by the handle radius: the
    block's edges and side walls, see the module docstring) and not farther than
    ``max_depth_m`` + the handle radius behind it: the block behind the face, ``max_depth_m``
    thick, pushes a handle beside or behind it away (it is never pulled through).
    ``None`` values are taken from a box geom whose face is axis-aligned: offset = the
    half-size along ``n_G``, extents = the other two half-sizes, max depth = the box's
    thickness. ``np.inf`` extents make the face unbounded.
    """

    normal_G: tuple[float, float, float] = (0.0, 1.0, 0.0)
    offset_m: float | None = None
    half_extent_m: tuple[float, float] | None = None
    max_depth_m: float | None = None


@dataclass(frozen=True)
class ContactPlace:
    """One contact place: a gripper geom (capsule/cylinder axis, or a plane face)."""

    name: str
    geom: str
    face: PlaneFace | None = None  # None: the geom's local-z axis segment (capsule, cylinder)

    @property
    def is_plane(self) -> bool:
        return self.face is not None


#: The TSR gripper's seven contact places (docs/model/tsr.md), in report order.
TSR_PLACES: tuple[ContactPlace, ...] = (
    ContactPlace("a0a1", "a0a1_geom"),
    ContactPlace("a1a2", "a1a2_geom"),
    ContactPlace("b0b1", "b0b1_geom"),
    ContactPlace("b1b2", "b1b2_geom"),
    ContactPlace("c0c1", "c0c1_geom"),
    ContactPlace("c1c2", "c1c2_geom"),
    ContactPlace("front_plane", "front_plane", PlaneFace((0.0, 1.0, 0.0))),
)
TSR_HANDLE_GEOM = "handle"


# ---------------------------------------------------------------------------------------
# Report

@dataclass
class ContactReport:
    """Per-place contact state, world (= orbital O) axes; rows follow ``names``.

    ``force_O`` is the force of the gripper ON THE TARGET (the force on the gripper is its
    negative); ``wrench_O[i] = (F_x, F_y, M_z)`` is that force and its moment about
    ``reference_point_O``. Inactive places have zero force, penetration and point.
    """

    names: tuple[str, ...]
    active: np.ndarray          # (n,) bool: touching (penetration > 0)
    penetration: np.ndarray     # (n,) m, >= 0
    force_O: np.ndarray         # (n, 3) N, gripper on target
    point_O: np.ndarray         # (n, 3) m
    wrench_O: np.ndarray        # (n, 3) (N, N, N m) about reference_point_O
    reference_point_O: np.ndarray  # (3,) m
    n_contacts: np.ndarray      # (n,) int: contacts merged per place (analytic: 0 or 1)

    @property
    def total_force_O(self) -> np.ndarray:
        """Sum over places of the force on the target, N."""
        return self.force_O.sum(axis=0)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def as_dict(self) -> dict:
        """Plain lists, for JSON log messages."""
        return {
            "names": list(self.names), "active": self.active.tolist(),
            "penetration": self.penetration.tolist(), "force_O": self.force_O.tolist(),
            "point_O": self.point_O.tolist(), "wrench_O": self.wrench_O.tolist(),
            "reference_point_O": self.reference_point_O.tolist(),
            "n_contacts": self.n_contacts.tolist(),
        }


def _name2id(model, objtype, name: str, what: str) -> int:
    i = mujoco.mj_name2id(model, objtype, name)
    if i < 0:
        raise ValueError(f"no {what} named {name!r} in the model")
    return i


def _reference_point(model, data, site_id: int, reference_point_O) -> np.ndarray:
    if reference_point_O is not None:
        ref = np.asarray(reference_point_O, dtype=float)
        if ref.shape != (3,):
            raise ValueError(f"reference_point_O: expected shape (3,), found {ref.shape}")
        return ref
    if site_id >= 0:
        return data.site_xpos[site_id].copy()
    return np.zeros(3)


# ---------------------------------------------------------------------------------------
# Geometry kernels

@numba.njit(cache=True)
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@numba.njit(cache=True)
def _segment_params(p0x, p0y, p0z, d1x, d1y, d1z, q0x, q0y, q0z, d2x, d2y, d2z):  # pragma: no cover - jitted
    """Parameters (s, t) in [0, 1]^2 of the closest points p0 + s d1 and q0 + t d2.

    Minimises the convex quadratic |p0 + s d1 - q0 - t d2|^2 over the unit square: the
    unconstrained s, clamped, then t for that s, clamped, then s again for a clamped t
    (the optimum lies on that path for a convex quadratic on a box). Parallel axes have
    a segment of optimal pairs: the middle of the overlap is returned, so a line contact
    is loaded at its centre. Zero-length segments are points.
    """
    rx, ry, rz = p0x - q0x, p0y - q0y, p0z - q0z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    if a <= _TINY_LEN2:
        if e <= _TINY_LEN2:
            return 0.0, 0.0
        return 0.0, _clamp01(f / e)
    c = d1x * rx + d1y * ry + d1z * rz
    if e <= _TINY_LEN2:
        return _clamp01(-c / a), 0.0
    b = d1x * d2x + d1y * d2y + d1z * d2z
    denom = a * e - b * b
    if denom > _PARALLEL_SIN2 * a * e:
        s = _clamp01((b * f - c * e) / denom)
    else:
        # Q's end points projected on P's parameter: t = 0 -> -c/a, t = 1 -> (b - c)/a.
        s0, s1 = -c / a, (b - c) / a
        lo, hi = max(0.0, min(s0, s1)), min(1.0, max(s0, s1))
        if lo <= hi:
            s = 0.5 * (lo + hi)
        elif max(s0, s1) < 0.0:
            s = 0.0
        else:
            s = 1.0
    t = (b * s + f) / e
    if t < 0.0:
        t = 0.0
        s = _clamp01(-c / a)
    elif t > 1.0:
        t = 1.0
        s = _clamp01((b - c) / a)
    return s, t


def closest_points_segments(p0, p1, q0, q1) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """Closest points of segments [p0, p1] and [q0, q1] (3-vectors).

    Returns (point_p, point_q, s, t, distance) with point_p = p0 + s (p1 - p0), etc.
    """
    p0, p1, q0, q1 = (np.asarray(v, dtype=float) for v in (p0, p1, q0, q1))
    d1, d2 = p1 - p0, q1 - q0
    s, t = _segment_params(p0[0], p0[1], p0[2], d1[0], d1[1], d1[2], q0[0], q0[1], q0[2], d2[0], d2[1], d2[2])
    pp, pq = p0 + s * d1, q0 + t * d2
    return pp, pq, s, t, float(np.linalg.norm(pq - pp))


@numba.njit(cache=True)
def _clip(lo, hi, g0, g1, bound):
    """Restrict [lo, hi] to where g0 + (g1 - g0) lam <= bound (Liang-Barsky step)."""
    dg = g1 - g0
    if dg == 0.0 or not np.isfinite(bound):
        return (lo, hi) if g0 <= bound else (1.0, 0.0)
    lam = (bound - g0) / dg
    if dg > 0.0:
        return lo, min(hi, lam)
    return max(lo, lam), hi


_TIE_M = 1e-12  # m: signed distances this close count as equal (round-off)


@numba.njit(cache=True)
def _box_sdf(w1, w2, wn, e1, e2, thick):
    """Signed distance of the point (w1, w2, wn) (face frame) to the palm block and its unit
    gradient (g1, g2, gn); ``front`` is True where the nearest feature is the front face.

    The block is ``|w1| <= e1, |w2| <= e2, -thick <= wn <= 0`` (the face at wn = 0).
    Outside: the Euclidean distance; inside: minus the distance to the nearest face (the
    front face wins ties).
    """
    v1 = w1 - min(max(w1, -e1), e1)
    v2 = w2 - min(max(w2, -e2), e2)
    vn = wn - min(max(wn, -thick), 0.0)
    de = np.sqrt(v1 * v1 + v2 * v2 + vn * vn)
    if de > 0.0:
        return de, v1 / de, v2 / de, vn / de, (v1 == 0.0 and v2 == 0.0 and vn > 0.0)
    # inside (or on the surface): max of the six face functions
    best, g1, g2, gn, front = wn, 0.0, 0.0, 1.0, True
    if -thick - wn > best:
        best, g1, g2, gn, front = -thick - wn, 0.0, 0.0, -1.0, False
    if abs(w1) - e1 > best:
        best, g1, g2, gn, front = abs(w1) - e1, (1.0 if w1 >= 0.0 else -1.0), 0.0, 0.0, False
    if abs(w2) - e2 > best:
        best, g1, g2, gn, front = abs(w2) - e2, 0.0, (1.0 if w2 >= 0.0 else -1.0), 0.0, False
    return best, g1, g2, gn, front


@numba.njit(cache=True)
def _segment_box_min(u10, u11, u20, u21, sd0, sd1, e1, e2, thick, lo, hi):  # pragma: no cover - jitted
    """The deepest point of the axis segment ``lam in [lo, hi]`` against the palm block.

    Minimises the block's signed distance f(lam) along the axis (convex: the signed distance
    of a convex set is convex, and the axis is a line). Exact: f is, outside the block, the
    square root of a convex piecewise quadratic whose pieces end where the axis crosses one
    of the block's six face planes, and inside it the maximum of six linear functions; its
    minimum is therefore at an end, at a crossing, at a piece's stationary point, or (inside)
    where two of the linear functions are equal. Every such candidate is evaluated, in that
    order. Returns (f, lam, g1, g2, gn, front) at the minimiser (the first one on ties).

    Scalar code on homogeneous tuples (no arrays, no sort: the pieces are visited in
    ascending order by finding each next break point): numba compiles it quickly.
    """
    d1, d2, dn = u11 - u10, u21 - u20, sd1 - sd0
    # the six face functions, a + b lam (inside: f = max of them)
    a = (u10 - e1, -u10 - e1, u20 - e2, -u20 - e2, sd0, -thick - sd0)
    b = (d1, -d1, d2, -d2, dn, -dn)
    wa, wb = (u10, u20, sd0), (d1, d2, dn)
    wu, wl = (e1, e2, 0.0), (-e1, -e2, -thick)
    best, blam, bg1, bg2, bgn, bfront = np.inf, lo, 0.0, 0.0, 1.0, True
    # candidates: the ends, the face-plane crossings (a_k + b_k lam = 0), where two face
    # functions are equal (pairs k < j in order), then per piece between consecutive break
    # points (lo, the crossings, hi) an interior point and the stationary point of its
    # squared distance outside the block
    cur, l1, piece = lo, lo, False
    for c in range(2 + 6 + 15 + 2 * 7):  # at most 7 pieces (8 break points), two candidates each
        if c < 2:
            lam = lo if c == 0 else hi
        elif c < 8:
            k = c - 2
            if b[k] == 0.0:
                continue
            lam = -a[k] / b[k]
            if not lo < lam < hi:
                continue
        elif c < 23:
            q, k = c - 8, 0
            while q >= 5 - k:
                q -= 5 - k
                k += 1
            j = k + 1 + q
            db = b[k] - b[j]
            if db == 0.0:
                continue
            lam = (a[j] - a[k]) / db
            if not lo < lam < hi:
                continue
        elif not piece:  # the next piece [cur, l1]: l1 the least break point above cur
            if not cur < hi:
                break
            l1 = hi
            for k in range(6):
                if b[k] != 0.0:
                    x = -a[k] / b[k]
                    if cur < x < l1:
                        l1 = x
            lam = 0.5 * (cur + l1)  # an interior point of the piece (a line contact's flat minimum)
            piece = True
        else:  # the piece's stationary point, then on to the next piece
            mid = 0.5 * (cur + l1)
            num, den = 0.0, 0.0
            for k in range(3):
                # excess beyond the slab [lower, upper] of this axis on the piece: w - bound
                w = wa[k] + mid * wb[k]
                if w > wu[k]:
                    ca = wa[k] - wu[k]
                elif w < wl[k]:
                    ca = wa[k] - wl[k]
                else:
                    continue
                num += ca * wb[k]
                den += wb[k] * wb[k]
            l0, cur, piece = cur, l1, False
            if not den > 0.0:
                continue
            lam = -num / den
            if not l0 < lam < l1:
                continue
        f, g1, g2, gn, front = _box_sdf(u10 + lam * d1, u20 + lam * d2, sd0 + lam * dn, e1, e2, thick)
        # the first minimiser; within round-off of a tie, the front face's (a line contact
        # along the face has a flat minimum whose ends lie on the face's edges)
        if f < best - _TIE_M or (front and not bfront and f <= best + _TIE_M):
            best, blam, bg1, bg2, bgn, bfront = f, lam, g1, g2, gn, front
    return best, blam, bg1, bg2, bgn, bfront


# tab (int) columns: kind (0 axis, 1 plane), gripper geom, gripper body, gripper root,
#                    handle geom, handle body, handle root
# ftab (float) columns: 0 r_g, 1 half-length_g, 2 r_t, 3 half-length_t, 4 k_g, 5 k_c,
#                       6-8 n_G, 9 offset, 10-12 t1_G, 13-15 t2_G, 16 e1, 17 e2, 18 max depth
# out columns: 0 active, 1 delta, 2 deltadot, 3-5 F on target, 6-8 point, 9-11 n, 12 |F|
_OUT_COLS = 13


@numba.njit(cache=True)
def _point_velocity(cvel, subtree_com, body, root, px, py, pz):  # pragma: no cover - jitted
    """World velocity of the material point at p of ``body`` (cvel: (omega, v) at root CoM)."""
    wx, wy, wz = cvel[body, 0], cvel[body, 1], cvel[body, 2]
    rx, ry, rz = px - subtree_com[root, 0], py - subtree_com[root, 1], pz - subtree_com[root, 2]
    return (cvel[body, 3] + wy * rz - wz * ry,
            cvel[body, 4] + wz * rx - wx * rz,
            cvel[body, 5] + wx * ry - wy * rx)


@numba.njit(cache=True)
def _analytic_kernel(tab, ftab, geom_xpos, geom_xmat, xipos, cvel, subtree_com, out,
                     contrib):  # pragma: no cover - jitted
    """Evaluate every place; write ``out`` (nplace, 13) and the loads ``contrib`` (nbody, 6)."""
    contrib[:, :] = 0.0
    for i in range(tab.shape[0]):
        for k in range(_OUT_COLS):
            out[i, k] = 0.0
        gg, gb, gr, hg, hb, hr = tab[i, 1], tab[i, 2], tab[i, 3], tab[i, 4], tab[i, 5], tab[i, 6]
        r_t, hl_t, k_g, k_c = ftab[i, 2], ftab[i, 3], ftab[i, 4], ftab[i, 5]
        # handle axis segment: centre -/+ half-length along the geom's local z
        cx, cy, cz = geom_xpos[hg, 0], geom_xpos[hg, 1], geom_xpos[hg, 2]
        ux, uy, uz = geom_xmat[hg, 2], geom_xmat[hg, 5], geom_xmat[hg, 8]
        h0x, h0y, h0z = cx - hl_t * ux, cy - hl_t * uy, cz - hl_t * uz
        hdx, hdy, hdz = 2.0 * hl_t * ux, 2.0 * hl_t * uy, 2.0 * hl_t * uz
        if tab[i, 0] == 0:
            r_g, hl_g = ftab[i, 0], ftab[i, 1]
            gx, gy, gz = geom_xpos[gg, 0], geom_xpos[gg, 1], geom_xpos[gg, 2]
            ax, ay, az = geom_xmat[gg, 2], geom_xmat[gg, 5], geom_xmat[gg, 8]
            g0x, g0y, g0z = gx - hl_g * ax, gy - hl_g * ay, gz - hl_g * az
            gdx, gdy, gdz = 2.0 * hl_g * ax, 2.0 * hl_g * ay, 2.0 * hl_g * az
            s, t = _segment_params(g0x, g0y, g0z, gdx, gdy, gdz, h0x, h0y, h0z, hdx, hdy, hdz)
            pgx, pgy, pgz = g0x + s * gdx, g0y + s * gdy, g0z + s * gdz
            ptx, pty, ptz = h0x + t * hdx, h0y + t * hdy, h0z + t * hdz
            wx, wy, wz = ptx - pgx, pty - pgy, ptz - pgz
            dist = np.sqrt(wx * wx + wy * wy + wz * wz)
            if dist > 1e-12:
                nx, ny, nz = wx / dist, wy / dist, wz / dist
            else:
                # axes intersect (intrusion = both radii): the common perpendicular, toward
                # the handle's centre; beyond the model's intended range.
                nx, ny, nz = ay * uz - az * uy, az * ux - ax * uz, ax * uy - ay * ux
                nn = np.sqrt(nx * nx + ny * ny + nz * nz)
                if nn < 1e-12:  # parallel too: any perpendicular of the handle axis
                    nx, ny, nz = (uy, -ux, 0.0) if abs(uz) < 0.9 else (0.0, uz, -uy)
                    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
                nx, ny, nz = nx / nn, ny / nn, nz / nn
                if nx * (cx - gx) + ny * (cy - gy) + nz * (cz - gz) < 0.0:
                    nx, ny, nz = -nx, -ny, -nz
            delta = dist - (r_g + r_t)
            along = r_g + 0.5 * delta  # midway between the surfaces
            px, py, pz = pgx + along * nx, pgy + along * ny, pgz + along * nz
        else:
            ox, oy, oz = geom_xpos[gg, 0], geom_xpos[gg, 1], geom_xpos[gg, 2]
            R = geom_xmat[gg]
            # handle end points in the plane geom's frame: x_G = R^T (x - o)
            ex, ey, ez = h0x - ox, h0y - oy, h0z - oz
            x0 = (R[0] * ex + R[3] * ey + R[6] * ez, R[1] * ex + R[4] * ey + R[7] * ez,
                  R[2] * ex + R[5] * ey + R[8] * ez)
            ex, ey, ez = ex + hdx, ey + hdy, ez + hdz
            x1 = (R[0] * ex + R[3] * ey + R[6] * ez, R[1] * ex + R[4] * ey + R[7] * ez,
                  R[2] * ex + R[5] * ey + R[8] * ez)
            nGx, nGy, nGz, off = ftab[i, 6], ftab[i, 7], ftab[i, 8], ftab[i, 9]
            sd0 = nGx * x0[0] + nGy * x0[1] + nGz * x0[2] - off
            sd1 = nGx * x1[0] + nGy * x1[1] + nGz * x1[2] - off
            u10 = ftab[i, 10] * x0[0] + ftab[i, 11] * x0[1] + ftab[i, 12] * x0[2]
            u11 = ftab[i, 10] * x1[0] + ftab[i, 11] * x1[1] + ftab[i, 12] * x1[2]
            u20 = ftab[i, 13] * x0[0] + ftab[i, 14] * x0[1] + ftab[i, 15] * x0[2]
            u21 = ftab[i, 13] * x1[0] + ftab[i, 14] * x1[1] + ftab[i, 15] * x1[2]
            e1, e2 = ftab[i, 16], ftab[i, 17]
            lo, hi = 0.0, 1.0
            # Over the face widened by r_t: beside the face the palm block's rounded edges and
            # side walls touch the handle (a lateral approach ramps up from zero instead of
            # switching on at the depth where the axis first passes over the face).
            lo, hi = _clip(lo, hi, u10, u11, e1 + r_t)
            lo, hi = _clip(lo, hi, -u10, -u11, e1 + r_t)
            lo, hi = _clip(lo, hi, u20, u21, e2 + r_t)
            lo, hi = _clip(lo, hi, -u20, -u21, e2 + r_t)
            thick = ftab[i, 18]
            lo, hi = _clip(lo, hi, -sd0, -sd1, thick + r_t)
            if lo > hi:  # the axis does not pass over the face
                out[i, 1] = np.nan
                out[i, 2] = np.nan
                continue
            # The deepest point of the (clipped) axis against the palm block: the minimum of
            # the block's signed distance along the axis, over the whole clipped axis (a
            # handle longer than the face is loaded over the face's interior).
            f, lam, b1, b2, bn, front = _segment_box_min(u10, u11, u20, u21, sd0, sd1, e1, e2, thick, lo, hi)
            delta = f - r_t
            if front:
                # The nearest feature is the face itself: n = the face normal; the point is
                # the centroid of the positive part of the linear penetration profile over
                # the part of the axis that lies over the face (a line contact is loaded at
                # its middle, and the point moves continuously as the handle tilts).
                flo, fhi = _clip(lo, hi, u10, u11, e1)
                flo, fhi = _clip(flo, fhi, -u10, -u11, e1)
                flo, fhi = _clip(flo, fhi, u20, u21, e2)
                flo, fhi = _clip(flo, fhi, -u20, -u21, e2)
                if not flo <= fhi:  # round-off at an edge: the minimiser itself
                    flo = fhi = lam
                e_lo = r_t - (sd0 + flo * (sd1 - sd0))  # penetration at the ends over the face
                e_hi = r_t - (sd0 + fhi * (sd1 - sd0))
                if e_lo > 0.0 and e_hi > 0.0:
                    tau = (e_lo + 2.0 * e_hi) / (3.0 * (e_lo + e_hi))
                elif e_lo > 0.0:
                    tau = e_lo / (e_lo - e_hi) / 3.0
                elif e_hi > 0.0:
                    tau0 = -e_lo / (e_hi - e_lo)
                    tau = tau0 + (1.0 - tau0) * 2.0 / 3.0
                else:
                    tau = 0.5
                lam = flo + tau * (fhi - flo)
                b1, b2, bn = 0.0, 0.0, 1.0
            # n from the block to the axis (its signed distance's gradient), in world axes
            vx = bn * nGx + b1 * ftab[i, 10] + b2 * ftab[i, 13]
            vy = bn * nGy + b1 * ftab[i, 11] + b2 * ftab[i, 14]
            vz = bn * nGz + b1 * ftab[i, 12] + b2 * ftab[i, 15]
            nx = R[0] * vx + R[1] * vy + R[2] * vz
            ny = R[3] * vx + R[4] * vy + R[5] * vz
            nz = R[6] * vx + R[7] * vy + R[8] * vz
            if front:
                back = -0.5 * (r_t + sd0 + lam * (sd1 - sd0))  # axis point -> midway between the surfaces
            else:
                back = -0.5 * (r_t + f)
            px, py, pz = h0x + lam * hdx + back * nx, h0y + lam * hdy + back * ny, h0z + lam * hdz + back * nz
        vg = _point_velocity(cvel, subtree_com, gb, gr, px, py, pz)
        vt = _point_velocity(cvel, subtree_com, hb, hr, px, py, pz)
        deltadot = nx * (vt[0] - vg[0]) + ny * (vt[1] - vg[1]) + nz * (vt[2] - vg[2])
        out[i, 1] = delta
        out[i, 2] = deltadot
        out[i, 9], out[i, 10], out[i, 11] = nx, ny, nz
        if delta >= 0.0:
            continue
        out[i, 0] = 1.0
        out[i, 6], out[i, 7], out[i, 8] = px, py, pz
        fmag = k_g * (-delta) - k_c * deltadot
        if fmag <= 0.0:  # a penalty force never pulls
            continue
        fx, fy, fz = fmag * nx, fmag * ny, fmag * nz
        out[i, 3], out[i, 4], out[i, 5], out[i, 12] = fx, fy, fz, fmag
        for body, sgn in ((hb, 1.0), (gb, -1.0)):
            if body == 0:
                continue
            dx, dy, dz = px - xipos[body, 0], py - xipos[body, 1], pz - xipos[body, 2]
            contrib[body, 0] += sgn * fx
            contrib[body, 1] += sgn * fy
            contrib[body, 2] += sgn * fz
            contrib[body, 3] += sgn * (dy * fz - dz * fy)
            contrib[body, 4] += sgn * (dz * fx - dx * fz)
            contrib[body, 5] += sgn * (dx * fy - dy * fx)


@numba.njit(cache=True)
def _analytic_report_kernel(out, ref_src, active, penetration, force, point, wrench, ref,
                            n_contacts):  # pragma: no cover - jitted
    """:meth:`AnalyticContact.report`'s arrays from the evaluation ``out``: ``penetration =
    -delta`` where active, else 0; ``wrench = (F_x, F_y, r_x F_y - r_y F_x) * active`` with
    ``r = point - ref``. (It takes the evaluation's output rather than calling
    :func:`_analytic_kernel`: :meth:`AnalyticContact.report` calls the two in turn.)
    """
    rx0, ry0, rz0 = ref_src[0], ref_src[1], ref_src[2]
    ref[0], ref[1], ref[2] = rx0, ry0, rz0
    for i in range(out.shape[0]):
        a = out[i, 0] > 0.0
        s = 1.0 if a else 0.0
        active[i] = a
        n_contacts[i] = 1 if a else 0
        penetration[i] = -out[i, 1] if a else 0.0
        fx, fy = out[i, 3], out[i, 4]
        px, py = out[i, 6], out[i, 7]
        force[i, 0], force[i, 1], force[i, 2] = fx, fy, out[i, 5]
        point[i, 0], point[i, 1], point[i, 2] = px, py, out[i, 8]
        wrench[i, 0] = fx * s
        wrench[i, 1] = fy * s
        wrench[i, 2] = ((px - rx0) * fy - (py - ry0) * fx) * s


@numba.njit(cache=True)
def _mujoco_report_kernel(geoms, dists, efc_address, exclude, frames, pos, friction, dims, efc_force,
                          pyramidal, hg, place_of, ref, force, penetration, point, wrench, count,
                          active):  # pragma: no cover - jitted
    """:meth:`MujocoContact.report`'s accumulation over ``data.contact`` (outputs zeroed on entry).

    Per contact between the handle and a place geom (in contact order): the force of
    ``mj_contactForce`` (pyramid decoded, or the elliptic components copied), rotated to world
    axes as NumPy's ``frame.T @ f`` does (FMA chain), signed for the target; summed per place
    with its moment about ``ref``, the force-weighted point and the deepest penetration.
    """
    n = force.shape[0]
    moment_pts = np.zeros((n, 3))
    weight = np.zeros(n)
    pos_sum = np.zeros((n, 3))
    mz = np.zeros(n)
    f6 = np.zeros(6)
    for c in range(geoms.shape[0]):
        g0, g1 = geoms[c, 0], geoms[c, 1]
        if not ((g0 == hg or g1 == hg) and dists[c] < 0.0):
            continue
        other = g0 if g1 == hg else g1
        i = place_of[other] if 0 <= other < place_of.shape[0] else -1
        if i < 0 or exclude[c] != 0 or efc_address[c] < 0:
            continue
        # mj_contactForce: force:torque in the contact frame
        adr, dim = efc_address[c], dims[c]
        for k in range(6):
            f6[k] = 0.0
        if pyramidal:
            if dim == 1:
                f6[0] = efc_force[adr]
            else:
                f6[0] = 0.0
                for k in range(2 * (dim - 1)):
                    f6[0] += efc_force[adr + k]
                for k in range(dim - 1):
                    f6[k + 1] = (efc_force[adr + 2 * k] - efc_force[adr + 2 * k + 1]) * friction[c, k]
        else:
            for k in range(dim):
                f6[k] = efc_force[adr + k]
        # force on geom2 in world axes, frame^T f; the target's side decides the sign
        sgn = -1.0 if g0 == hg else 1.0
        fw = np.empty(3)
        for k in range(3):
            fw[k] = sgn * _fma(frames[c, 6 + k], f6[2], _fma(frames[c, 3 + k], f6[1],
                                                             _fma(frames[c, k], f6[0], 0.0)))
        px, py, pz = pos[c, 0], pos[c, 1], pos[c, 2]
        force[i, 0] += fw[0]
        force[i, 1] += fw[1]
        force[i, 2] += fw[2]
        mz[i] += (px - ref[0]) * fw[1] - (py - ref[1]) * fw[0]
        fn = f6[0]
        moment_pts[i, 0] += fn * px
        moment_pts[i, 1] += fn * py
        moment_pts[i, 2] += fn * pz
        weight[i] += fn
        pos_sum[i, 0] += px
        pos_sum[i, 1] += py
        pos_sum[i, 2] += pz
        count[i] += 1
        if -dists[c] > penetration[i]:
            penetration[i] = -dists[c]
    for i in range(n):
        active[i] = count[i] > 0
        if active[i]:
            for k in range(3):
                point[i, k] = moment_pts[i, k] / weight[i] if weight[i] > 0 else pos_sum[i, k] / count[i]
        wrench[i, 0] = force[i, 0]
        wrench[i, 1] = force[i, 1]
        wrench[i, 2] = mz[i]


# ---------------------------------------------------------------------------------------
# Analytic model

_AXIS_TYPES = (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER))
_CONE_PYRAMIDAL = int(mujoco.mjtCone.mjCONE_PYRAMIDAL)


def _face_table(model, geom_id: int, face: PlaneFace, place: str) -> list[float]:
    """Face row of the kernel table: n_G, offset, t1_G, t2_G, extents, max depth."""
    n = np.asarray(face.normal_G, dtype=float)
    if n.shape != (3,) or not np.isfinite(n).all() or np.linalg.norm(n) == 0:
        raise ValueError(f"place {place!r}: normal_G must be a non-zero 3-vector, got {face.normal_G!r}")
    n = n / np.linalg.norm(n)
    axis = int(np.argmax(np.abs(n)))
    aligned = abs(abs(n[axis]) - 1.0) < 1e-12
    is_box = int(model.geom_type[geom_id]) == int(mujoco.mjtGeom.mjGEOM_BOX)
    size = model.geom_size[geom_id]
    if aligned:
        t1 = np.eye(3)[(axis + 1) % 3]
        t2 = np.cross(n, t1)
    else:
        t1 = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n, t1)
    box_ok = is_box and aligned

    def from_box(value, what, box_value):
        if value is not None:
            return value
        if not box_ok:
            raise ValueError(f"place {place!r}: give PlaneFace.{what} "
                             "(only an axis-aligned face of a box has a default)")
        return box_value

    offset = float(from_box(face.offset_m, "offset_m", size[axis]))
    e1, e2 = from_box(face.half_extent_m, "half_extent_m", (size[(axis + 1) % 3], size[(axis + 2) % 3]))
    depth = float(from_box(face.max_depth_m, "max_depth_m", 2.0 * size[axis]))
    return [*n, offset, *t1, *t2, float(e1), float(e2), depth]


class AnalyticContact:
    """Penalty contact of the chapter (eq. 9.23-9.26) between contact places and the handle.

    Args:
      model, data: the MuJoCo model and data (arrays are bound once).
      places: the contact places, in report order.
      handle_geom: name of the target's handle geom (cylinder or capsule, axis = local z).
      k_g: contact stiffness, N/m.  k_c: contact damping, N s/m.
      reference_site: site whose position is the wrench reference point (e.g. the
        capture-area centre); None: the world origin unless ``report`` is given a point.

    Evaluation reads ``geom_xpos``, ``geom_xmat``, ``xipos``, ``cvel`` and ``subtree_com``:
    positions and velocities must be current (after ``mj_forward``, or inside MuJoCo's
    passive callback). MuJoCo's own collisions of the place geoms must be off
    (:func:`disable_mujoco_pairs`). Two ways to apply the forces:

    * held: :meth:`apply` adds the loads to ``ExternalForces.loads`` (held over the next
      physics step); :meth:`step_held` does it once per physics step;
    * per stage: ``ExternalForces(model, data, orbital, contact=this)`` evaluates it at every
      integrator stage inside the (native) passive callback, with the orbital forces; or
      :meth:`passive` adds the forces to ``qfrc_passive`` from a user's own Python callback.
    """

    #: its compiled kernel, handed to the external-forces callback (tsrsim.core.external_forces)
    kernel = "tsrsim.systems.tsr.contact:_analytic_kernel"

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, places=TSR_PLACES,
                 handle_geom: str = TSR_HANDLE_GEOM, k_g: float = 500.0, k_c: float = 0.0,
                 reference_site: str | None = None):
        if not (np.isfinite(k_g) and k_g >= 0 and np.isfinite(k_c) and k_c >= 0):
            raise ValueError(f"k_g and k_c must be finite and >= 0, got k_g={k_g!r}, k_c={k_c!r}")
        self.model, self.data = model, data
        self.places = tuple(places)
        self.names = tuple(p.name for p in self.places)
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"place names must be unique, got {self.names}")
        self.k_g, self.k_c = float(k_g), float(k_c)
        hg = _name2id(model, mujoco.mjtObj.mjOBJ_GEOM, handle_geom, "handle geom")
        if int(model.geom_type[hg]) not in _AXIS_TYPES:
            raise ValueError(f"handle geom {handle_geom!r} must be a cylinder or capsule")
        hb = model.geom_bodyid[hg]
        r_t, hl_t = model.geom_size[hg, 0], model.geom_size[hg, 1]
        tab, ftab = [], []
        for p in self.places:
            g = _name2id(model, mujoco.mjtObj.mjOBJ_GEOM, p.geom, f"geom (place {p.name!r})")
            b = model.geom_bodyid[g]
            if b == hb:
                raise ValueError(f"place {p.name!r}: geom {p.geom!r} is on the handle's body")
            row = np.zeros(19)
            row[2:6] = r_t, hl_t, k_g, k_c
            if p.is_plane:
                row[6:19] = _face_table(model, g, p.face, p.name)
            else:
                gtype = int(model.geom_type[g])
                if gtype == int(mujoco.mjtGeom.mjGEOM_SPHERE):
                    row[0:2] = model.geom_size[g, 0], 0.0
                elif gtype in _AXIS_TYPES:
                    row[0:2] = model.geom_size[g, 0], model.geom_size[g, 1]
                else:
                    raise ValueError(f"place {p.name!r}: geom {p.geom!r} must be a capsule, cylinder or "
                                     "sphere, or the place needs a PlaneFace")
            tab.append([int(p.is_plane), g, b, model.body_rootid[b], hg, hb, model.body_rootid[hb]])
            ftab.append(row)
        self._tab = np.array(tab, dtype=np.int64).reshape(-1, 7)
        self._ftab = np.array(ftab, dtype=float).reshape(-1, 19)
        self._site = -1 if reference_site is None else _name2id(model, mujoco.mjtObj.mjOBJ_SITE, reference_site, "site")
        self._handle_body = int(hb)
        self._place_bodies = [int(b) for b in self._tab[:, 2]]
        self.out = np.zeros((len(self.places), _OUT_COLS))
        self.contrib = np.zeros((model.nbody, 6))   # loads of the last evaluation
        self._applied = np.zeros((model.nbody, 6))  # what apply() last added to its loads
        self._args = (self._tab, self._ftab, data.geom_xpos, data.geom_xmat, data.xipos, data.cvel,
                      data.subtree_com, self.out, self.contrib)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self) -> None:
        """Evaluate every place at the data's current positions and velocities."""
        _analytic_kernel(*self._args)

    @property
    def delta(self) -> np.ndarray:
        """Intrusion delta per place, m (< 0: collision; NaN: handle not over the face)."""
        return self.out[:, 1]

    @property
    def deltadot(self) -> np.ndarray:
        """d(delta)/dt per place, m/s (< 0 while approaching)."""
        return self.out[:, 2]

    def apply(self, loads: np.ndarray) -> None:
        """Evaluate and add the loads (world force, torque at each CoM) to ``loads`` (nbody, 6).

        What the previous call added to the same array is removed first, so the other
        loads in it are kept and repeated calls do not accumulate.
        """
        if loads.shape != self.contrib.shape:
            raise ValueError(f"loads: expected shape {self.contrib.shape}, found {loads.shape}")
        self.evaluate()
        loads -= self._applied
        loads += self.contrib
        self._applied[:] = self.contrib

    def step_held(self, loads: np.ndarray | None, nstep: int = 1) -> None:
        """``nstep`` physics steps, the contact evaluated at the start of each and held.

        ``loads``: the array the installed passive callback applies (``ExternalForces.loads``;
        note that ``ExternalForces`` installs no callback when it has no orbital model and
        its loads are zero on entry), or None to use ``data.xfrc_applied`` itself (when no
        callback owns it).
        """
        m, d = self.model, self.data
        if loads is None:
            loads = d.xfrc_applied
        for _ in range(nstep):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)
            self.apply(loads)
            mujoco.mj_step(m, d)

    def passive(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Per-stage application, for a passive callback: add the forces to ``qfrc_passive``."""
        self.evaluate()
        forced = np.flatnonzero(self.out[:, 12] > 0.0)
        if forced.size == 0:
            return
        bodies = {self._handle_body}
        bodies.update(self._place_bodies[i] for i in forced)
        c, qfrc, xipos = self.contrib, data.qfrc_passive, data.xipos
        for b in bodies:
            if b > 0:
                mujoco.mj_applyFT(model, data, c[b, :3], c[b, 3:], xipos[b], b, qfrc)

    def report(self, model=None, data=None, reference_point_O=None, evaluate: bool = True) -> ContactReport:
        """The :class:`ContactReport` at the current state (``evaluate=False``: of the last evaluation)."""
        if data is not None and data is not self.data:
            raise ValueError("AnalyticContact.report: data is not the MjData this model is bound to")
        # The evaluation (unless evaluate=False), then every report array in one kernel call.
        n = self.out.shape[0]
        ref = ref_out = np.empty(3)
        if reference_point_O is not None:  # the report keeps the caller's point (as an array)
            ref = src = _reference_point(self.model, self.data, self._site, reference_point_O)
        else:
            src = self.__dict__.get("_ref_src")
            if src is None:  # bound once: the site's row of site_xpos (a view), or the origin
                src = self._ref_src = (self.data.site_xpos[self._site] if self._site >= 0 else np.zeros(3))
        active, pen, ncont = np.empty(n, dtype=bool), np.empty(n), np.empty(n, dtype=int)
        force, point, wrench = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        if evaluate:
            _analytic_kernel(*self._args)
        _analytic_report_kernel(self.out, src, active, pen, force, point, wrench, ref_out, ncont)
        return ContactReport(names=self.names, active=active, penetration=pen, force_O=force, point_O=point,
                             wrench_O=wrench, reference_point_O=ref, n_contacts=ncont)


def disable_mujoco_pairs(spec_or_model, places=TSR_PLACES, handle_geom: str = TSR_HANDLE_GEOM) -> None:
    """Switch MuJoCo's own collisions of the place geoms off (analytic mode).

    Sets ``contype = conaffinity = 0`` on every place geom (they then collide with nothing
    in MuJoCo; the handle keeps its own settings) and, on an ``MjSpec``, deletes explicit
    pairs between a place geom and the handle. A compiled model cannot lose a pair: an
    explicit one there is an error.
    """
    names = {p.geom for p in places}
    if isinstance(spec_or_model, mujoco.MjSpec):
        spec = spec_or_model
        for name in names:
            g = spec.geom(name)
            if g is None:
                raise ValueError(f"no geom named {name!r} in the spec")
            g.contype, g.conaffinity = 0, 0
        for pair in list(spec.pairs):
            if {pair.geomname1, pair.geomname2} & names and handle_geom in (pair.geomname1, pair.geomname2):
                spec.delete(pair)
        return
    model = spec_or_model
    ids = {_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n, "geom") for n in names}
    hg = _name2id(model, mujoco.mjtObj.mjOBJ_GEOM, handle_geom, "handle geom")
    for k in range(model.npair):
        pair = {int(model.pair_geom1[k]), int(model.pair_geom2[k])}
        if pair & ids and hg in pair:
            raise ValueError(f"explicit contact pair {k} between a place geom and the handle: "
                             "remove it from the spec (disable_mujoco_pairs(spec)) before compiling")
    for g in ids:
        model.geom_contype[g] = 0
        model.geom_conaffinity[g] = 0


# ---------------------------------------------------------------------------------------
# MuJoCo native contact

def contact_mass(model: mujoco.MjModel, geom1: str, geom2: str) -> float:
    """Effective mass MuJoCo's regularisation uses for a contact between two geoms, kg.

    ``1 / efc_diagA`` of the contact's normal row: ``body_invweight0`` (translational) of
    both bodies, computed at compile time in ``qpos0`` (not the exact inverse inertia at
    the contact, which ``mjENBL_DIAGEXACT`` would use). Frictionless and elliptic cones.
    """
    b = [model.geom_bodyid[_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g, "geom")] for g in (geom1, geom2)]
    inv = model.body_invweight0[b[0], 0] + model.body_invweight0[b[1], 0]
    if inv <= 0:
        raise ValueError(f"contact {geom1!r}-{geom2!r}: both bodies are fixed")
    return 1.0 / inv


def mujoco_contact_params(k_N_m: float, c_N_s_m: float, m_eff_kg: float, d: float = MIN_IMPEDANCE,
                          n_points: int = 1, width_m: float = 1e-3) -> tuple[list[float], list[float]]:
    """(solref, solimp) of a MuJoCo contact with static stiffness k and damping c.

    For a constant impedance ``d`` (``solimp = (d, d, ...)``) and direct ``solref``,
    MuJoCo's constraint force is ``f = (K I |r| - B I v_n) / R`` at rest, with
    ``K = -solref[0]/d^2``, ``B = -solref[1]/d``, ``I = d`` and
    ``R = (1 - d)/d / m_eff``, i.e. ``f = (-solref[0] |r| - solref[1] v_n) / ((1 - d) m_eff)``
    (v_n the separation speed). Hence ``solref = -(k, c) (1 - d) / (n_points m_eff)`` when
    ``n_points`` MuJoCo contacts share the load (a line contact gives two).

    Args:
      k_N_m, c_N_s_m: stiffness N/m and damping N s/m of the place.
      m_eff_kg: the mass of :func:`contact_mass` (1 / efc_diagA), kg.
      d: impedance, in [1e-4, 0.9999]. Keep it minimal: the contact's apparent inertia is
        inflated by ``1 + d/(1-d) A/efc_diagA`` (A the exact inverse inertia).
      n_points: MuJoCo contacts expected per place.
      width_m: solimp width (irrelevant for a constant impedance; kept positive).
    """
    if not (MIN_IMPEDANCE <= d <= float(mujoco.mjMAXIMP)):
        raise ValueError(f"impedance d must be in [{MIN_IMPEDANCE}, {mujoco.mjMAXIMP}], got {d!r}")
    if not (k_N_m > 0 and c_N_s_m >= 0 and m_eff_kg > 0 and n_points >= 1):
        raise ValueError("need k > 0, c >= 0, m_eff > 0, n_points >= 1; "
                         f"got {k_N_m}, {c_N_s_m}, {m_eff_kg}, {n_points}")
    scale = (1.0 - d) / (n_points * m_eff_kg)
    # Both solref entries must be <= 0 (direct format); -0.0 for c = 0 is accepted.
    return [-k_N_m * scale, -c_N_s_m * scale], [d, d, width_m, 0.5, 2.0]


def _pyramid_factor(mu: float, impratio: float) -> float:
    """Static normal force of a condim-3 pyramidal contact / frictionless, same solref, solimp.

    Four edges share the normal load, each with ``R_py = 2 mu^2/impratio (1 + mu^2) R_n``.
    """
    return 4.0 / (2.0 * mu * mu / impratio * (1.0 + mu * mu))


def _places_points(spec, places, points_per_place) -> dict[str, int]:
    """MuJoCo contacts expected per place.

    A capsule crossing the handle: 1. The handle lying on the front plane (a line contact):
    with MuJoCo 4's default native CCD and multi-CCD, one contact at each end of the line
    (measured); multi-CCD off: a single contact somewhere along the line; libccd (native CCD
    off) gave 3 or 4 depending on a tilt, so it needs an explicit count.
    """
    flags = spec.option.disableflags
    plane_points = 1 if flags & mujoco.mjtDisableBit.mjDSBL_MULTICCD else 2
    given = dict(points_per_place or {})
    unknown = set(given) - {p.name for p in places}
    if unknown:
        raise ValueError(f"points_per_place: unknown places {sorted(unknown)}")
    pts = {}
    for p in places:
        if p.name in given:
            pts[p.name] = int(given[p.name])
        elif p.is_plane and flags & mujoco.mjtDisableBit.mjDSBL_NATIVECCD:
            raise ValueError(f"place {p.name!r}: with mjDSBL_NATIVECCD the number of contacts of a line "
                             "contact is not fixed; give points_per_place explicitly")
        else:
            pts[p.name] = plane_points if p.is_plane else 1
    return pts


def pair_name(place: ContactPlace) -> str:
    """Name of the explicit MuJoCo pair of a place."""
    return f"contact_{place.name}"


def add_mujoco_pairs(spec: mujoco.MjSpec, places=TSR_PLACES, handle_geom: str = TSR_HANDLE_GEOM,
                     k_N_m: float = 500.0, c_N_s_m: float = 0.0, friction: float = 0.0,
                     d: float = MIN_IMPEDANCE, points_per_place: dict[str, int] | None = None) -> dict:
    """Add one explicit ``<pair>`` per place (place geom, handle) with k, c as close as MuJoCo allows.

    Call when the spec is otherwise complete (the effective masses come from compiling it);
    then compile it again. Frictionless (condim 1) unless ``friction`` > 0 (condim 3). An
    explicit pair replaces the two geoms' dynamic (contype/conaffinity) collision.

    Returns {place name: {"solref", "solimp", "m_eff_kg", "n_points"}} for the log.
    """
    if spec.option.enableflags & mujoco.mjtEnableBit.mjENBL_DIAGEXACT:
        raise ValueError("mjENBL_DIAGEXACT makes MuJoCo regularise with the exact, configuration-dependent "
                         "inverse inertia: the contact stiffness would vary with the finger pose and the "
                         "contact point; disable it for the native contact model")
    if friction < 0:
        raise ValueError(f"friction must be >= 0, got {friction!r}")
    pts = _places_points(spec, places, points_per_place)
    existing = {p.name for p in spec.pairs}
    for p in places:
        if pair_name(p) in existing:
            raise ValueError(f"the spec already has a pair named {pair_name(p)!r}")
        spec.add_pair(name=pair_name(p), geomname1=p.geom, geomname2=handle_geom,
                      condim=3 if friction > 0 else 1, friction=[friction, friction, 0.005, 1e-4, 1e-4],
                      solref=[-1.0, 0.0], solimp=[d, d, 1e-3, 0.5, 2.0])
    model = spec.compile()
    factor = 1.0
    if friction > 0 and spec.option.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL:
        factor = _pyramid_factor(friction, spec.option.impratio)
    out = {}
    for p in places:
        m_eff = contact_mass(model, p.geom, handle_geom)
        solref, solimp = mujoco_contact_params(k_N_m, c_N_s_m, m_eff * factor, d, pts[p.name])
        pair = spec.pair(pair_name(p))
        pair.solref, pair.solimp = solref, solimp
        out[p.name] = {"solref": solref, "solimp": solimp, "m_eff_kg": m_eff, "n_points": pts[p.name]}
    return out


class MujocoContact:
    """Reads MuJoCo's contacts between the places and the handle as a :class:`ContactReport`.

    Args:
      model: a model built with :func:`add_mujoco_pairs` (or any model: contacts between a
        place geom and the handle are mapped whatever produced them).
      places, handle_geom: as for :class:`AnalyticContact`.
      reference_site: site for the wrench reference point (None: world origin).
    """

    def __init__(self, model: mujoco.MjModel, places=TSR_PLACES, handle_geom: str = TSR_HANDLE_GEOM,
                 reference_site: str | None = None):
        self.places = tuple(places)
        self.names = tuple(p.name for p in self.places)
        self._hg = _name2id(model, mujoco.mjtObj.mjOBJ_GEOM, handle_geom, "handle geom")
        self._place_of = {_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, p.geom, f"geom (place {p.name!r})"): i
                          for i, p in enumerate(self.places)}
        self._site = -1 if reference_site is None else _name2id(model, mujoco.mjtObj.mjOBJ_SITE, reference_site, "site")
        self._f6 = np.zeros(6)

    def stiffness_N_m(self, model: mujoco.MjModel) -> dict[str, float]:
        """Static stiffness per MuJoCo contact of each place's explicit pair, N/m.

        A place whose contact MuJoCo resolves into n points (a line contact: 2) has n times
        this; :func:`add_mujoco_pairs` divides by the expected n.
        """
        out = {}
        for p in self.places:
            k = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_PAIR, pair_name(p))
            if k < 0:
                continue
            solref, dimp = model.pair_solref[k], model.pair_solimp[k, 1]
            m_eff = contact_mass(model, p.geom, mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, self._hg))
            out[p.name] = -solref[0] * m_eff / (1.0 - dimp) if solref[0] < 0 else float("nan")
        return out

    def report(self, model: mujoco.MjModel, data: mujoco.MjData, reference_point_O=None) -> ContactReport:
        """Contacts of the last ``mj_forward``/``mj_step``, summed per place."""
        n = len(self.places)
        force, point, wrench = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        count, pen, active = np.zeros(n, dtype=int), np.zeros(n), np.zeros(n, dtype=bool)
        ref = _reference_point(model, data, self._site, reference_point_O)
        if data.ncon:
            place_of = self.__dict__.get("_place_arr")
            if place_of is None:  # geom id -> place index (-1: not a place), built once
                place_of = np.full(max(self._place_of, default=-1) + 1, -1, dtype=np.int64)
                for g, i in self._place_of.items():
                    place_of[g] = i
                self._place_arr = place_of
            con = data.contact  # strided views of the contact structs
            _mujoco_report_kernel(con.geom, con.dist, con.efc_address, con.exclude, con.frame, con.pos,
                                  con.friction, con.dim, data.efc_force,
                                  int(model.opt.cone) == _CONE_PYRAMIDAL, self._hg, place_of, ref,
                                  force, pen, point, wrench, count, active)
        return ContactReport(names=self.names, active=active, penetration=pen, force_O=force,
                             point_O=point, wrench_O=wrench, reference_point_O=ref, n_contacts=count)

