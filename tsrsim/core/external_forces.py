"""Orbital environment of every simulated body (docs/model/frames-and-orbit.md), and the external body wrenches of
a run, applied inside MuJoCo's passive-force callback.

The world frame of the MuJoCo model is the platform's orbital frame O xyz (x radial
outward, y along-track, z orbit normal), which rotates at the orbital rate ``w`` about
+z. MuJoCo integrates as if that frame were inertial, so the fictitious and tidal
forces are applied here, per body, at its centre of mass:

* ``hill`` (linearised Clohessy-Wiltshire), per unit mass::

      f/m = (3 w^2 x + 2 w yd,  -2 w xd,  -w^2 z)

* ``exact``: two-body gravity about a circular reference orbit of radius
  ``R0 = (mu / w^2)^(1/3)``, in the same rotating frame::

      f/m = g(R0 ex + r) - g(R0 ex) - 2 w ez x v - w ez x (w ez x r),  g(p) = -mu p / |p|^3

* the gravity-gradient torque ``tau_gg = 3 mu/|p|^3 c x (I c)`` (``c`` the radial unit
  vector, ``I`` the body's inertia about its CoM; in ``hill`` mode ``mu/|p|^3 = w^2`` and
  ``c = ex``);
* in both modes, the rotating-frame torque on the body's attitude (body axes; ``wr`` its
  angular velocity relative to O, ``z`` O's +z)::

      tau_rot = w I (wr x z) - w wr x (I z) - w z x (I wr) - w^2 z x (I z)

  the torque about the CoM of the Coriolis and centrifugal forces over the body's extent
  (MuJoCo integrates ``I dwr/dt = tau - wr x I wr``; the inertial rate is ``wr + w z``). It
  vanishes for spin about the orbit normal along a principal axis (the planar models).
  Derivation: docs/derivations/rotating-frame-attitude.md.

A body with its forcing off (``disabled_bodies``) gets none of these: it moves as if O
were inertial (docs/decisions/0108-rotating-frame-attitude.md).

The forces are evaluated from the state at which the integrator needs them: the
simulation installs :class:`ExternalForces` inside MuJoCo's passive-force callback, which
runs at every RK4 stage (so RK4 stays fourth order), and adds their generalized forces to
``qfrc_passive`` in the same stage. The velocity of each CoM comes from ``cvel`` of the
same stage, so the Coriolis term is never stale.

Several simulations in one process (docs/decisions/0221-per-data-passive-dispatch.md).
MuJoCo's callbacks are process-global; the one installed here is a native function that
looks up the ``mjData`` it is given in a table of registered simulations (keyed by the
address of that ``mjData``'s ``xipos`` array, which Python reads from the NumPy view and
the callback from the ``mjData`` struct, at the offset the bindings' ``mujoco.introspect``
gives), and applies that simulation's forces. Simulations in threads (``mj_step`` releases
the GIL), interleaved in one thread, or stepped by ``mujoco.rollout`` on registered
``MjData``s do not see each other; an ``mjData`` that is not registered gets nothing.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import mujoco
import numpy as np

MU_EARTH = 3.986004418e14  # m^3/s^2


def _kernels():
    """The compiled kernels (imports numba on first use)."""
    from tsrsim.core import _external_kernels

    return _external_kernels


@dataclass(frozen=True)
class OrbitSettings:
    """Resolved orbital settings (see :class:`tsrsim.scenario.OrbitConfig`)."""

    model: str = "hill"
    rate_rad_s: float = 0.001033
    gravity_gradient_torque: bool = True
    mu: float = MU_EARTH

    @property
    def radius_m(self) -> float:
        """Reference orbit radius R0 = (mu / w^2)^(1/3), m."""
        return (self.mu / self.rate_rad_s**2) ** (1.0 / 3.0)


class OrbitalForces:
    """Per-body orbital forcing of one compiled model and its data.

    Args:
      model, data: the MuJoCo model and data it acts on (arrays are bound once).
      settings: orbital model, rate and switches.
      disabled_bodies: names of bodies whose forcing is off (e.g. the chapter's target).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, settings: OrbitSettings,
                 disabled_bodies: tuple[str, ...] = ()):
        if settings.model not in ("hill", "exact"):
            raise ValueError(f"orbit model must be 'hill' or 'exact', got {settings.model!r}")
        self.settings = settings
        self.enabled = np.ones(model.nbody, dtype=np.bool_)
        self.enabled[0] = False
        for name in disabled_bodies:
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if bid < 0:
                raise ValueError(f"orbit.disabled_bodies: no body named {name!r}")
            self.enabled[bid] = False
        consts = np.array([settings.model == "exact", settings.rate_rad_s, settings.mu,
                           settings.radius_m, settings.gravity_gradient_torque], dtype=float)
        bodies = np.column_stack([self.enabled, model.body_mass, model.body_inertia,
                                  model.body_rootid]).astype(float)
        # MjData arrays are views whose memory never moves: bind them once.
        self._args = (consts, bodies, data.xipos, data.ximat, data.cvel, data.subtree_com)

    def add_to(self, out: np.ndarray) -> None:
        """Add the orbital forces/torques (world axes, at each CoM) to ``out`` (nbody, 6)."""
        _kernels()._orbital_kernel(*self._args, out)


# ----------------------------------------------------------------------------------------
# Layout of mjData, for the callback to find its xipos pointer.

_C_SIZES = {"char": 1, "unsigned char": 1, "mjtByte": 1, "mjtBool": 1, "int": 4, "unsigned int": 4,
            "float": 4, "double": 8, "mjtNum": 8, "mjtSize": 8, "size_t": 8, "uintptr_t": 8,
            "int64_t": 8, "uint64_t": 8, "int32_t": 4, "uint32_t": 4}


def _layout(type_) -> tuple[int, int]:
    """(size, alignment) in bytes of a type of ``mujoco.introspect`` (x86-64 / arm64 C ABI)."""
    from mujoco.introspect import ast_nodes, enums, structs

    if isinstance(type_, ast_nodes.PointerType):
        return 8, 8
    if isinstance(type_, ast_nodes.ArrayType):
        size, align = _layout(type_.inner_type)
        return size * int(np.prod(type_.extents)), align
    name = type_.name
    if name in _C_SIZES:
        return _C_SIZES[name], _C_SIZES[name]
    if name in enums.ENUMS:
        return 4, 4
    if name in structs.STRUCTS:
        return _struct_layout(name)[:2]
    raise TypeError(f"no C layout known for {name!r}")


def _struct_layout(name: str, field: str | None = None) -> tuple[int, int, int]:
    """(size, alignment, offset of ``field`` or -1) of the struct ``name``."""
    from mujoco.introspect import structs

    offset, align, found = 0, 1, -1
    for f in structs.STRUCTS[name].fields:
        size, a = _layout(f.type)
        offset = -(-offset // a) * a
        if f.name == field:
            found = offset
        offset += size
        align = max(align, a)
    return -(-offset // align) * align, align, found


_XIPOS_OFFSET = None


def _xipos_offset() -> int:
    global _XIPOS_OFFSET
    if _XIPOS_OFFSET is None:
        off = _struct_layout("mjData", "xipos")[2]
        if off < 0:
            raise RuntimeError("mujoco.introspect: mjData has no field xipos")
        _XIPOS_OFFSET = off
    return _XIPOS_OFFSET


# ----------------------------------------------------------------------------------------
# The registry of simulations the native callback serves (its table: tsrsim.core._external_kernels).

_lock = threading.Lock()
_active = 0  # registered rows; the callback is installed while there is one
_checked = False  # the layout was checked on a scratch mjData
_kernel_of: dict[int, str] = {}  # row -> the load kernel it needs (rows with one only)
_installed_kernel: str | None = None  # the load kernel of the installed build


def _register(arrays: dict[int, int | np.ndarray], key: int, kernel: str | None = None) -> int:
    """Write a row of the table (the key last) and install the callback; returns the row.
    ``kernel``: the row's compiled load kernel (``"module:attribute"``), or None."""
    global _active
    k = _kernels()
    table = k.TABLE
    with _lock:
        _install(k, kernel)
        free = np.flatnonzero(table[1:, k.KEY] == 0)
        if not free.size:
            raise RuntimeError(f"more than {k.CAPACITY} simulations with external forces at once")
        r = int(free[0]) + 1
        row = np.zeros(k.ROW, dtype=np.int64)
        for col, value in arrays.items():
            row[col] = value.ctypes.data if isinstance(value, np.ndarray) else int(value)
        table[r, 1:] = row[1:]
        table[r, k.KEY] = key  # last: the row is complete when its key can match
        table[0, 1] = max(int(table[0, 1]), r + 1)
        _active += 1
        if kernel is not None:
            _kernel_of[r] = kernel
        return r


def _unregister(r: int) -> None:
    global _active
    k = _kernels()
    with _lock:
        k.TABLE[r, k.KEY] = 0
        k.TABLE[r, 1:] = 0
        used = np.flatnonzero(k.TABLE[1:, k.KEY])
        k.TABLE[0, 1] = int(used[-1]) + 2 if used.size else 1
        _active -= 1
        _kernel_of.pop(r, None)
        if _active == 0 and k.installed(mujoco.get_mjcb_passive()):
            mujoco.set_mjcb_passive(None)


def _install(k, kernel: str | None) -> None:
    """Install the native callback (under ``_lock``): the build with a load kernel once a row
    needs it (it serves the rows without one too; a step under way in another thread finishes
    with the build it started with, which serves its own row); check the mjData layout once.
    One load kernel at a time: a row needing another one while rows of the first are
    registered is an error."""
    global _checked, _installed_kernel
    current = mujoco.get_mjcb_passive()
    if k.installed(current):
        if kernel is None or kernel == _installed_kernel:
            return  # the installed build serves this row
        busy = sorted(set(_kernel_of.values()))
        if busy:
            raise RuntimeError(f"external forces: the load kernel {kernel} cannot run beside {', '.join(busy)} "
                               "in one process (one compiled load kernel at a time)")
    elif current is not None:
        raise RuntimeError("another passive-force callback is installed: tsrsim's external forces need "
                           "mjcb_passive")
    callback = k.passive_callback(kernel)
    _installed_kernel = kernel
    k.TABLE[0, 0] = _xipos_offset()
    k.TABLE[0, 1] = max(int(k.TABLE[0, 1]), 1)
    mujoco.set_mjcb_passive(callback)
    if not _checked:  # one scratch mjData, registered directly: the callback must find it
        m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><freejoint/><geom size='1'/></body>"
                                           "</worldbody></mujoco>")
        d = mujoco.MjData(m)
        free = int(np.flatnonzero(k.TABLE[1:, k.KEY] == 0)[0]) + 1
        k.TABLE[free, 1:] = 0
        k.TABLE[free, [k.NB, k.NV]] = 0  # no bodies, no dofs: the callback only counts the call
        k.TABLE[free, k.KEY] = d.xipos.ctypes.data
        k.TABLE[0, 1] = max(int(k.TABLE[0, 1]), free + 1)
        mujoco.mj_forward(m, d)
        calls = int(k.TABLE[free, k.CALLS])
        k.TABLE[free, :] = 0
        if calls < 1:
            mujoco.set_mjcb_passive(None)
            raise RuntimeError("the native passive callback did not recognise its mjData: the mjData layout "
                               "from mujoco.introspect does not match this MuJoCo library")
        _checked = True


class ExternalForces:
    """External body wrenches during a run, installed as MuJoCo's passive callback.

    At every evaluation of the dynamics (every RK4 stage) it computes, per body,
    ``wrench = loads + orbital(state) (+ a system's compiled load, e.g. an analytic contact)`` (force at the body's CoM, torque;
    world axes; kept in :attr:`wrench`) and adds their generalized forces to
    ``qfrc_passive`` with an O(n) subtree accumulation (``_project_wrenches``): the same
    forces ``xfrc_applied`` would give, without MuJoCo's per-body Jacobian. ``loads``
    (nbody, 6) are external loads held over the physics step (zero unless a contact model or
    a user sets them); ``xfrc_applied`` is kept at zero while installed.

    Use as a context manager around the physics steps: entering registers this ``data``
    with the process's native callback (see the module docstring: any number of
    simulations at once, in any threads); leaving unregisters it. ``native=False`` installs
    a Python callable instead, which applies the same wrenches with ``mj_applyFT`` (an
    independent computation, equal to rounding, tests/test_orbital.py); it serves one
    simulation per process.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, orbital: OrbitalForces | None,
                 native: bool = True, contact=None):
        self.model = model
        self.data = data
        #: a system's load model evaluated at every stage (e.g. an analytic contact), or None: it
        #: offers ``evaluate()`` (Python path), ``contrib`` (nbody, 6), ``kernel`` ("module:attribute"
        #: of its compiled kernel, :func:`tsrsim.core._external_kernels.passive_callback`) and the
        #: kernel's arrays ``_tab`` (int64), ``_ftab`` (float64), ``out`` (float64)
        self.contact = contact
        self.loads = np.zeros((model.nbody, 6))
        #: the wrenches of the last evaluation (force, torque per body)
        self.wrench = np.zeros((model.nbody, 6))
        self._acc = np.zeros((model.nbody, 6))
        self._tree = (np.ascontiguousarray(model.body_parentid, dtype=np.int64),
                      np.ascontiguousarray(model.body_rootid, dtype=np.int64),
                      np.ascontiguousarray(model.dof_bodyid, dtype=np.int64))
        self.orbital = orbital
        self.native = native
        self._row = None
        self._python = False
        if orbital is not None:
            self._consts, self._bodies = orbital._args[0], orbital._args[1]
        else:  # every body disabled: the kernel adds nothing
            self._consts = np.zeros(5)
            self._bodies = np.zeros((model.nbody, 6))

    def __call__(self, model, data) -> None:  # the mjcb_passive signature (Python path)
        w = self.wrench
        w[:] = self.loads
        if self.orbital is not None:
            self.orbital.add_to(w)
        if self.contact is not None:
            self.contact.evaluate()
            w += self.contact.contrib
        for b in range(1, model.nbody):
            if w[b].any():
                mujoco.mj_applyFT(model, data, w[b, :3], w[b, 3:], data.xipos[b], b, data.qfrc_passive)

    @property
    def needed(self) -> bool:
        """Whether the callback has anything to do (orbital forces or non-zero loads)."""
        return self.orbital is not None or self.contact is not None or bool(self.loads.any())

    def _row_arrays(self) -> dict:
        k, d = _kernels(), self.data
        arrays = {k.NB: self.model.nbody, k.NV: self.model.nv, k.XIPOS: d.xipos, k.XIMAT: d.ximat,
                  k.CVEL: d.cvel, k.SUBTREE_COM: d.subtree_com, k.CONSTS: self._consts, k.BODIES: self._bodies,
                  k.LOADS: self.loads, k.WRENCH: self.wrench, k.ACC: self._acc, k.QFRC: d.qfrc_passive,
                  k.CDOF: d.cdof, k.PARENT: self._tree[0], k.ROOT: self._tree[1], k.DOF_BODY: self._tree[2]}
        c = self.contact
        if c is not None:
            arrays.update({k.CONTACT: 1, k.NPLACE: c._tab.shape[0], k.NGEOM: d.geom_xpos.shape[0],
                           k.TAB: c._tab, k.FTAB: c._ftab, k.GEOM_XPOS: d.geom_xpos, k.GEOM_XMAT: d.geom_xmat,
                           k.OUT: c.out, k.NOUT: c.out.shape[1], k.CONTRIB: c.contrib})
        for a in arrays.values():
            if isinstance(a, np.ndarray):
                assert a.flags.c_contiguous and a.dtype in (np.float64, np.int64)
        # The arrays must outlive the row: keep them referenced while registered.
        self._bound = arrays
        return arrays

    def __enter__(self):
        self.data.xfrc_applied[:] = 0.0  # the wrenches go to qfrc_passive; nothing else may add them twice
        if not self.needed:  # nothing to apply: no call in the integrator's stages
            return self
        if self._row is not None or self._python:
            raise RuntimeError("ExternalForces: already entered")
        if self.native:
            kernel = self.contact.kernel if self.contact is not None else None
            self._row = _register(self._row_arrays(), self.data.xipos.ctypes.data, kernel)
        else:
            with _lock:
                if mujoco.get_mjcb_passive() is not None:
                    raise RuntimeError("another passive-force callback is installed (the Python path serves "
                                       "one simulation per process)")
                mujoco.set_mjcb_passive(self)
                self._python = True
        return self

    def __exit__(self, *exc):
        if self._row is not None:
            _unregister(self._row)
            self._row = None
            self._bound = None
        if self._python:
            with _lock:
                mujoco.set_mjcb_passive(None)
            self._python = False
        return False
