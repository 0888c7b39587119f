"""The tethered-space-robot (TSR) MuJoCo model, built from parameters (docs/model/tsr.md-1.3).

Files: ``models/tsr/gripper.xml`` (gripper, three fingers, servos, thrusters) and
``models/tsr/target.xml`` (target and its handle) are attached here, keeping their element
names, to a tether chain built in code. ``models/tsr/scene.xml`` is the default assembly,
written by this module (``python -m tsrsim.systems.tsr.model --write-scene``; a test fails when
it is stale). Geometry, conventions and numbers: ``models/tsr/README.md``.

World frame = the platform orbital frame O xyz (x radial, y along-track, z orbit normal), no
gravity (orbital forces are tsrsim's, docs/model/frames-and-orbit.md). Kinematic tree::

    world
    |- platform                      fixed at O
    |  '- tether_0                   [tether_hinge_0 | tether_ball_0], tether_slide_0
    |     '- tether_1 ... tether_{N-1}
    |        '- gripper              [gripper_hinge | gripper_ball], pivot at A (site attach)
    |           |- a0a1 - a1a2       joints a0, a1   (gamma1, gamma2)
    |           |- b0b1 - b1b2       joints b0, b1   (gamma3, gamma4)
    |           '- c0c1 - c1c2       joints c0, c1   (gamma5, gamma6), the thumb
    '- target                        target_free

Telescoping tether (docs/model/tsr.md): each segment pivots at its base (hinge about z, or ball) and
then slides along its own axis, so segment i is a rod of length ``L0 + s_i`` (``L0 = l0 / N``,
``s_i = qpos[tether_slide_i]``). Equalities ``reel_couple_i`` (i = 1..N-1) hold ``s_i = s_0``,
so the deployed length ``N (L0 + s_0)`` changes along the whole chain. The fixed tendon
``tether_deployed = sum_i s_i`` is the deployed length minus ``l0``; the reel pulls on it.

Coordinates (named joints; qpos is the quantity itself, via joint ``ref``):

=====================  ======  =======================================================  =======
joint                  type    meaning                                                  unit
=====================  ======  =======================================================  =======
tether_hinge_0         hinge   angle of segment 0 from +x, about +z                     rad
tether_hinge_i, i>0    hinge   angle of segment i relative to segment i-1               rad
tether_ball_i          ball    segment orientation relative to the straight build pose  quat
tether_slide_i         slide   extension of segment i beyond ``L0``                     m
gripper_hinge          hinge   gripper yaw relative to the last segment, so that
                               psi = sum of all tether hinges + gripper_hinge           rad
gripper_ball           ball    gripper orientation relative to the last segment         quat
gripper_free           free    only without a tether (``tether=None``)                  m, quat
a0, b0 / a1, b1        hinge   gamma1 = gamma3 / gamma2 = gamma4 (gripper.xml)          rad
c0, c1                 hinge   gamma5, gamma6 (the thumb, held by its servos)           rad
target_free            free    target pose in O xyz                                     m, quat
=====================  ======  =======================================================  =======

Actuators (index in the tethered model; without a tether there is no reel and the others
move up by one; reach them by name):

=====  ==================  =============  ===========================================  =====
index  name                range          acts on                                      unit
=====  ==================  =============  ===========================================  =====
0      reel                [0, T_max]     tether tension T: pulls the deployed length  N
1-6    servo_a0 a1 b0 b1   gripper.xml;   position servos, ctrl = commanded gamma      rad
       servo_c0 c1         a0/b0 >= the
                           closed limit
7      thrust_xb           unlimited      force at the centroid along x_b              N
8      thrust_yb           unlimited      force at the centroid along y_b              N
9      torque_z            unlimited      torque about z_b                             N m
=====  ==================  =============  ===========================================  =====

The reel cannot push: its ctrlrange clamps a negative command to 0 (a chain buckles under
compression, docs/model/tsr.md); its generalised force on the deployed length is exactly ``-T``.
Thrust is in body axes: an allocator rotates orbital-frame forces by ``R(psi)^T``.

Angles: ``psi`` is the gripper yaw from the orbital frame, ``R(psi)`` maps body to orbital axes
(the notation of docs/model/tsr.md); ``psi = 0`` <=> ``x_b, y_b`` along ``x, y`` (the capture attitude when the
target's yaw is 0; docs/model/tsr.md's check holds). docs/model/parameters.md's initial ``psi = 90 deg`` is used as
written: at t = 0 the forward axis points along -x, 90 deg from the capture attitude, and the
handle enters the capture area from the +x_b side while the gripper turns (README, "psi").
"""
from __future__ import annotations

import argparse
import math
import sys
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, NamedTuple

import mujoco
import numba
import numpy as np

from tsrsim.systems.tsr.contact import _fma
from tsrsim.paths import models_dir

# --------------------------------------------------------------------------- gripper geometry
# Fixed by models/tsr/gripper.xml (tests check the two agree); documented in models/tsr/README.md.
H_B = (0.0, 0.45)  # capture-area centre h in body axes, m (docs/model/tsr.md)
FRONT_PLANE_Y_B = 0.38  # palm face, m
FINGER_Z0 = 0.08  # fingers a / b at z_b = +/- FINGER_Z0, thumb c at 0, m
LINK_LENGTHS = (0.25, 0.20)  # first / second link, m (the chapter, section 9.3)
LINK_RADIUS = 0.02  # r_g, m
A0_B = (-0.12, 0.42)  # base of fingers a and b (joints a0, b0) in x_b y_b, m
C0_B = (-0.20, 0.38)  # base of the thumb (joint c0), m
GAMMA_OPEN = math.radians(120.0)  # gamma1 = gamma3 at the start of the capture (the chapter, section 9.3)
GAMMA_2 = math.radians(120.0)  # gamma2 = gamma4, constant (the chapter, section 9.3)
GAMMA_CLOSED = math.radians(52.0)  # closed limit of gamma1 = gamma3 (README: caging geometry)
GAMMA_THUMB = (math.radians(65.0), math.radians(60.0))  # gamma5, gamma6, held
GAMMA_RATE = math.radians(-2.0)  # closing rate of gamma1 = gamma3, rad/s (the chapter, section 9.3)

SERVO_NAMES = ("servo_a0", "servo_a1", "servo_b0", "servo_b1", "servo_c0", "servo_c1")
FINGER_JOINTS = ("a0", "a1", "b0", "b1", "c0", "c1")
FINGER_BODIES = ("a0a1", "a1a2", "b0b1", "b1b2", "c0c1", "c1c2")
CONTACT_GEOMS = tuple(f"{b}_geom" for b in FINGER_BODIES) + ("front_plane",)
THRUST_NAMES = ("thrust_xb", "thrust_yb", "torque_z")
REEL_NAME = "reel"
TETHER_TENDON = "tether_deployed"

_INTEGRATORS = {
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
}
# "Unlimited" reel tension as a finite number: MJCF saving of compiled values writes an
# infinite ctrlrange bound as 0 (and the file then fails to load).
UNLIMITED_TENSION_N = 1e9
# Collision bits: gripper contact places (1/2) collide with the handle (2/1) only.
_CONTACT_BITS = {"contact": (1, 2), "handle": (2, 1)}


def _check(cond: bool, name: str, expected: str, found) -> None:
    if not cond:
        raise ValueError(f"{name}: expected {expected}, got {found!r}")


@dataclass(frozen=True)
class TetherParams:
    """Tether chain (docs/model/tsr.md). The build length is the initial deployed length."""

    n_segments: int = 20  # N; N = 1 is the chapter's rigid rod (validation case)
    joint: Literal["hinge", "ball"] = "hinge"  # planar (about z) or 3-D segment joints
    rho_kg_m: float = 0.01  # linear density; segment mass rho * length_m / N, fixed at build
    radius_m: float = 0.003  # capsule radius (visual only: the tether never collides)
    length_m: float = 198.25  # deployed length at build = initial l (the chapter, section 9.3), m
    initial_alpha_rad: float = math.pi / 2  # in-plane angle of the straight build pose (the chapter, section 9.3)
    initial_ldot_m_s: float = 0.0  # the chapter, section 9.3
    initial_alphadot_rad_s: float = 0.0  # the chapter, section 9.3
    tension_max_N: float = math.inf  # reel ctrlrange upper limit; inf (docs/model/tsr.md) -> UNLIMITED_TENSION_N
    reel_damping_N_s_m: float = 0.0  # viscous reel friction on the deployed length
    # Bending damping of the tether at the joints between segments (not at the platform, so
    # alpha stays free, nor at the gripper): damps the chain's whip modes. N m s/rad.
    bending_damping_N_m_s: float = 1.0
    # Coupling equalities s_i = s_0: (timeconst s, dampratio). MuJoCo clamps the time constant
    # to >= 2 timesteps; 0 here means "2 timesteps" (the stiffest stable value).
    couple_solref: tuple[float, float] = (0.0, 1.0)
    # Impedance of the coupling: d = 0.9999 lets 1e-4 of an acceleration mismatch through,
    # so the slides agree to ~1e-7 m (MuJoCo's default 0.9 - 0.95 gave ~1e-4 m, README).
    couple_solimp: tuple[float, float, float, float, float] = (0.9999, 0.9999, 0.001, 0.5, 2.0)
    torsion_inertia_ratio: float = 0.1  # ball joints: axial inertia floor / transverse inertia

    def __post_init__(self) -> None:
        _check(isinstance(self.n_segments, int) and self.n_segments >= 1,
               "TetherParams.n_segments", "an integer >= 1", self.n_segments)
        _check(self.joint in ("hinge", "ball"), "TetherParams.joint", "'hinge' or 'ball'", self.joint)
        for name in ("rho_kg_m", "radius_m", "length_m"):
            v = getattr(self, name)
            _check(math.isfinite(v) and v > 0, f"TetherParams.{name}", "a finite number > 0", v)
        _check(self.tension_max_N > 0, "TetherParams.tension_max_N", "> 0 (inf = unlimited)", self.tension_max_N)
        _check(self.reel_damping_N_s_m >= 0, "TetherParams.reel_damping_N_s_m", ">= 0", self.reel_damping_N_s_m)
        _check(self.bending_damping_N_m_s >= 0, "TetherParams.bending_damping_N_m_s", ">= 0", self.bending_damping_N_m_s)
        _check(len(self.couple_solref) == 2 and self.couple_solref[0] >= 0 and self.couple_solref[1] > 0,
               "TetherParams.couple_solref", "(timeconst >= 0, dampratio > 0)", self.couple_solref)
        _check(len(self.couple_solimp) == 5 and 0 < self.couple_solimp[0] < 1 and 0 < self.couple_solimp[1] < 1,
               "TetherParams.couple_solimp", "(dmin, dmax in (0, 1), width, midpoint, power)", self.couple_solimp)
        _check(0 < self.torsion_inertia_ratio <= 1,
               "TetherParams.torsion_inertia_ratio", "in (0, 1]", self.torsion_inertia_ratio)

    @property
    def segment_length_m(self) -> float:
        return self.length_m / self.n_segments

    @property
    def segment_mass_kg(self) -> float:
        return self.rho_kg_m * self.segment_length_m


@dataclass(frozen=True)
class GripperParams:
    """Gripper plant (docs/model/parameters.md, actual values) and its finger servos."""

    mass_kg: float = 20.0  # total: body + 6 finger links
    I_z: float = 0.30  # composite, about the centroid, fingers at the modelled pose, kg m^2
    I_xy: float | None = None  # I_x = I_y; None = I_z (no in-plane gravity-gradient torque)
    d_b: tuple[float, float] = (0.0, 0.25)  # from A to the centroid, body axes, m
    finger_link_mass_kg: float = 0.01  # each of the 6 links (light: the chapter's gripper is rigid)
    finger_kp: float = 500.0  # servo stiffness, N m/rad
    finger_dampratio: float = 1.0  # servo damping as a ratio of critical
    finger_armature: float = 0.05  # reflected rotor inertia of each finger joint, kg m^2
    gamma_closed_rad: float = GAMMA_CLOSED  # lower limit of servo_a0 / servo_b0
    initial_gamma_rad: tuple[float, float] = (GAMMA_OPEN, GAMMA_2)  # (gamma1 = gamma3, gamma2 = gamma4)
    thumb_gamma_rad: tuple[float, float] = GAMMA_THUMB  # (gamma5, gamma6), held
    initial_psi_rad: float = math.pi / 2  # docs/model/parameters.md, as written (README, "psi")
    initial_psidot_rad_s: float = math.radians(5.0)  # docs/model/parameters.md

    def __post_init__(self) -> None:
        for name in ("mass_kg", "I_z", "finger_link_mass_kg", "finger_kp", "finger_dampratio", "finger_armature"):
            v = getattr(self, name)
            _check(math.isfinite(v) and v > 0, f"GripperParams.{name}", "a finite number > 0", v)
        _check(self.I_xy is None or self.I_xy > 0, "GripperParams.I_xy", "None or > 0", self.I_xy)
        _check(self.mass_kg > 6 * self.finger_link_mass_kg, "GripperParams.mass_kg", "> the 6 finger links", self.mass_kg)
        _check(len(self.d_b) == 2, "GripperParams.d_b", "(d_x, d_y)", self.d_b)

    @property
    def inertia_diag(self) -> tuple[float, float, float]:
        ixy = self.I_z if self.I_xy is None else self.I_xy
        return (ixy, ixy, self.I_z)


@dataclass(frozen=True)
class TargetParams:
    """Target (docs/model/tsr.md-1.2; the chapter, section 9.3)."""

    mass_kg: float = 500.0
    inertia: tuple[float, float, float] = (40.0, 40.0, 40.0)  # principal, body axes, kg m^2
    position: tuple[float, float, float] = (0.0, 200.0, 0.0)  # centroid in O xyz, m
    velocity: tuple[float, float, float] = (0.0, 0.01, 0.0)  # m/s
    yaw_rad: float = 0.0  # psi_t at t = 0
    spin_rad_s: float = math.radians(1.15)  # about the target z axis

    def __post_init__(self) -> None:
        _check(self.mass_kg > 0, "TargetParams.mass_kg", "> 0", self.mass_kg)
        _check(len(self.inertia) == 3 and min(self.inertia) > 0, "TargetParams.inertia", "three values > 0", self.inertia)
        a, b, c = sorted(self.inertia)
        _check(a + b >= c, "TargetParams.inertia", "the triangle inequality", self.inertia)
        _check(len(self.position) == 3, "TargetParams.position", "(x, y, z)", self.position)
        _check(len(self.velocity) == 3, "TargetParams.velocity", "(vx, vy, vz)", self.velocity)


class TetherCoordinates(NamedTuple):
    """docs/model/tsr.md coordinates of the TSR and their rates (planar parts, z ignored)."""

    l: float  # |O A|, m
    alpha: float  # atan2(A_y, A_x), rad
    psi: float  # gripper yaw from the orbital frame, in (-pi, pi], rad
    ldot: float  # m/s
    alphadot: float  # rad/s
    psidot: float  # rad/s


# ------------------------------------------------------------------------------ helpers
def _quat_z(angle: float) -> list[float]:
    return [math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)]


def _tsr_dir() -> Path:
    return models_dir() / "tsr"


def _elements(spec: mujoco.MjSpec):
    for kind in ("bodies", "joints", "geoms", "sites", "actuators", "sensors", "tendons",
                 "equalities", "excludes", "cameras", "lights", "frames", "materials",
                 "meshes", "textures", "pairs", "keys", "numerics", "texts", "tuples"):
        yield from getattr(spec, kind)


def _attach(parent: mujoco.MjSpec, frame, child: mujoco.MjSpec, body: str, prefix: str):
    """Attach ``child``'s ``body`` to ``frame``, keeping the child's element names.

    MuJoCo requires a name prefix (an empty one warns that the model may not save correctly).
    The prefix is removed again from every element name and name reference, so the model
    keeps the names of gripper.xml / target.xml; the default classes keep it
    (``gripper/contact``): MJCF saving refers to classes by the names given at attach time."""
    frame.attach_body(child.body(body), prefix, "")

    def strip(name: str) -> str:
        return name[len(prefix):] if name.startswith(prefix) else name

    for e in _elements(parent):
        e.name = strip(e.name)
    for a in parent.actuators:
        a.target, a.refsite, a.slidersite = strip(a.target), strip(a.refsite), strip(a.slidersite)
    for q in parent.equalities:
        q.name1, q.name2 = strip(q.name1), strip(q.name2)
    for s in parent.sensors:
        s.objname, s.refname = strip(s.objname), strip(s.refname)


def _set_contact(spec: mujoco.MjSpec, on: bool) -> None:
    """contype/conaffinity of the gripper's contact places and the handle (docs/model/contact.md)."""
    for g in spec.geoms:
        bits = _CONTACT_BITS.get(g.classname.name)
        if bits is not None:
            g.contype, g.conaffinity = bits if on else (0, 0)


def _load_gripper(gripper: GripperParams) -> mujoco.MjSpec:
    """gripper.xml with the finger masses, servo gains and limits of ``gripper`` applied."""
    spec = mujoco.MjSpec.from_file(str(_tsr_dir() / "gripper.xml"))
    for name in FINGER_BODIES:
        b = spec.body(name)
        length = LINK_LENGTHS[0] if name[1] == "0" else LINK_LENGTHS[1]
        m, r = gripper.finger_link_mass_kg, LINK_RADIUS
        b.mass = m
        b.ipos = [length / 2, 0.0, 0.0]
        # solid cylinder of the link's length and radius
        b.inertia = [m * r * r / 2, m * (3 * r * r + length * length) / 12, m * (3 * r * r + length * length) / 12]
    for j in FINGER_JOINTS:
        spec.joint(j).armature = gripper.finger_armature
    for name in SERVO_NAMES:
        a = spec.actuator(name)
        lo, hi = a.ctrlrange
        if name in ("servo_a0", "servo_b0"):
            lo = gripper.gamma_closed_rad
        a.set_to_position(kp=gripper.finger_kp)
        a.ctrlrange = [lo, hi]
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    # The servo's damping is a joint damping, not the actuator's kv: it then acts on the same
    # joint velocity, but MuJoCo's Euler integrates it implicitly (stable at larger steps).
    # Critical damping on the joint's own inertia (armature + the links it carries).
    model = spec.compile()
    for j in FINGER_JOINTS:
        m_jj = float(model.dof_M0[model.jnt_dofadr[model.joint(j).id]])
        spec.joint(j).damping = [2 * gripper.finger_dampratio * math.sqrt(gripper.finger_kp * m_jj), 0.0, 0.0]
    spec.site("attach").pos = [-gripper.d_b[0], -gripper.d_b[1], 0.0]
    return spec


def gripper_body_inertial(gripper: GripperParams = GripperParams()) -> tuple[float, np.ndarray, np.ndarray]:
    """The gripper body's own (mass, CoM, full inertia about that CoM) in body axes.

    Chosen so that body + 6 links has the total mass ``gripper.mass_kg``, its CoM at O_b and the
    inertia ``diag(gripper.inertia_diag)`` about O_b, with the fingers at the modelled pose of
    gripper.xml. fullinertia order: (Ixx, Iyy, Izz, Ixy, Ixz, Iyz), kg m^2."""
    spec = _load_gripper(gripper)
    spec.body("gripper").mass = 1.0  # placeholder, the links are what is measured here
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    E = np.eye(3)
    first = np.zeros(3)
    inertia = np.zeros((3, 3))
    m_links = 0.0
    for name in FINGER_BODIES:
        b = model.body(name).id
        m_i = float(model.body_mass[b])
        p = data.xipos[b]
        R = data.ximat[b].reshape(3, 3)
        inertia += R @ np.diag(model.body_inertia[b]) @ R.T + m_i * (p @ p * E - np.outer(p, p))
        first += m_i * p
        m_links += m_i
    m_body = gripper.mass_kg - m_links
    c = -first / m_body
    I_body = np.diag(gripper.inertia_diag) - inertia - m_body * (c @ c * E - np.outer(c, c))
    eig = np.linalg.eigvalsh(I_body)
    if eig.min() <= 0 or 2 * eig.max() > eig.sum() * (1 + 1e-9):
        raise ValueError(
            f"GripperParams: the finger links ({m_links} kg) leave no physical body inertia for "
            f"the composite {gripper.inertia_diag} kg m^2 (principal moments {eig})")
    full = np.array([I_body[0, 0], I_body[1, 1], I_body[2, 2], I_body[0, 1], I_body[0, 2], I_body[1, 2]])
    return m_body, c, full


def _apply_gripper_inertial(spec: mujoco.MjSpec, gripper: GripperParams) -> None:
    m_body, c, full = gripper_body_inertial(gripper)
    b = spec.body("gripper")
    b.mass = m_body
    b.ipos = c.tolist()
    b.fullinertia = full.tolist()
    b.explicitinertial = True


def _load_target(target: TargetParams) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(_tsr_dir() / "target.xml"))
    b = spec.body("target")
    b.mass = target.mass_kg
    b.inertia = list(target.inertia)
    b.pos = list(target.position)
    b.quat = _quat_z(target.yaw_rad)
    return spec


# ------------------------------------------------------------------------------ builder
def build_tsr_spec(
    tether: TetherParams | None = TetherParams(),
    gripper: GripperParams = GripperParams(),
    target: TargetParams = TargetParams(),
    *,
    mujoco_contact: bool = True,
    timestep: float = 5e-3,
    integrator: str = "RK4",
) -> mujoco.MjSpec:
    """The TSR model spec: platform, tether chain, gripper, target.

    ``tether=None`` gives a free-flying gripper (joint ``gripper_free``) placed in the capture
    pose (capture centre on the handle axis, psi = the target's yaw). ``mujoco_contact``: the
    7 gripper contact places collide with the handle in MuJoCo (True) or nothing collides
    (False: the analytic contact model applies its own forces, docs/model/contact.md)."""
    _check(timestep > 0, "timestep", "> 0", timestep)
    _check(integrator in _INTEGRATORS, "integrator", f"one of {sorted(_INTEGRATORS)}", integrator)
    spec = mujoco.MjSpec()
    spec.modelname = "tsr"
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    spec.option.timestep = timestep
    spec.option.integrator = _INTEGRATORS[integrator]
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    spec.worldbody.add_light(name="sun", pos=[0, 0, 50], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)

    gspec = _load_gripper(gripper)
    _apply_gripper_inertial(gspec, gripper)
    tspec = _load_target(target)
    _set_contact(gspec, mujoco_contact)
    _set_contact(tspec, mujoco_contact)

    platform = spec.worldbody.add_body(name="platform")
    platform.add_geom(name="platform_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.5, 0.5, 0.5],
                      contype=0, conaffinity=0, density=0, group=1, rgba=[0.7, 0.7, 0.6, 1])
    platform.add_site(name="platform_origin", size=[0.02, 0, 0], group=4)

    gbody = gspec.body("gripper")
    ax, ay = -gripper.d_b[0], -gripper.d_b[1]  # A in body axes
    if tether is None:
        # Capture pose: the capture centre (h from the centroid) on the handle axis, psi = psi_t.
        psi = target.yaw_rad
        hx, hy = tspec.site("handle_center").pos[:2]
        handle = np.array(target.position[:2]) + _rot(psi) @ np.array([hx, hy])
        centroid = handle - _rot(psi) @ np.array(H_B)
        gbody.pos = [centroid[0], centroid[1], 0.0]
        gbody.quat = _quat_z(psi)
        gbody.add_joint(gspec.default, name="gripper_free", type=mujoco.mjtJoint.mjJNT_FREE)
        _attach(spec, spec.worldbody.add_frame(name="gripper_mount"), gspec, "gripper", "gripper/")
    else:
        end = _build_tether(spec, platform, tether)
        gbody.pos = [-ax, -ay, 0.0]  # A at the tether end
        gbody.quat = [1.0, 0.0, 0.0, 0.0]
        # The main class, not the body's childclass "gripper" (finger-joint damping and armature).
        if tether.joint == "hinge":
            gbody.add_joint(gspec.default, name="gripper_hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                            pos=[ax, ay, 0.0], ref=-tether.initial_alpha_rad)
        else:
            gbody.add_joint(gspec.default, name="gripper_ball", type=mujoco.mjtJoint.mjJNT_BALL, pos=[ax, ay, 0.0])
        # The frame turns the gripper to psi = 0 (y_b along +y) in the build pose.
        frame = end.add_frame(name="tether_end", pos=[tether.segment_length_m, 0, 0],
                              quat=_quat_z(-tether.initial_alpha_rad))
        _attach(spec, frame, gspec, "gripper", "gripper/")
    _add_cameras(gbody, _quat_z(target.yaw_rad) if tether is None else [1.0, 0.0, 0.0, 0.0])
    _attach(spec, spec.worldbody.add_frame(name="target_mount"), tspec, "target", "target/")
    return spec


#: Video cameras (``tsrsim render``): name -> (offset from the gripper centroid in the orbital
#: frame, m; point looked at, same frame). Both follow the gripper's position (mode ``track``)
#: with a fixed orientation in the orbital frame, so a spinning gripper does not spin the view.
CAMERAS = {
    # close-up: from above the orbit plane, the gripper and the handle (~2 m ahead along +y)
    "capture_closeup": ((0.0, 1.0, 6.0), (0.0, 1.0, 0.0)),
    # wide: from beyond the target and above, looking back along the tether toward the platform (-y)
    "capture_wide": ((7.0, 4.0, 3.0), (0.0, -1.5, 0.0)),
}


def _add_cameras(gbody, body_quat0) -> None:
    """The :data:`CAMERAS` on the gripper body; ``body_quat0``: the gripper's orientation in the
    orbital frame at qpos0 (the build pose), which ``track`` keeps."""
    for name, (offset, look) in CAMERAS.items():
        forward = np.subtract(look, offset) / np.linalg.norm(np.subtract(look, offset))
        z_cam = -forward  # a camera looks along its -z
        x_cam = np.cross([0.0, 0.0, 1.0], z_cam)
        if np.linalg.norm(x_cam) < 1e-9:  # straight down: image up = +y
            x_cam = np.array([1.0, 0.0, 0.0])
        x_cam /= np.linalg.norm(x_cam)
        y_cam = np.cross(z_cam, x_cam)
        world = np.zeros(4)
        mujoco.mju_mat2Quat(world, np.column_stack([x_cam, y_cam, z_cam]).ravel())
        inv, local, pos = np.zeros(4), np.zeros(4), np.zeros(3)
        mujoco.mju_negQuat(inv, np.asarray(body_quat0, dtype=float))
        mujoco.mju_mulQuat(local, inv, world)
        mujoco.mju_rotVecQuat(pos, np.asarray(offset, dtype=float), inv)
        gbody.add_camera(name=name, mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACK, pos=pos.tolist(),
                         quat=local.tolist(), fovy=45.0)


def _rot(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def _build_tether(spec: mujoco.MjSpec, platform, tether: TetherParams):
    """The telescoping chain; returns the last segment body."""
    n, L0, m = tether.n_segments, tether.segment_length_m, tether.segment_mass_kg
    r = tether.radius_m
    i_perp = m * (3 * r * r + L0 * L0) / 12
    i_axial = m * r * r / 2
    if tether.joint == "ball":
        # A ball joint also turns the segment about its own axis, where a thin rod has almost no
        # inertia; a floor keeps that (physically meaningless) twist well conditioned.
        i_axial = max(i_axial, tether.torsion_inertia_ratio * i_perp)
    timeconst, dampratio = tether.couple_solref
    if timeconst == 0:
        timeconst = 2 * spec.option.timestep
    parent = platform
    slides = []
    for i in range(n):
        body = parent.add_body(
            name=f"tether_{i}",
            pos=[0.0, 0.0, 0.0] if i == 0 else [L0, 0.0, 0.0],
            quat=_quat_z(tether.initial_alpha_rad) if i == 0 else [1.0, 0.0, 0.0, 0.0],
        )
        if tether.joint == "hinge":
            turn = body.add_joint(name=f"tether_hinge_{i}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                                  ref=tether.initial_alpha_rad if i == 0 else 0.0)
        else:
            turn = body.add_joint(name=f"tether_ball_{i}", type=mujoco.mjtJoint.mjJNT_BALL)
        if i > 0:
            turn.damping = [tether.bending_damping_N_m_s, 0.0, 0.0]
        slide = body.add_joint(name=f"tether_slide_{i}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
        slides.append(slide.name)
        body.mass = m
        body.ipos = [L0 / 2, 0.0, 0.0]
        body.inertia = [i_axial, i_perp, i_perp]
        body.explicitinertial = True
        # Capsules do not stretch: the visual length stays L0 while the slide opens a gap.
        body.add_geom(name=f"tether_{i}_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      fromto=[0, 0, 0, L0, 0, 0], size=[r, 0, 0], contype=0, conaffinity=0,
                      group=1, rgba=[0.9, 0.9, 0.9, 1])
        parent = body
    tendon = spec.add_tendon(name=TETHER_TENDON)
    for s in slides:
        tendon.wrap_joint(s, 1.0)
    tendon.damping = [tether.reel_damping_N_s_m, 0.0, 0.0]
    for i in range(1, n):
        spec.add_equality(
            name=f"reel_couple_{i}", type=mujoco.mjtEq.mjEQ_JOINT, objtype=mujoco.mjtObj.mjOBJ_JOINT,
            name1=slides[i], name2=slides[0], data=[0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0],  # polycoef 0 1 0 0 0
            solref=[timeconst, dampratio], solimp=list(tether.couple_solimp),
        )
    reel = spec.add_actuator(name=REEL_NAME, target=TETHER_TENDON,
                             trntype=mujoco.mjtTrn.mjTRN_TENDON)
    reel.set_to_motor()
    reel.gear = [-1.0, 0, 0, 0, 0, 0]  # ctrl = tension T >= 0 shortens the tether
    reel.ctrlrange = [0.0, min(tether.tension_max_N, UNLIMITED_TENSION_N)]
    reel.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    return parent


#: RK4's stability limit on the negative real axis is h |lambda| <= 2.785; the substep rule
#: keeps the fastest damping rate of the model at h |lambda| <= RK4_DAMPING_STEP_LIMIT (a margin
#: of 1.4 for the chain's oscillatory modes, which the damping rate does not bound).
RK4_DAMPING_STEP_LIMIT = 2.0


def damping_rate_max(model: mujoco.MjModel) -> float:
    """The fastest decay rate of the model's joint damping, 1/s: the largest eigenvalue of
    ``M^-1 D`` (M the mass matrix at ``qpos0``, D = diag(dof_damping)).

    The tether's bending damping acts on segments whose inertia falls as N^-3 (mass and length
    both ~1/N), so this rate grows as N^3: MuJoCo's Euler and implicit integrators take joint
    damping implicitly, RK4 explicitly, where h times this rate must stay inside its stability
    region."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    L = np.linalg.cholesky(M)
    Linv = np.linalg.inv(L)
    D = np.diag(model.dof_damping)
    return float(np.linalg.eigvalsh(Linv @ D @ Linv.T).max())


def physics_substeps(model: mujoco.MjModel, timestep: float) -> int:
    """MuJoCo steps per scenario physics step ``timestep`` that keep RK4 stable on the model's
    joint damping: ``ceil(timestep * damping_rate_max / RK4_DAMPING_STEP_LIMIT)`` (>= 1); 1 for
    the other integrators (they take joint damping implicitly)."""
    if int(model.opt.integrator) != int(mujoco.mjtIntegrator.mjINT_RK4):
        return 1
    return max(1, math.ceil(timestep * damping_rate_max(model) / RK4_DAMPING_STEP_LIMIT - 1e-12))


def build_tsr_model(*args, **kwargs) -> mujoco.MjModel:
    """``build_tsr_spec(...).compile()``."""
    return build_tsr_spec(*args, **kwargs).compile()


# -------------------------------------------------------------------------- state access
def _jid(model: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)


def tether_segments(model: mujoco.MjModel) -> int:
    """N of a built model (0 for a free gripper)."""
    n = 0
    while _jid(model, f"tether_slide_{n}") >= 0:
        n += 1
    return n


def slide_positions(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """s_i of every segment, m."""
    n = tether_segments(model)
    return np.array([data.qpos[model.jnt_qposadr[_jid(model, f"tether_slide_{i}")]] for i in range(n)])


def segment_axial_forces(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The force each tether segment carries along its axis, N (> 0: tension), at the last
    ``mj_forward`` / ``mj_step``.

    A slide joint transmits along its axis exactly the generalized forces applied across it:
    the reel's share (the tendon's moment on every slide times the reel's actuator force),
    the tendon's damping, and the coupling equalities ``s_i = s_0`` (MuJoCo's constraint
    forces ``efc_force``: +lambda_i on slide i, -lambda_i on slide 0). Loads on the bodies
    (thrust, contact, orbital forces) reach the slides only through these and are not added.
    The tension is minus that generalized force (it shortens the chain)."""
    n = tether_segments(model)
    if n == 0:
        return np.zeros(0)
    a = model.actuator(REEL_NAME).id
    t = model.tendon(TETHER_TENDON).id
    tau = np.full(n, model.actuator_gear[a, 0] * data.actuator_force[a]
                  - model.tendon_damping[t] * data.ten_velocity[t])
    eq_index = {model.equality(f"reel_couple_{i}").id: i for i in range(1, n)}
    eq_type = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
    for r in range(data.nefc):
        if int(data.efc_type[r]) == eq_type:
            i = eq_index.get(int(data.efc_id[r]))
            if i is not None:
                tau[i] += data.efc_force[r]
                tau[0] -= data.efc_force[r]
    return -tau


def finger_targets(t: float, gripper: GripperParams = GripperParams(), *, rate: float = GAMMA_RATE) -> np.ndarray:
    """Servo commands (order SERVO_NAMES) of the chapter's schedule at time t (s) from the start of
    closing: gamma1 = gamma3 = max(gamma_open + rate t, gamma_closed), gamma2 = gamma4 constant,
    thumb held. rad."""
    g1 = max(gripper.initial_gamma_rad[0] + rate * t, gripper.gamma_closed_rad)
    g2 = gripper.initial_gamma_rad[1]
    g5, g6 = gripper.thumb_gamma_rad
    return np.array([g1, g2, g1, g2, g5, g6])


def initial_state(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    tether: TetherParams | None = TetherParams(),
    gripper: GripperParams = GripperParams(),
    target: TargetParams = TargetParams(),
    *,
    l: float | None = None,
    alpha: float | None = None,
    psi: float | None = None,
    ldot: float | None = None,
    alphadot: float | None = None,
    psidot: float | None = None,
) -> None:
    """Set qpos, qvel (and the finger servo commands) to the docs/model/parameters.md initial state, then mj_forward.

    Tether straight at ``alpha`` with ``|OA| = l`` (defaults from ``tether``), gripper yaw ``psi``
    and rate ``psidot`` (defaults from ``gripper``), fingers at ``gripper.initial_gamma_rad`` /
    ``thumb_gamma_rad`` with the servos commanded there, target placed and spinning. The other
    controls are set to 0. With ``tether=None`` the free gripper is placed from the same
    ``(l, alpha, psi)`` (TetherParams() defaults) and moves rigidly with the given rates."""
    tp = tether if tether is not None else TetherParams()
    l = tp.length_m if l is None else l
    alpha = tp.initial_alpha_rad if alpha is None else alpha
    ldot = tp.initial_ldot_m_s if ldot is None else ldot
    alphadot = tp.initial_alphadot_rad_s if alphadot is None else alphadot
    psi = gripper.initial_psi_rad if psi is None else psi
    psidot = gripper.initial_psidot_rad_s if psidot is None else psidot

    mujoco.mj_resetData(model, data)
    qpos, qvel = data.qpos, data.qvel

    def q(name):
        return model.jnt_qposadr[_jid(model, name)]

    def v(name):
        return model.jnt_dofadr[_jid(model, name)]

    n = tether_segments(model)
    if n:
        if tether is None or tether.n_segments != n:
            raise ValueError(f"initial_state: tether: expected the TetherParams of the model (N = {n}), got {tether!r}")
        s = (l - tp.length_m) / n
        ball = _jid(model, "tether_ball_0") >= 0
        for i in range(n):
            qpos[q(f"tether_slide_{i}")] = s
            qvel[v(f"tether_slide_{i}")] = ldot / n
            if ball:
                a = q(f"tether_ball_{i}")
                qpos[a:a + 4] = _quat_z(alpha - tp.initial_alpha_rad) if i == 0 else [1.0, 0.0, 0.0, 0.0]
                qvel[v(f"tether_ball_{i}"):v(f"tether_ball_{i}") + 3] = [0, 0, alphadot if i == 0 else 0.0]
            else:
                qpos[q(f"tether_hinge_{i}")] = alpha if i == 0 else 0.0
                qvel[v(f"tether_hinge_{i}")] = alphadot if i == 0 else 0.0
        # gripper relative to the last segment (which points along alpha)
        if ball:
            a = q("gripper_ball")
            qpos[a:a + 4] = _quat_z(psi - alpha + tp.initial_alpha_rad)
            qvel[v("gripper_ball"):v("gripper_ball") + 3] = [0, 0, psidot - alphadot]
        else:
            qpos[q("gripper_hinge")] = psi - alpha
            qvel[v("gripper_hinge")] = psidot - alphadot
    else:
        e = np.array([math.cos(alpha), math.sin(alpha)])
        e_perp = np.array([-math.sin(alpha), math.cos(alpha)])
        d = _rot(psi) @ np.array(gripper.d_b)
        r_b = l * e + d
        v_b = ldot * e + l * alphadot * e_perp + psidot * np.array([-d[1], d[0]])
        a, dv = q("gripper_free"), v("gripper_free")
        qpos[a:a + 3] = [r_b[0], r_b[1], 0.0]
        qpos[a + 3:a + 7] = _quat_z(psi)
        qvel[dv:dv + 3] = [v_b[0], v_b[1], 0.0]
        qvel[dv + 3:dv + 6] = [0.0, 0.0, psidot]  # body axes; z_b = z

    g1, g2 = gripper.initial_gamma_rad
    g5, g6 = gripper.thumb_gamma_rad
    for joint, value in zip(FINGER_JOINTS, (g1, g2, g1, g2, g5, g6)):
        qpos[q(joint)] = value
    data.ctrl[:] = 0.0
    for name, value in zip(SERVO_NAMES, (g1, g2, g1, g2, g5, g6)):
        data.ctrl[model.actuator(name).id] = value

    a, dv = q("target_free"), v("target_free")
    qpos[a:a + 3] = target.position
    qpos[a + 3:a + 7] = _quat_z(target.yaw_rad)
    qvel[dv:dv + 3] = target.velocity
    qvel[dv + 3:dv + 6] = [0.0, 0.0, target.spin_rad_s]  # body axes; z_t = z
    mujoco.mj_forward(model, data)


@numba.njit(cache=True)
def _tether_kernel(site_xpos, xmat, cvel, subtree_com, idx, out):  # pragma: no cover - jitted
    """:func:`tether_coordinates`' arithmetic: ``out[0:6] = (l, alpha, psi, ldot, alphadot, psidot)``.

    ``idx[0:4]``: the ``attach`` site, its body, that body's root, the gripper body. The
    velocity of A is ``mj_objectVelocity``'s (world axes), ``v = v_c - (A - c) x omega`` with
    ``c`` the root subtree's CoM; ``A . v`` is NumPy's 3-vector dot (FMA chain).
    """
    s, b, r, g = idx[0], idx[1], idx[2], idx[3]
    ax, ay, az = site_xpos[s, 0], site_xpos[s, 1], site_xpos[s, 2]
    dx, dy, dz = ax - subtree_com[r, 0], ay - subtree_com[r, 1], az - subtree_com[r, 2]
    wx, wy, wz = cvel[b, 0], cvel[b, 1], cvel[b, 2]
    vx = cvel[b, 3] - (dy * wz - dz * wy)
    vy = cvel[b, 4] - (dz * wx - dx * wz)
    vz = cvel[b, 5] - (dx * wy - dy * wx)
    rho2 = ax * ax + ay * ay
    l = math.sqrt(rho2 + az * az)
    out[0] = l
    out[1] = math.atan2(ay, ax)
    out[2] = math.atan2(xmat[g, 3], xmat[g, 0])
    out[3] = _fma(az, vz, _fma(ay, vy, _fma(ax, vx, 0.0))) / l
    out[4] = (ax * vy - ay * vx) / rho2
    out[5] = cvel[g, 2]


@numba.njit(cache=True)
def _measure_kernel(site_xpos, xmat, cvel, cacc, subtree_com, idx, out):  # pragma: no cover - jitted
    """The kinematic part of ``TSRSystem.measure`` in one call (``cacc`` after ``mj_rnePostConstraint``).

    ``idx``: as :func:`_tether_kernel`, then the handle site, its body, that body's root and
    the target body. ``out``: ``[0:6]`` the tether coordinates, ``[6:8]`` the handle site's
    (x, y), ``[8:10]`` its velocity and ``[10:12]`` its acceleration (``mj_objectVelocity`` /
    ``mj_objectAcceleration``, world axes: ``a = a_c - (p - c) x alpha + omega x v``), ``[12]``
    the target yaw ``atan2(R[1, 0], R[0, 0])``, ``[13]`` its rate, ``[14]`` its acceleration.
    """
    _tether_kernel(site_xpos, xmat, cvel, subtree_com, idx, out)
    h, b, r, t = idx[4], idx[5], idx[6], idx[7]
    px, py, pz = site_xpos[h, 0], site_xpos[h, 1], site_xpos[h, 2]
    dx, dy, dz = px - subtree_com[r, 0], py - subtree_com[r, 1], pz - subtree_com[r, 2]
    wx, wy, wz = cvel[b, 0], cvel[b, 1], cvel[b, 2]
    vx = cvel[b, 3] - (dy * wz - dz * wy)
    vy = cvel[b, 4] - (dz * wx - dx * wz)
    vz = cvel[b, 5] - (dx * wy - dy * wx)
    ex, ey, ez = cacc[b, 0], cacc[b, 1], cacc[b, 2]
    out[6], out[7] = px, py
    out[8], out[9] = vx, vy
    out[10] = (cacc[b, 3] - (dy * ez - dz * ey)) + (wy * vz - wz * vy)
    out[11] = (cacc[b, 4] - (dz * ex - dx * ez)) + (wz * vx - wx * vz)
    out[12] = math.atan2(xmat[t, 3], xmat[t, 0])
    out[13] = cvel[t, 2]
    out[14] = cacc[t, 2]


_TETHER_INDEX = weakref.WeakKeyDictionary()  # model -> idx of _tether_kernel


def _tether_index(model: mujoco.MjModel) -> np.ndarray:
    """(attach site, its body, that body's root, gripper body) of a model."""
    site = model.site("attach").id
    body = int(model.site_bodyid[site])
    return np.array([site, body, int(model.body_rootid[body]), model.body("gripper").id], dtype=np.int64)


def tether_coordinates(model: mujoco.MjModel, data: mujoco.MjData) -> TetherCoordinates:
    """(l, alpha, psi, ldot, alphadot, psidot) from the current kinematics (after mj_forward).

    l, alpha from the ``attach`` site (point A); psi from the gripper's orientation,
    ``atan2(R[1, 0], R[0, 0])`` with R its body-to-world matrix (psi = 0 <=> y_b along +y)."""
    idx = _TETHER_INDEX.get(model)
    if idx is None:
        idx = _TETHER_INDEX[model] = _tether_index(model)
    out = np.empty(6)
    _tether_kernel(data.site_xpos, data.xmat, data.cvel, data.subtree_com, idx, out)
    return TetherCoordinates._make(out.tolist())


# ------------------------------------------------------------------------------ scene.xml
SCENE_HEADER = """
  Tethered space robot, default assembly: GENERATED by
      python -m tsrsim.systems.tsr.model --write-scene
  from gripper.xml, target.xml and tsrsim/systems/tsr/model.py with TetherParams(),
  GripperParams(), TargetParams() and MuJoCo contact on. Do not edit: change those and
  regenerate (tests/test_tsr_model.py fails when this file is stale). README.md documents it.
  Keyframe "initial" = the docs/model/parameters.md initial state (tsr_model.initial_state).
"""


def scene_xml() -> str:
    """The text of models/tsr/scene.xml: the default model with a keyframe ``initial``."""
    spec = build_tsr_spec()
    model = spec.compile()
    data = mujoco.MjData(model)
    initial_state(model, data)
    spec.add_key(name="initial", qpos=data.qpos.tolist(), qvel=data.qvel.tolist(), ctrl=data.ctrl.tolist())
    spec.comment = SCENE_HEADER
    spec.compiler.savecompiled = False  # numbers exactly as built, not rounded compiled values
    return spec.to_xml()


def _main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tsrsim.systems.tsr.model", description=__doc__.splitlines()[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--write-scene", action="store_true", help="rewrite models/tsr/scene.xml")
    g.add_argument("--check-scene", action="store_true", help="exit 1 if models/tsr/scene.xml is stale")
    args = p.parse_args(argv)
    path = _tsr_dir() / "scene.xml"
    text = scene_xml()
    if args.write_scene:
        path.write_text(text)
        print(f"wrote {path}")
        return 0
    if not path.exists() or path.read_text() != text:
        print(f"{path} is stale: run python -m tsrsim.systems.tsr.model --write-scene", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
