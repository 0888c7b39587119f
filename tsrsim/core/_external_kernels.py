"""Compiled part of :mod:`tsrsim.core.external_forces`: the force kernels and the one native
passive-force callback that dispatches to the simulation whose ``mjData`` it is given.

Imported only when a run needs the callback (or a kernel is called): it is what imports
numba. Every function here is compiled once and cached on disk (numba ``cache=True``):

* the callback finds the dispatch table through an external symbol that the JIT linker
  resolves when the cached code is loaded (``llvmlite.binding.add_symbol``), so its machine
  code holds no address of this process;
* a build of it without a load kernel (orbital forces and loads only), and one build per
  compiled load kernel a system hands it (``"module:attribute"`` of a numba function, e.g. a
  system's analytic contact: :func:`passive_callback`), whose code that build embeds (numba
  re-validates a cache entry against this file only, so its entry is keyed on a hash of the
  kernel's module file too: a closure variable of the callback is part of numba's cache key;
  a kernel calling compiled code of other files is not re-validated against them). A run
  without a load kernel never compiles or loads one; a build with a kernel serves every
  registered simulation, with that kernel or none.
"""
from __future__ import annotations

import ctypes
import hashlib
from pathlib import Path

import llvmlite.binding as _ll
import numba
import numpy as np
from llvmlite import ir as _ir
from numba import carray, cfunc, types
from numba.extending import intrinsic


# ---------------------------------------------------------------------------------------
# The dispatch table. Row 0 is the header: [0] the byte offset of ``xipos`` in ``mjData``,
# [1] one past the highest row in use. Rows 1.. are registered simulations (one per mjData):
# column KEY holds the address of that mjData's ``xipos`` array (0: a free row), the other
# columns the sizes and the addresses of the arrays the callback reads and writes.
CAPACITY = 256
ROW = 32
(KEY, NB, NV, CALLS, XIPOS, XIMAT, CVEL, SUBTREE_COM, CONSTS, BODIES, LOADS, WRENCH, ACC, QFRC,
 CDOF, PARENT, ROOT, DOF_BODY, CONTACT, NPLACE, NGEOM, TAB, FTAB, GEOM_XPOS, GEOM_XMAT, OUT,
 CONTRIB, NOUT) = range(28)
TABLE = np.zeros((CAPACITY + 1, ROW), dtype=np.int64)
_SYMBOL = "tsrsim_external_forces_table"
_ll.add_symbol(_SYMBOL, TABLE.ctypes.data)


@numba.njit(cache=True)
def _orbital_kernel(consts, bodies, xipos, ximat, cvel, subtree_com, out):  # pragma: no cover - jitted
    """Add the orbital force and torque (gravity gradient + rotating frame) of every enabled
    body to ``out`` (nbody, 6).

    ``consts`` = (exact, w, mu, R0, gravity_gradient); ``bodies[b]`` = (enabled, mass,
    I1, I2, I3, root body id). Few arguments: numba's dispatch cost grows with each one.
    """
    exact, w, mu, r0, gg = consts[0] != 0.0, consts[1], consts[2], consts[3], consts[4] != 0.0
    w2 = w * w
    for b in range(1, bodies.shape[0]):
        if bodies[b, 0] == 0.0:
            continue
        m = bodies[b, 1]
        x, y, z = xipos[b, 0], xipos[b, 1], xipos[b, 2]
        # CoM linear velocity: cvel is (omega, v) at the subtree CoM of the root body.
        rt = int(bodies[b, 5])
        dx, dy, dz = x - subtree_com[rt, 0], y - subtree_com[rt, 1], z - subtree_com[rt, 2]
        ox, oy, oz = cvel[b, 0], cvel[b, 1], cvel[b, 2]
        vx = cvel[b, 3] + oy * dz - oz * dy
        vy = cvel[b, 4] + oz * dx - ox * dz
        if exact:
            px, py, pz = r0 + x, y, z
            p2 = px * px + py * py + pz * pz
            p = np.sqrt(p2)
            k = mu / (p2 * p)
            ax = -k * px + mu / (r0 * r0) + w2 * x + 2.0 * w * vy
            ay = -k * py + w2 * y - 2.0 * w * vx
            az = -k * pz
            cx, cy, cz = px / p, py / p, pz / p
            kgg = 3.0 * k
        else:
            ax = 3.0 * w2 * x + 2.0 * w * vy
            ay = -2.0 * w * vx
            az = -w2 * z
            cx, cy, cz = 1.0, 0.0, 0.0
            kgg = 3.0 * w2
        out[b, 0] += m * ax
        out[b, 1] += m * ay
        out[b, 2] += m * az
        # Torque in the body's inertial axes (ximat is R, inertial axes -> world; a vector's
        # body components are R^T times its world components).
        i0, i1, i2 = bodies[b, 2], bodies[b, 3], bodies[b, 4]
        # Rotating-frame torque (the frame turns at w about +z; derivation and checks in
        # docs/derivations/rotating-frame-attitude.md), body axes, I = diag(i0, i1, i2):
        #   tau_rot = w I (wr x z) - w wr x (I z) - w z x (I wr) - w^2 z x (I z)
        #           = 2 w wr x (J z) + w^2 z x (J z),   J = tr(I)/2 - I = sum m rho rho^T
        # (wr: angular velocity relative to the frame, z: the frame's +z; the second form is the
        # Coriolis and centrifugal torque over the body's extent). With s = i0 + i1 + i2,
        # 2 J = diag(s - 2 i0, s - 2 i1, s - 2 i2) = diag(j0, j1, j2). Zero for spin about z
        # along a principal axis (z = +-e_k, wr || z).
        z0, z1, z2 = ximat[b, 6], ximat[b, 7], ximat[b, 8]
        wr0 = ximat[b, 0] * ox + ximat[b, 3] * oy + ximat[b, 6] * oz
        wr1 = ximat[b, 1] * ox + ximat[b, 4] * oy + ximat[b, 7] * oz
        wr2 = ximat[b, 2] * ox + ximat[b, 5] * oy + ximat[b, 8] * oz
        s = i0 + i1 + i2
        j0, j1, j2 = s - 2.0 * i0, s - 2.0 * i1, s - 2.0 * i2
        t0 = w * (j2 * wr1 * z2 - j1 * wr2 * z1) - w2 * (i2 - i1) * z1 * z2
        t1 = w * (j0 * wr2 * z0 - j2 * wr0 * z2) - w2 * (i0 - i2) * z2 * z0
        t2 = w * (j1 * wr0 * z1 - j0 * wr1 * z0) - w2 * (i1 - i0) * z0 * z1
        if gg:
            c0 = ximat[b, 0] * cx + ximat[b, 3] * cy + ximat[b, 6] * cz
            c1 = ximat[b, 1] * cx + ximat[b, 4] * cy + ximat[b, 7] * cz
            c2 = ximat[b, 2] * cx + ximat[b, 5] * cy + ximat[b, 8] * cz
            ic0, ic1, ic2 = i0 * c0, i1 * c1, i2 * c2
            t0 += kgg * (c1 * ic2 - c2 * ic1)
            t1 += kgg * (c2 * ic0 - c0 * ic2)
            t2 += kgg * (c0 * ic1 - c1 * ic0)
        out[b, 3] += ximat[b, 0] * t0 + ximat[b, 1] * t1 + ximat[b, 2] * t2
        out[b, 4] += ximat[b, 3] * t0 + ximat[b, 4] * t1 + ximat[b, 5] * t2
        out[b, 5] += ximat[b, 6] * t0 + ximat[b, 7] * t1 + ximat[b, 8] * t2


@numba.njit(cache=True)
def _project_wrenches(parent, root, dof_body, cdof, subtree_com, xipos, wrench, acc, qfrc):  # pragma: no cover - jitted
    """``qfrc += sum_b J_b^T wrench_b``: body wrenches (force, torque; the force acting at the
    body's CoM ``xipos``, world axes) as generalized forces, in O(nbody + nv).

    What MuJoCo does with ``xfrc_applied`` (one ``mj_applyFT``, i.e. one Jacobian, per body:
    O(nbody x depth), the dominant cost for a 20-segment tether), done as its RNE does it:
    each wrench moved to the CoM of its kinematic tree (``subtree_com[root]``, the point of
    ``cdof``), summed over subtrees from the leaves (a parent's id is smaller than its
    children's), then projected on each dof's motion axis ``cdof = (angular, linear)``.
    ``acc`` (nbody, 6) is scratch.
    """
    nb = wrench.shape[0]
    for b in range(nb):
        for k in range(6):
            acc[b, k] = 0.0
    for b in range(nb - 1, 0, -1):
        fx, fy, fz = wrench[b, 0], wrench[b, 1], wrench[b, 2]
        c = root[b]
        rx = xipos[b, 0] - subtree_com[c, 0]
        ry = xipos[b, 1] - subtree_com[c, 1]
        rz = xipos[b, 2] - subtree_com[c, 2]
        acc[b, 0] += wrench[b, 3] + ry * fz - rz * fy
        acc[b, 1] += wrench[b, 4] + rz * fx - rx * fz
        acc[b, 2] += wrench[b, 5] + rx * fy - ry * fx
        acc[b, 3] += fx
        acc[b, 4] += fy
        acc[b, 5] += fz
        p = parent[b]
        if p > 0:
            for k in range(6):
                acc[p, k] += acc[b, k]
    for i in range(qfrc.size):
        b = dof_body[i]
        s = 0.0
        for k in range(6):
            s += cdof[i, k] * acc[b, k]
        qfrc[i] += s


@intrinsic
def _ptr(typingctx, addr):
    """An int64 address as a void pointer."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.voidptr))
    return types.voidptr(types.int64), codegen


@intrinsic
def _address(typingctx, ptr):
    """A void pointer as an int64 address."""
    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], _ir.IntType(64))
    return types.int64(types.voidptr), codegen


@intrinsic
def _table(typingctx):
    """The address of :data:`TABLE`: an external symbol, resolved when the code is loaded."""
    def codegen(context, builder, signature, args):
        gv = builder.module.globals.get(_SYMBOL)
        if gv is None:
            gv = _ir.GlobalVariable(builder.module, _ir.IntType(64), _SYMBOL)
            gv.linkage = "external"
        return builder.bitcast(gv, context.get_value_type(types.voidptr))
    return types.voidptr(), codegen


def _build(fingerprint: int, kernel):
    # The kernel is a global, not a closure variable: numba keys a cache entry on the pickled
    # closure values, and a pickled dispatcher differs between processes (a miss every time).
    global _contact_kernel
    contact = kernel is not None
    if contact:
        _contact_kernel = kernel

    @cfunc(types.void(types.voidptr, types.voidptr), nopython=True, cache=True)
    def passive(m, d):  # pragma: no cover - native
        if fingerprint == 0:  # (never: the hash of the sources this code embeds, for the cache key)
            return
        table = carray(_table(), (CAPACITY + 1, ROW), np.int64)
        # This mjData's xipos pointer (public layout, offset in the header) names its row.
        key = carray(_ptr(_address(d) + table[0, 0]), (1,), np.int64)[0]
        r = 1
        end = table[0, 1]
        while r < end and table[r, KEY] != key:
            r += 1
        if r >= end:  # not a registered simulation (another mjData of the process): nothing to add
            return
        row = table[r]
        row[CALLS] += 1
        nb, nv = row[NB], row[NV]
        xipos = carray(_ptr(row[XIPOS]), (nb, 3), np.float64)
        cvel = carray(_ptr(row[CVEL]), (nb, 6), np.float64)
        subtree_com = carray(_ptr(row[SUBTREE_COM]), (nb, 3), np.float64)
        wrench = carray(_ptr(row[WRENCH]), (nb, 6), np.float64)
        loads = carray(_ptr(row[LOADS]), (nb, 6), np.float64)
        for b in range(nb):
            for k in range(6):
                wrench[b, k] = loads[b, k]
        _orbital_kernel(carray(_ptr(row[CONSTS]), (5,), np.float64), carray(_ptr(row[BODIES]), (nb, 6), np.float64),
                        xipos, carray(_ptr(row[XIMAT]), (nb, 9), np.float64), cvel, subtree_com, wrench)
        if contact and row[CONTACT] != 0:  # analytic contact, evaluated at this stage's state
            npl, ng = row[NPLACE], row[NGEOM]
            contrib = carray(_ptr(row[CONTRIB]), (nb, 6), np.float64)
            _contact_kernel(
                carray(_ptr(row[TAB]), (npl, 7), np.int64), carray(_ptr(row[FTAB]), (npl, 19), np.float64),
                carray(_ptr(row[GEOM_XPOS]), (ng, 3), np.float64), carray(_ptr(row[GEOM_XMAT]), (ng, 9), np.float64),
                xipos, cvel, subtree_com, carray(_ptr(row[OUT]), (npl, row[NOUT]), np.float64), contrib,
            )
            for b in range(nb):
                for k in range(6):
                    wrench[b, k] += contrib[b, k]
        _project_wrenches(
            carray(_ptr(row[PARENT]), (nb,), np.int64), carray(_ptr(row[ROOT]), (nb,), np.int64),
            carray(_ptr(row[DOF_BODY]), (nv,), np.int64), carray(_ptr(row[CDOF]), (nv, 6), np.float64),
            subtree_com, xipos, wrench, carray(_ptr(row[ACC]), (nb, 6), np.float64),
            carray(_ptr(row[QFRC]), (nv,), np.float64),
        )

    return passive


@numba.njit(cache=True)
def _no_contact(tab, ftab, geom_xpos, geom_xmat, xipos, cvel, subtree_com, out, contrib):  # pragma: no cover
    """Stands for the load kernel in the build without one."""
    return


# the build without a kernel calls this (never: its branch is dead); a build with a kernel
# compiles against it, set by _build
_contact_kernel = _no_contact


def _fingerprint(ref: str) -> int:
    """Hash of the kernel's reference and of its module's source, whose code the build embeds."""
    import importlib

    module = importlib.import_module(ref.partition(":")[0])
    digest = hashlib.sha256(ref.encode() + b"\0" + Path(module.__file__).read_bytes()).digest()
    return int.from_bytes(digest[:7], "little") | 1


_native = {}  # kernel reference (None: no kernel) -> (cfunc, ctypes pointer), built on first use


def passive_callback(kernel: str | None = None):
    """The native callback as a ctypes function pointer (for ``mujoco.set_mjcb_passive``).

    ``kernel``: ``"module:attribute"`` of a compiled load kernel (a ``numba.njit`` function
    ``(tab, ftab, geom_xpos, geom_xmat, xipos, cvel, subtree_com, out, contrib)``, its table
    row written by :class:`tsrsim.core.external_forces.ExternalForces` from the ``load``
    object the system hands it), or None: the build without one."""
    if kernel not in _native:
        if kernel is None:
            fn = _build(1, None)
        else:
            from tsrsim.systems import load

            fn = _build(_fingerprint(kernel), load(kernel))  # compiled here, or loaded from the disk cache
        pointer = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(fn.address)
        _native[kernel] = (fn, pointer)
    return _native[kernel][1]


def installed(current) -> bool:
    """Whether ``current`` (``mujoco.get_mjcb_passive()``) is one of this module's builds."""
    return current is not None and any(current is p for _, p in _native.values())
