"""The tethered space robot capturing a spinning target (docs/model/tsr.md), as a simulated system.

Model: ``tsrsim.systems.tsr.model`` (platform, telescoping tether chain, gripper with three
jointed fingers, target with its cylinder handle), built from the scenario's ``tsr`` block.

Command space of the capture controllers (``actuator_names``):

=====  =========  =====================================================  =====
index  name       meaning                                                unit
=====  =========  =====================================================  =====
0      T          reel tension, pulls A toward the platform (>= 0)       N
1      F_x_O      thrust at the gripper centroid, orbital x              N
2      F_y_O      thrust at the gripper centroid, orbital y              N
3      tau_z      yaw torque about z                                     N m
=====  =========  =====================================================  =====

The system maps it to the MuJoCo actuators: ``reel`` (tension), ``thrust_xb``/``thrust_yb``
(body axes: the orbital force rotated by R(psi)^T) and ``torque_z``. The fingers follow the
scenario's schedule (``tsr.fingers``) through their position servos, whatever the controller.

Measurements (``TSRMeasurement``): xi = (l, alpha, psi) and rates from the kinematics; the
handle axis position, velocity and acceleration; the target yaw, rate and acceleration; and the
wrench of each of the 7 contact places (gripper on target, orbital axes, moment about the
capture-area centre) from the active contact model.
"""
from __future__ import annotations

import collections
import math

import mujoco
import numpy as np

from tsrsim.systems.tsr.measurement import TSRMeasurement
from tsrsim.systems.tsr import contact as contact_models
from tsrsim.core.system import SystemBase
from tsrsim.scenario import Scenario
from tsrsim.systems.tsr import model as tm

COORD_NAMES = ("l", "alpha", "psi")
ACTUATOR_NAMES = ("T", "F_x_O", "F_y_O", "tau_z")
PLACE_NAMES = tuple(p.name for p in contact_models.TSR_PLACES)
#: the window (s) over which the capture criterion takes the RMS relative motion
CAPTURE_WINDOW_S = 1.0


def params_from_scenario(sc: Scenario):
    """(TetherParams, GripperParams, TargetParams) of the scenario's ``tsr`` block."""
    cfg = sc.tsr
    ini, fing = cfg.initial, cfg.fingers
    tether = tm.TetherParams(
        n_segments=cfg.tether.n_segments, joint=cfg.tether.joint, rho_kg_m=cfg.tether.rho_kg_m,
        radius_m=cfg.tether.radius_m, length_m=ini.l_m, initial_alpha_rad=math.radians(ini.alpha_deg),
        initial_ldot_m_s=ini.l_dot_m_s, initial_alphadot_rad_s=math.radians(ini.alpha_dot_deg_s),
        tension_max_N=cfg.actuators.tension_max_N if cfg.actuators.tension_max_N is not None else math.inf,
    )
    closed = tm.GAMMA_CLOSED if fing.gamma1_closed_deg is None else math.radians(fing.gamma1_closed_deg)
    gripper = tm.GripperParams(
        mass_kg=cfg.gripper.mass_kg, I_z=cfg.gripper.I_z_kg_m2, d_b=tuple(cfg.gripper.d_b_m),
        gamma_closed_rad=closed,
        initial_gamma_rad=(math.radians(fing.gamma1_start_deg), math.radians(fing.gamma2_deg)),
        initial_psi_rad=math.radians(ini.psi_deg), initial_psidot_rad_s=math.radians(ini.psi_dot_deg_s),
    )
    tgt = cfg.target
    target = tm.TargetParams(
        mass_kg=tgt.mass_kg, inertia=tuple(tgt.inertia_kg_m2), position=tuple(tgt.position_m),
        velocity=tuple(tgt.velocity_m_s), yaw_rad=math.radians(tgt.yaw_deg),
        spin_rad_s=math.radians(tgt.spin_deg_s),
    )
    return tether, gripper, target


def compile_model(sc: Scenario):
    """(model, xml, pair parameters) of the scenario, with its contact model's collisions."""
    tether, gripper, target = params_from_scenario(sc)
    native = sc.tsr.contact.model == "mujoco"
    spec = tm.build_tsr_spec(tether, gripper, target, mujoco_contact=native,
                             timestep=sc.physics.timestep_s, integrator=sc.physics.integrator)
    pairs = None
    if native:
        c = sc.tsr.contact
        pairs = contact_models.add_mujoco_pairs(spec, k_N_m=c.k_N_m, c_N_s_m=c.c_N_s_m, friction=c.friction)
    model = spec.compile()
    # The physics step the model needs: the scenario's, divided so that RK4 stays stable on
    # the tether's bending damping (tm.physics_substeps; 1 for the bundled 20-segment chain).
    k = tm.physics_substeps(model, sc.physics.timestep_s)
    if k > 1:
        spec.option.timestep = sc.physics.timestep_s / k
        model = spec.compile()
    return model, spec.to_xml(), pairs


def _yaw(R) -> float:
    return math.atan2(R[3], R[0])


def _mrp(quat) -> tuple[float, float, float]:
    """Modified Rodrigues parameters of a unit quaternion (w, x, y, z), |sigma| <= 1."""
    w, x, y, z = quat.tolist()
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = 1.0 + w
    return x / s, y / s, z / s


class TSRSystem(SystemBase):
    """Tethered space robot + target: model, measurements, command mapping, logging
    (:class:`tsrsim.core.system.System`)."""

    name = "tsr"
    state_topic = "/tsr/state"
    coord_names = COORD_NAMES
    actuator_names = ACTUATOR_NAMES
    actuator_units = ("N", "N", "N", "N m")

    def __init__(self, scenario: Scenario, model: mujoco.MjModel | None = None):
        self.scenario = scenario
        self.tether, self.gripper, self.target = params_from_scenario(scenario)
        self.pair_params = None
        if model is None:
            model, self.model_xml, self.pair_params = compile_model(scenario)
        else:
            self.model_xml = None
        self.model = m = model
        self.data = mujoco.MjData(model)
        # MuJoCo steps per scenario physics step (compile_model's rule; read back from the model)
        self.physics_substeps = max(1, int(round(scenario.physics.timestep_s / m.opt.timestep)))
        cfg = scenario.tsr
        self.contact_kind = cfg.contact.model
        if self.contact_kind == "analytic":
            self.contact = contact_models.AnalyticContact(
                m, self.data, k_g=cfg.contact.k_N_m, k_c=cfg.contact.c_N_s_m, reference_site="capture_center")
        else:
            self.contact = contact_models.MujocoContact(m, reference_site="capture_center")
        self.orbit_disabled_bodies = ("platform",) + (() if cfg.target.orbital_forcing else ("target",))
        aid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n)  # noqa: E731
        self._reel, self._txb, self._tyb, self._tz = (aid(n) for n in (tm.REEL_NAME, *tm.THRUST_NAMES))
        self._servos = np.array([aid(n) for n in tm.SERVO_NAMES])
        self._gripper_id = m.body("gripper").id
        self._target_id = m.body("target").id
        self._handle_site = m.site("handle_center").id
        self._capture_site = m.site("capture_center").id
        self._finger_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in tm.FINGER_JOINTS])
        self._t_start = cfg.fingers.start_s
        self._rate = math.radians(cfg.fingers.gamma1_rate_deg_s)
        lim = cfg.actuators
        self._F_max, self._tau_max = lim.thrust_max_N, lim.torque_max_N_m
        self._acc6 = np.zeros(6)
        self._vel6 = np.zeros(6)
        self.body_names = tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(m.nbody))
        self.state_names = tuple(f"q{i}" for i in range(m.nq)) + tuple(f"qd{i}" for i in range(m.nv))
        self._psi_t_unwrapped = 0.0
        self._psi_t_last = 0.0
        self._report = None
        self._coords = None
        self._cage_reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        ini = self.scenario.tsr.initial
        tm.initial_state(self.model, self.data, self.tether, self.gripper, self.target,
                         l=ini.l_m, alpha=math.radians(ini.alpha_deg), psi=math.radians(ini.psi_deg),
                         ldot=ini.l_dot_m_s, alphadot=math.radians(ini.alpha_dot_deg_s),
                         psidot=math.radians(ini.psi_dot_deg_s))
        self._psi_t_last = self._psi_t_unwrapped = _yaw(self.data.xmat[self._target_id])
        self._report = None
        self._coords = None
        self._cage_reset()

    def _cage_reset(self) -> None:
        self._closed_since = None  # time (s) since which the fingers are at their closed limit
        self._escaped = False      # the handle was outside the cage at a step with the fingers closed
        n = max(1, round(CAPTURE_WINDOW_S / self.scenario.control.period_s))
        self._rel_motion = collections.deque(maxlen=n)  # (dv m/s, dw rad/s) of the last logged steps

    def controller_extra(self) -> dict:
        nom = self.scenario.tsr.nominal
        return {
            "nominal": {"m": nom.mass_kg, "I_z": nom.I_z_kg_m2, "d_b": tuple(nom.d_b_m),
                        "rho": self.scenario.tsr.tether.rho_kg_m, "w": self.scenario.orbit.rate_rad_s},
            "h": tm.H_B,
            "tension_min_N": self.scenario.tsr.actuators.tension_min_N,
        }

    # ------------------------------------------------------------- stepping
    def step(self, n: int) -> None:
        """``n`` scenario physics steps: ``physics_substeps`` MuJoCo steps each."""
        mujoco.mj_step(self.model, self.data, n * self.physics_substeps)

    def external_context(self, external):
        """Analytic contact forces are evaluated at every integrator stage, in the same native
        passive callback as the orbital forces (tsrsim.core.external_forces.ExternalForces)."""
        if self.contact_kind == "analytic":
            external.contact = self.contact
        return external

    def before_control(self, t: float) -> None:
        """Finger servo commands of the schedule (docs/model/tsr.md) at time ``t``."""
        tau = max(0.0, t - self._t_start)
        self.data.ctrl[self._servos] = tm.finger_targets(tau, self.gripper, rate=self._rate)

    def finger_angles(self) -> np.ndarray:
        return self.data.qpos[self._finger_qadr].copy()

    # ------------------------------------------------------------ measurement
    def _target_yaw(self, psi: float | None = None) -> float:
        """Unwrapped target yaw; ``psi``: the current wrapped yaw when already known."""
        if psi is None:
            psi = _yaw(self.data.xmat[self._target_id])
        d = (psi - self._psi_t_last + math.pi) % (2 * math.pi) - math.pi
        self._psi_t_unwrapped += d
        self._psi_t_last = psi
        return self._psi_t_unwrapped

    def measure(self, t: float) -> TSRMeasurement:
        m, d = self.model, self.data
        # Kinematics in one kernel (tm._measure_kernel) over arrays bound once per MjData:
        # tether coordinates, the handle site's position, velocity and acceleration
        # (mj_objectVelocity / mj_objectAcceleration) and the target's yaw, rate, acceleration.
        bound = self.__dict__.get("_measure_bound")
        if bound is None or bound[0] is not d:
            hs, tid = self._handle_site, self._target_id
            hb = int(m.site_bodyid[hs])
            idx = np.concatenate([tm._tether_index(m), [hs, hb, int(m.body_rootid[hb]), tid]]).astype(np.int64)
            bound = self._measure_bound = (d, (d.site_xpos, d.xmat, d.cvel, d.cacc, d.subtree_com, idx))
        mujoco.mj_rnePostConstraint(m, d)  # cacc for the accelerations
        out = np.empty(15)
        tm._measure_kernel(*bound[1], out)
        self._coords = tm.TetherCoordinates._make(out[:6].tolist())
        psi_t, psid_t, psidd_t = out[12:15].tolist()
        self._report = rep = self.contact.report(m, d)
        return TSRMeasurement(
            t=t, xi=out[0:3], xid=out[3:6], r_handle_O=out[6:8], v_handle_O=out[8:10], a_handle_O=out[10:12],
            psi_t=self._target_yaw(psi_t), psid_t=psid_t, psidd_t=psidd_t,
            contact_wrench_O=np.array(rep.wrench_O), contact_names=PLACE_NAMES,
        )

    def apply(self, command: np.ndarray) -> np.ndarray:
        """Map (T, F_x_O, F_y_O, tau_z) to the actuators (limits applied); returns what acts."""
        u = np.array(command, dtype=float)
        if u.shape != (4,):
            raise ValueError(f"command: expected shape (4,) = (T, F_x_O, F_y_O, tau_z), got {u.shape}")
        T, fx, fy, tz = u.tolist()  # Python floats: the same IEEE arithmetic, less overhead
        lo, hi = self.model.actuator_ctrlrange[self._reel].tolist()
        u[0] = T = min(max(T, lo), hi)  # the reel can only pull
        if self._F_max is not None:
            n = math.hypot(fx, fy)
            if n > self._F_max:
                s = self._F_max / n
                u[1] = fx = fx * s
                u[2] = fy = fy * s
        if self._tau_max is not None:
            u[3] = tz = min(max(tz, -self._tau_max), self._tau_max)
        d = self.data
        r0, r1, _, r3, r4 = d.xmat[self._gripper_id, :5].tolist()  # body -> world, row-major
        ctrl = d.ctrl
        ctrl[self._reel] = T
        ctrl[self._txb] = r0 * fx + r3 * fy  # R^T F
        ctrl[self._tyb] = r1 * fx + r4 * fy
        ctrl[self._tz] = tz
        return u

    def state_vector(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel])

    # -------------------------------------------------------------------- log
    def log_channels(self, log) -> None:
        from tsrsim.systems.tsr import schemas

        log.add_metadata("tsr_physics", {
            "substeps_per_physics_step": str(self.physics_substeps),
            "mujoco_dt_s": repr(float(self.model.opt.timestep)),
            "rule": "RK4: ceil(physics.timestep_s * max eig(M^-1 D) / "
                    f"{tm.RK4_DAMPING_STEP_LIMIT}); other integrators: 1",
        })
        # Numbers only: fixed-layout (protobuf) channels of these shapes (tsrsim.io.log).
        xi, m = dict.fromkeys(("l", "alpha", "psi"), 0.0), self.model
        self._ch_state = log.channel("/tsr/state", "tsrsim.TSRState", schemas.TSR_STATE_SCHEMA, fields={
            "t": 0.0, "xi": xi, "xid": xi, "gamma": dict.fromkeys(tm.FINGER_JOINTS, 0.0),
            "q": [0.0] * m.nq, "qd": [0.0] * m.nv})
        v3 = [0.0] * 3
        self._ch_target = log.channel("/tsr/target", "tsrsim.TSRTarget", schemas.TSR_TARGET_SCHEMA, fields={
            "t": 0.0, "r_O": v3, "v_O": v3, "sigma": v3, "psi_t": 0.0, "omega_z": 0.0, "handle_O": v3})
        self._ch_cmd = log.channel("/tsr/command", "tsrsim.TSRCommand", schemas.TSR_COMMAND_SCHEMA, fields={
            "t": 0.0, "T": 0.0, "F_O": [0.0] * 2, "tau_z": 0.0, "finger_ctrl": dict.fromkeys(tm.SERVO_NAMES, 0.0)})
        places = dict.fromkeys(PLACE_NAMES, 0.0)  # (active: 1.0 in contact, else 0.0)
        self._ch_contact = log.channel("/tsr/contact", "tsrsim.Contact", schemas.contact_schema(PLACE_NAMES), fields={
            "t": 0.0, "F_N": {n: v3 for n in PLACE_NAMES}, "active": places, "penetration_m": places})
        self._ch_capture = log.channel("/tsr/capture", "tsrsim.Capture", schemas.CAPTURE_SCHEMA)
        # The four per-step messages as one group (one row, each message's numbers in its
        # template's order, written with one call a step); a view of the row per message.
        nf, n_p = len(tm.FINGER_JOINTS), len(PLACE_NAMES)
        sizes = (1 + 6 + nf + m.nq + m.nv, 15, 5 + len(tm.SERVO_NAMES), 1 + 5 * n_p)
        self._log_group = log.group([self._ch_state, self._ch_target, self._ch_cmd, self._ch_contact])
        self._log_row = np.zeros(sum(sizes))
        ends = np.cumsum(sizes).tolist()
        self._state_row, self._target_row, self._cmd_row, self._contact_row = (
            self._log_row[e - n:e] for n, e in zip(sizes, ends))

    def log_step(self, log, t_ns: int, command: np.ndarray) -> None:
        m, d = self.model, self.data
        t = t_ns * 1e-9
        # The loop logs the state it last measured: reuse those coordinates.
        c = self._coords if self._coords is not None else tm.tether_coordinates(m, d)
        # /tsr/state: t, xi (l, alpha, psi), xid (their rates), gamma (finger joints), then the
        # full MuJoCo state q, qd (replay --verify compares it)
        row, nf, nq = self._state_row, len(self._finger_qadr), m.nq
        row[0] = t
        row[1:7] = c
        row[7:7 + nf] = d.qpos[self._finger_qadr]
        row[7 + nf:7 + nf + nq] = d.qpos
        row[7 + nf + nq:] = d.qvel
        # /tsr/target: t, r_O, v_O, sigma (MRP), psi_t, omega_z, handle_O
        tid, row = self._target_id, self._target_row
        cvel = d.cvel[tid]
        row[0] = t
        row[1:4] = d.xipos[tid]
        row[4:7] = cvel[3:]
        row[7:10] = _mrp(d.xquat[tid])
        row[10] = self._psi_t_unwrapped
        row[11] = cvel[2]
        row[12:15] = d.site_xpos[self._handle_site]
        # /tsr/command: t, T, F_O (2), tau_z, finger_ctrl (the servos' commands)
        row = self._cmd_row
        row[0] = t
        row[1:5] = command[:4]
        row[5:] = d.ctrl[self._servos]
        if self._fingers_closed():  # follow the cage (only then does the outcome need the relative motion)
            _, _, inside = self._cage_geometry()
            if self._closed_since is None:
                self._closed_since = t
            self._escaped |= not inside
            self._rel_motion.append(self._relative_motion())
        elif self._closed_since is not None:
            self._closed_since, self._escaped = None, False
            self._rel_motion.clear()
        # /tsr/contact: t, F_N (F_x, F_y, M_z per place), active (1/0), penetration_m
        rep = self._report if self._report is not None else self.contact.report(m, d)
        row, n_p = self._contact_row, len(PLACE_NAMES)
        row[0] = t
        row[1:1 + 3 * n_p] = np.ravel(rep.wrench_O)
        row[1 + 3 * n_p:1 + 4 * n_p] = rep.active
        row[1 + 4 * n_p:] = rep.penetration
        log.write_group(self._log_group, t_ns, self._log_row)

    def log_final(self, log, t_ns: int) -> None:
        o = self.capture_outcome()
        log.write(self._ch_capture, t_ns, {"t": t_ns * 1e-9, "captured": o["captured"], "caged": o["caged"],
                                           "detail": o["detail"]})

    # ---------------------------------------------------------------- outcome
    def _cage_geometry(self) -> tuple[bool, np.ndarray, bool]:
        """(fingers at their closed limit (within 2 deg), handle axis minus capture centre in
        gripper axes (3,), that offset within the cage: 2 handle radii in the gripper plane)."""
        d = self.data
        R = d.xmat[self._gripper_id].reshape(3, 3)
        rel = R.T @ (d.site_xpos[self._handle_site] - d.site_xpos[self._capture_site])
        return self._fingers_closed(), rel, math.hypot(rel[0], rel[1]) < 2 * 0.05

    def _fingers_closed(self) -> bool:
        """The fingers at their closed limit (within 2 deg)."""
        g1 = self.data.qpos[self._finger_qadr[0]]
        return bool(abs(g1 - self.gripper.gamma_closed_rad) < math.radians(2.0))

    def capture_outcome(self) -> dict:
        """The run's outcome at the current state (the end of a run), from the log's view of it.

        ``caged``: the fingers are at their closed limit and the handle axis has been inside
        the cage (within 2 handle radii of the capture centre, in the gripper plane) at every
        logged control step since they got there. ``captured``: caged, and the relative motion
        is small: RMS over the last ``CAPTURE_WINDOW_S`` of logged steps (or since the fingers
        closed, if later) below 0.05 m/s and 2 deg/s (a single sample of a handle rattling in
        the cage is not converged in the step; docs/decisions/0056-capture-outcome.md). Both are False when the steps were not logged through
        :meth:`log_step` (which follows the cage)."""
        closed, rel, inside = self._cage_geometry()
        caged = closed and inside and self._closed_since is not None and not self._escaped
        dv, dw = self._relative_motion()
        hist = np.array(self._rel_motion) if self._rel_motion else np.array([[dv, dw]])
        dv_rms, dw_rms = np.sqrt(np.mean(hist**2, axis=0))
        slow = dv_rms < 0.05 and dw_rms < math.radians(2.0)
        g = self.finger_angles()
        since = (f", closed since {self._closed_since:.2f} s"
                 + (" (the handle left the cage since)" if self._escaped else "")) if self._closed_since is not None else ""
        detail = (f"fingers {'closed' if closed else 'open'} (gamma1 {math.degrees(g[0]):.1f} deg{since}), handle "
                  f"{math.hypot(rel[0], rel[1]) * 1000:.1f} mm from the capture centre, relative speed "
                  f"{dv_rms:.3f} m/s, {math.degrees(dw_rms):.2f} deg/s RMS over the last {CAPTURE_WINDOW_S:g} s "
                  f"({dv:.3f} m/s, {math.degrees(dw):.2f} deg/s at the end)")
        return {"caged": bool(caged), "captured": bool(caged and slow), "detail": detail,
                "distance_m": math.hypot(rel[0], rel[1]), "relative_speed_rms_m_s": float(dv_rms),
                "relative_rate_rms_rad_s": float(dw_rms), "relative_speed_m_s": dv, "relative_rate_rad_s": dw}

    def _relative_motion(self) -> tuple[float, float]:
        """(speed of the handle axis relative to the capture centre in the orbital plane, m/s;
        |target yaw rate - gripper yaw rate|, rad/s) at the current state (forward pass done)."""
        m, d = self.model, self.data
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._handle_site, self._vel6, 0)
        vx, vy = self._vel6[3], self._vel6[4]
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._capture_site, self._vel6, 0)
        dv = math.hypot(vx - self._vel6[3], vy - self._vel6[4])
        dw = abs(float(d.cvel[self._target_id][2] - d.cvel[self._gripper_id][2]))
        return dv, dw
