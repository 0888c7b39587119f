"""The planar dual-arm free-floating robot holding a grasped target (docs/model/dual-arm.md).

Model: ``models/dual_arm/scene.xml`` (robot in ``dual_arm.xml``). The scenario's target
mass, inertia and grasp offset are applied to the model spec before compiling.

Coordinates (all named in the MJCF):

=====  ============  ==========================================  ======
index  name          meaning                                      unit
=====  ============  ==========================================  ======
0      base_x        base centroid x in the orbital frame          m
1      base_y        base centroid y                               m
2      base_theta    base attitude about z                         rad
3-5    a1, a2, a3    arm a joint angles (relative)                 rad
6-8    b1, b2, b3    arm b joint angles (relative)                 rad
=====  ============  ==========================================  ======

Actuators: ``base_torque`` (N m, external, about z) and ``tau_a1..tau_b3`` (N m).
Controlled coordinates q = (base_theta, a1, a2, a3, b1, b2, b3).
"""
from __future__ import annotations

import dataclasses
import math

import mujoco
import numba
import numpy as np

from controllers.base import JointMeasurement
from tsrsim.core.system import SystemBase
from tsrsim.paths import models_dir
from tsrsim.scenario import Scenario
from tsrsim.systems.dual_arm.config import DualArmTarget

COORD_NAMES = ("base_theta", "a1", "a2", "a3", "b1", "b2", "b3")
ALL_JOINTS = ("base_x", "base_y") + COORD_NAMES
ACTUATOR_NAMES = ("base_torque", "tau_a1", "tau_a2", "tau_a3", "tau_b1", "tau_b2", "tau_b3")
LINK3_TIP_M = 0.4  # joint 3 to arm a's tip along link 3 (a + b = 0.2 + 0.2 m)

_INTEGRATORS = {
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
}


def _as_slice(idx: np.ndarray):
    """A slice equal to the index array ``idx`` when it is contiguous and increasing, else ``idx``."""
    idx = np.asarray(idx)
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


def _measurement(t, q, qd, qdd) -> JointMeasurement:
    """A JointMeasurement without the frozen dataclass's per-field object.__setattr__ (the
    same object: its fields in __dict__; ~0.5 us less per control step)."""
    m = object.__new__(JointMeasurement)
    m.__dict__.update(t=t, q=q, qd=qd, qdd=qdd, names=COORD_NAMES)
    return m


@numba.njit(cache=True)
def _log_kernel(row, t, u, qpos, qvel, linvel, angmom, cvel, com, Mq, idx, params):
    """One log row: /dual_arm/state (t, q, qd of the named joints), /dual_arm/command (t, u),
    /dual_arm/momentum (DualArmSystem.diagnostics: P (3), L (3), L_z, kinetic energy, target
    rate, base attitude error, com (3); then t). ``idx``: qpos addresses, dof addresses, base,
    target, theta's qpos address; ``params``: total mass, theta0. Needs subtreeVel and
    ``Mq = M qvel`` at this state."""
    n = (idx.size - 3) // 2
    base, target, theta_adr = idx[2 * n], idx[2 * n + 1], idx[2 * n + 2]
    row[0] = t
    for i in range(n):
        row[1 + i] = qpos[idx[i]]
        row[1 + n + i] = qvel[idx[n + i]]
    c = 1 + 2 * n
    row[c] = t
    for i in range(u.size):
        row[c + 1 + i] = u[i]
    r = c + 1 + u.size
    for j in range(3):
        row[r + j] = params[0] * linvel[base, j]
        row[r + 3 + j] = angmom[base, j]
        row[r + 10 + j] = com[base, j]
    row[r + 6] = angmom[base, 2]
    ke = 0.0  # qvel . M qvel in index order (not BLAS: one summation order for every log)
    for i in range(qvel.size):
        ke += qvel[i] * Mq[i]
    row[r + 7] = 0.5 * ke
    row[r + 8] = cvel[target, 2]
    row[r + 9] = qpos[theta_adr] - params[1]
    row[r + 13] = t


def build_spec(scenario: Scenario) -> mujoco.MjSpec:
    """The dual-arm model spec with the scenario's target and physics options applied."""
    spec = mujoco.MjSpec.from_file(str(models_dir() / "dual_arm" / "scene.xml"))
    tgt = scenario.dual_arm.target
    body = spec.body("target")
    body.mass = tgt.mass_kg
    # Planar: only I_zz acts; I_xx = I_yy = I_zz keeps the inertia physically valid.
    body.inertia = [tgt.inertia_kg_m2] * 3
    body.pos = [LINK3_TIP_M + tgt.b_t_m, 0.0, 0.0]
    spec.option.timestep = scenario.physics.timestep_s
    spec.option.integrator = _INTEGRATORS[scenario.physics.integrator]
    return spec


def compile_model(scenario: Scenario) -> tuple[mujoco.MjModel, str]:
    """Compiled model and its XML (the exact model this run simulates)."""
    spec = build_spec(scenario)
    model = spec.compile()
    return model, spec.to_xml()


class DualArmSystem(SystemBase):
    """The dual-arm robot + target as a simulated system (:class:`tsrsim.core.system.System`)."""

    name = "dual_arm"
    state_topic = "/dual_arm/state"
    state_names = tuple(f"q.{n}" for n in ALL_JOINTS) + tuple(f"qd.{n}" for n in ALL_JOINTS)
    coord_names = COORD_NAMES
    actuator_names = ACTUATOR_NAMES
    actuator_units = ("N m",) * len(ACTUATOR_NAMES)

    def __init__(self, scenario: Scenario, model: mujoco.MjModel | None = None):
        self.scenario = scenario
        if model is None:
            model, self.model_xml = compile_model(scenario)
        else:
            self.model_xml = None
        self.model = model
        self.data = mujoco.MjData(model)
        self._measure_qacc = True  # until needs_forward() says otherwise
        self._measure_views = None  # views into MjData's fixed arrays, made at the first measure
        self._ctrl_view = None
        m = model
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ALL_JOINTS]
        self._qadr = np.array([m.jnt_qposadr[j] for j in jid])
        self._dadr = np.array([m.jnt_dofadr[j] for j in jid])
        self._q_idx = _as_slice(self._qadr[2:])  # slices (views) where contiguous: cheaper
        self._v_idx = _as_slice(self._dadr[2:])
        self._qadr_all = _as_slice(self._qadr)
        self._dadr_all = _as_slice(self._dadr)
        self._act_idx = None
        self._act = _as_slice(np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ACTUATOR_NAMES]))
        self.body_names = tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(m.nbody))
        self.base_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base")
        self.target_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target")
        self.total_mass = float(m.body_subtreemass[self.base_id])
        lim = scenario.dual_arm.torque_limits
        lo = np.full(len(ACTUATOR_NAMES), -np.inf)
        if lim.base_N_m is not None:
            lo[0] = -lim.base_N_m
        if lim.joint_N_m is not None:
            lo[1:] = -lim.joint_N_m
        self.torque_limit = -lo  # +inf where unlimited
        self._limited = bool(np.isfinite(self.torque_limit).any())
        self._Mq = np.zeros(m.nv)
        self._theta_adr = int(self._qadr[2])
        self.theta0 = 0.0

    # ------------------------------------------------------------------ state
    def initial_qpos_qvel(self) -> tuple[np.ndarray, np.ndarray]:
        """qpos, qvel of docs/model/parameters.md / Table 3 (base velocity for zero linear momentum)."""
        ini = self.scenario.dual_arm.initial
        m = self.model
        qpos = m.qpos0.copy()
        qvel = np.zeros(m.nv)
        angles = (ini.base_theta_rad,) + tuple(math.radians(a) for a in ini.arm_a_deg + ini.arm_b_deg)
        rates = (ini.base_rate_rad_s,) + ini.arm_a_rate_rad_s + ini.arm_b_rate_rad_s
        qpos[self._qadr[0]] = qpos[self._qadr[1]] = 0.0
        qpos[self._q_idx] = angles
        qvel[self._v_idx] = rates
        if ini.zero_linear_momentum:
            # P = M_tot * Jc qvel; Jc's base_x/base_y columns are the identity, so the base
            # velocity that zeroes P is -Jc[:, rest] qvel[rest].
            d = mujoco.MjData(m)
            d.qpos[:] = qpos
            mujoco.mj_forward(m, d)
            jac = np.zeros((3, m.nv))
            mujoco.mj_jacSubtreeCom(m, d, jac, self.base_id)
            vxy = -(jac[:2] @ qvel)
            qvel[self._dadr[0]], qvel[self._dadr[1]] = vxy
        return qpos, qvel

    def reset(self) -> None:
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:], d.qvel[:] = self.initial_qpos_qvel()
        self.theta0 = float(d.qpos[self._theta_adr])
        mujoco.mj_forward(self.model, d)
        self._forwarded = False

    def effective_inertia(self, model: mujoco.MjModel | None = None) -> np.ndarray:
        """Inertia of the 7 controlled coordinates with the free, unforced base translation
        eliminated (Schur complement), at the initial configuration; kg m^2."""
        m = self.model if model is None else model
        d = mujoco.MjData(m)
        d.qpos[:], _ = self.initial_qpos_qvel()
        mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        t, c = self._dadr[:2], self._dadr[2:]
        Mtt, Mtc, Mcc = M[np.ix_(t, t)], M[np.ix_(t, c)], M[np.ix_(c, c)]
        return Mcc - Mtc.T @ np.linalg.solve(Mtt, Mtc)

    def controller_extra(self) -> dict:
        """What a controller may know beyond measurements: the effective inertia with the
        NOMINAL target (the controller is not told the actual target of cases A-E) and the
        actuators' torque limits."""
        nominal = dataclasses.replace(self.scenario, config=dataclasses.replace(
            self.scenario.dual_arm, target=DualArmTarget()))
        model = build_spec(nominal).compile()
        # the actuator limits (N m, inf where unlimited): the controller plans within them
        return {"effective_inertia_nominal": self.effective_inertia(model),
                "torque_limit": self.torque_limit.copy()}

    # ------------------------------------------------------------ measurement
    def measure(self, t: float) -> JointMeasurement:
        """Joint positions and rates of the 7 controlled coordinates (copies); ``qdd`` the
        simulator's accelerations if a forward pass ran for them (needs_forward), else None."""
        views = self._measure_views
        if views is None:
            d = self.data
            views = self._measure_views = (d.qpos[self._q_idx], d.qvel[self._v_idx], d.qacc[self._v_idx])
        q, qd, qdd = views
        return _measurement(t, q.copy(), qd.copy(), qdd.copy() if self._measure_qacc else None)

    def apply(self, command: np.ndarray) -> np.ndarray:
        """Write the actuator command (saturated at the torque limits); returns it."""
        u = command if type(command) is np.ndarray and command.dtype == np.float64 else np.asarray(command, dtype=float)
        if u.shape != (len(ACTUATOR_NAMES),):
            raise ValueError(f"command: expected shape ({len(ACTUATOR_NAMES)},), got {u.shape}")
        if self._limited:
            u = np.clip(u, -self.torque_limit, self.torque_limit)
        ctrl = self._ctrl_view
        if ctrl is None:
            if not isinstance(self._act, slice):  # an index array would give a copy
                self.data.ctrl[self._act] = u
                return u
            ctrl = self._ctrl_view = self.data.ctrl[self._act]  # a view of MjData's ctrl
        ctrl[...] = u
        return u

    def diagnostics(self) -> dict:
        """Compound-system momentum (about its CoM) and energy, from the current forward pass."""
        m, d = self.model, self.data
        mujoco.mj_subtreeVel(m, d)
        mujoco.mj_mulM(m, d, self._Mq, d.qvel)
        nj, nu = len(ALL_JOINTS), len(ACTUATOR_NAMES)
        row = np.zeros(1 + 2 * nj + 1 + nu + 14)
        idx = np.array([*self._qadr, *self._dadr, self.base_id, self.target_id, self._theta_adr], dtype=np.int64)
        _log_kernel(row, 0.0, np.zeros(nu), d.qpos, d.qvel, d.subtree_linvel, d.subtree_angmom, d.cvel,
                    d.subtree_com, self._Mq, idx, np.array([self.total_mass, self.theta0]))
        r = row[2 + 2 * nj + nu:]
        return {"P": r[0:3].tolist(), "L": r[3:6].tolist(), "L_z": float(r[6]), "kinetic_energy": float(r[7]),
                "target_rate": float(r[8]), "base_attitude_error": float(r[9]), "com": r[10:13].tolist()}

    # -------------------------------------------------------------------- log
    #: The loop needs no forward pass for this system's log: log_step runs the kinematics it reads.
    log_needs_forward = False

    def log_channels(self, log) -> None:
        from tsrsim.systems.dual_arm import schemas

        zeros = dict.fromkeys
        # Fixed-layout (protobuf) channels: log_step hands each message's numbers as one row.
        self._ch_state = log.channel("/dual_arm/state", "tsrsim.DualArmState", schemas.named_state_schema(ALL_JOINTS),
                                     fields={"t": 0.0, "q": zeros(ALL_JOINTS, 0.0), "qd": zeros(ALL_JOINTS, 0.0)})
        self._ch_cmd = log.channel("/dual_arm/command", "tsrsim.Command", schemas.named_command_schema(ACTUATOR_NAMES),
                                   fields={"t": 0.0, "u": zeros(ACTUATOR_NAMES, 0.0)})
        self._ch_diag = log.channel("/dual_arm/momentum", "tsrsim.Momentum", schemas.MOMENTUM_SCHEMA,
                                    fields={"P": [0.0] * 3, "L": [0.0] * 3, "L_z": 0.0, "kinetic_energy": 0.0,
                                            "target_rate": 0.0, "base_attitude_error": 0.0, "com": [0.0] * 3,
                                            "t": 0.0})
        nj, nu = len(ALL_JOINTS), len(ACTUATOR_NAMES)
        self._log_group = log.group([self._ch_state, self._ch_cmd, self._ch_diag])
        self._log_row = np.zeros(1 + 2 * nj + 1 + nu + 14)  # state | command | momentum (t last)
        d = self.data
        idx = np.array([*self._qadr, *self._dadr, self.base_id, self.target_id, self._theta_adr], dtype=np.int64)
        self._log_args = (d.qpos, d.qvel, d.subtree_linvel, d.subtree_angmom, d.cvel, d.subtree_com, self._Mq,
                          idx, np.array([self.total_mass, self.theta0]))

    def log_step(self, log, t_ns: int, command: np.ndarray) -> None:
        m, d = self.model, self.data
        # The forward pass of the coming physics step, run here (the commands are applied):
        # the log reads its kinematics, CoM quantities, mass matrix and velocities at this
        # state, and :meth:`step` integrates from it without repeating it (mj_step's own order).
        # (When the loop ran a forward pass at this state for the measurement, the quantities
        # read here are already those of this state.)
        if not self._measure_qacc:
            mujoco.mj_forward(m, d)
            self._forwarded = True
        mujoco.mj_subtreeVel(m, d)
        mujoco.mj_mulM(m, d, self._Mq, d.qvel)
        self._log_args[-1][1] = self.theta0
        _log_kernel(self._log_row, t_ns * 1e-9, command, *self._log_args)
        log.write_group(self._log_group, t_ns, self._log_row)

    _forwarded = False  # log_step ran the coming step's forward pass
    _INTEGRATE = {int(mujoco.mjtIntegrator.mjINT_EULER): mujoco.mj_Euler,
                  int(mujoco.mjtIntegrator.mjINT_RK4): lambda m, d: mujoco.mj_RungeKutta(m, d, 4),
                  int(mujoco.mjtIntegrator.mjINT_IMPLICIT): mujoco.mj_implicit,
                  int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST): mujoco.mj_implicit}

    def step(self, n: int) -> None:
        """``n`` physics steps. After :meth:`log_step` the first is mj_step without its forward
        pass (done there): mj_checkPos, mj_checkVel, mj_checkAcc, then the integrator, which is
        mj_step's sequence (bit-identical); a state the checks reset is forwarded again."""
        m, d = self.model, self.data
        if self._forwarded:
            self._forwarded = False
            pos, vel = self._bad_counts or self._count_views()
            bad = pos.number + vel.number
            mujoco.mj_checkPos(m, d)
            mujoco.mj_checkVel(m, d)
            if pos.number + vel.number != bad:  # the data were reset
                mujoco.mj_forward(m, d)
            mujoco.mj_checkAcc(m, d)
            self._INTEGRATE[int(m.opt.integrator)](m, d)
            n -= 1
        if n > 0:
            mujoco.mj_step(m, d, n)

    _bad_counts = None

    def _count_views(self):
        """The warning counters mjWARN_BADQPOS, mjWARN_BADQVEL of this system's MjData: live
        views, made once (``data.warning`` builds every counter's wrapper at each access)."""
        w = self.data.warning
        self._bad_counts = (w[int(mujoco.mjtWarning.mjWARN_BADQPOS)], w[int(mujoco.mjtWarning.mjWARN_BADQVEL)])
        return self._bad_counts

    def needs_forward(self, controller) -> bool:
        """Whether the loop must run a forward pass after the physics steps for this system to
        measure for ``controller``: only for the simulator's exact accelerations (qacc at the
        new state); joint positions and velocities are the state itself. Without it the
        measured ``qdd`` is None (never a stale value)."""
        gains = getattr(controller, "gains", None)
        self._measure_qacc = getattr(gains, "acceleration", None) == "exact"
        return self._measure_qacc

    def state_vector(self) -> np.ndarray:
        """(qpos, qvel) of the named joints, for divergence checks and replay."""
        d = self.data
        return np.concatenate([d.qpos[self._qadr_all], d.qvel[self._dadr_all]])
