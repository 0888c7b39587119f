"""The fast TSR measurement path gives the values of the previous implementation.

``TSRSystem.measure`` / ``apply`` / ``before_control``, ``tsr_model.tether_coordinates`` and
both contact models' ``report`` were rewritten over numba kernels (one call each instead of
MuJoCo's object functions, NumPy temporaries and Python loops). The previous code is kept
here, verbatim apart from names, as ``_reference_*``; the run below checks the new code
against it at every control step of a capture run through the contact phase, with each
contact model: floats to 1e-12 (relative, or absolute near zero), booleans and counts
bit-equal. (On this code's reference machine they agree bit for bit: the kernels repeat
MuJoCo's and NumPy's operation order, including BLAS's fused multiply-adds.)
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from controllers.base import TSRMeasurement
from tsrsim import contact as contact_models
from tsrsim.contact import AnalyticContact, ContactReport, MujocoContact
from tsrsim.scenario import load_scenario
from tsrsim.sim import Simulation
from tsrsim.systems import tsr as tsr_system
from tsrsim.systems import tsr_model as tm

RTOL = ATOL = 1e-12


# ---------------------------------------------------------------------------------------
# The previous implementation

def _reference_tether_coordinates(model, data) -> tm.TetherCoordinates:
    site = model.site("attach").id
    A = data.site_xpos[site]
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, site, vel, 0)  # [w; v] world
    Ax, Ay = float(A[0]), float(A[1])
    vx, vy = float(vel[3]), float(vel[4])
    rho2 = Ax * Ax + Ay * Ay
    l = math.sqrt(rho2 + float(A[2]) ** 2)
    R = data.xmat[model.body("gripper").id]
    psi = math.atan2(R[3], R[0])
    return tm.TetherCoordinates(
        l=l,
        alpha=math.atan2(Ay, Ax),
        psi=psi,
        ldot=float(A @ vel[3:]) / l,
        alphadot=(Ax * vy - Ay * vx) / rho2,
        psidot=float(data.cvel[model.body("gripper").id][2]),
    )


def _reference_wrench_about(force_O, point_O, ref):
    r = point_O - ref
    return np.column_stack([force_O[:, 0], force_O[:, 1], r[:, 0] * force_O[:, 1] - r[:, 1] * force_O[:, 0]])


def _reference_point(model, data, site_id, reference_point_O):
    if reference_point_O is not None:
        ref = np.asarray(reference_point_O, dtype=float)
        if ref.shape != (3,):
            raise ValueError(f"reference_point_O: expected shape (3,), found {ref.shape}")
        return ref
    if site_id >= 0:
        return data.site_xpos[site_id].copy()
    return np.zeros(3)


def _reference_analytic_report(self: AnalyticContact, reference_point_O=None, evaluate=True) -> ContactReport:
    if evaluate:
        self.evaluate()
    o = self.out
    active = o[:, 0] > 0.0
    ref = _reference_point(self.model, self.data, self._site, reference_point_O)
    force, point = o[:, 3:6].copy(), o[:, 6:9].copy()
    return ContactReport(
        names=self.names, active=active, penetration=np.where(active, -o[:, 1], 0.0),
        force_O=force, point_O=point, wrench_O=_reference_wrench_about(force, point, ref) * active[:, None],
        reference_point_O=ref, n_contacts=active.astype(int),
    )


def _reference_mujoco_report(self: MujocoContact, model, data, reference_point_O=None) -> ContactReport:
    n = len(self.places)
    force = np.zeros((n, 3))
    moment_pts = np.zeros((n, 3))  # sum of f_n * pos, for the force-weighted point
    weight = np.zeros(n)
    pos_sum = np.zeros((n, 3))
    count = np.zeros(n, dtype=int)
    pen = np.zeros(n)
    ref = _reference_point(model, data, self._site, reference_point_O)
    mz = np.zeros(n)
    hg = self._hg
    f6 = np.zeros(6)
    if data.ncon:
        con = data.contact
        geoms, dists, addr, excl = con.geom, con.dist, con.efc_address, con.exclude
        frames = pos = None
        for c in np.flatnonzero(((geoms[:, 0] == hg) | (geoms[:, 1] == hg)) & (dists < 0.0)):
            other = int(geoms[c, 0] if geoms[c, 1] == hg else geoms[c, 1])
            i = self._place_of.get(other)
            if i is None or excl[c] or addr[c] < 0:
                continue
            if frames is None:
                frames, pos = con.frame, con.pos
            dist = dists[c]
            mujoco.mj_contactForce(model, data, int(c), f6)
            f = frames[c].reshape(3, 3).T @ f6[:3]
            if geoms[c, 0] == hg:
                f = -f
            p = pos[c]
            force[i] += f
            r = p - ref
            mz[i] += r[0] * f[1] - r[1] * f[0]
            moment_pts[i] += f6[0] * p
            weight[i] += f6[0]
            pos_sum[i] += p
            count[i] += 1
            pen[i] = max(pen[i], -dist)
    active = count > 0
    point = np.zeros((n, 3))
    for i in np.flatnonzero(active):
        point[i] = moment_pts[i] / weight[i] if weight[i] > 0 else pos_sum[i] / count[i]
    wrench = np.column_stack([force[:, 0], force[:, 1], mz])
    return ContactReport(names=self.names, active=active, penetration=pen, force_O=force,
                         point_O=point, wrench_O=wrench, reference_point_O=ref, n_contacts=count)


def _reference_report(system, reference_point_O=None):
    c = system.contact
    if isinstance(c, AnalyticContact):
        return _reference_analytic_report(c, reference_point_O)
    return _reference_mujoco_report(c, system.model, system.data, reference_point_O)


def _reference_target_yaw(self) -> float:
    psi = tsr_system._yaw(self.data.xmat[self._target_id])
    d = (psi - self._psi_t_last + math.pi) % (2 * math.pi) - math.pi
    self._psi_t_unwrapped += d
    self._psi_t_last = psi
    return self._psi_t_unwrapped


def _reference_measure(self, t: float) -> TSRMeasurement:
    m, d = self.model, self.data
    vel6, acc6 = np.zeros(6), np.zeros(6)
    self._coords = c = _reference_tether_coordinates(m, d)
    mujoco.mj_rnePostConstraint(m, d)  # cacc for the accelerations below
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._handle_site, vel6, 0)
    v_h = vel6[3:5].copy()
    mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_SITE, self._handle_site, acc6, 0)
    a_h = acc6[3:5].copy()
    mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_BODY, self._target_id, acc6, 0)
    psidd_t = float(acc6[2])
    self._report = rep = _reference_report(self)
    return TSRMeasurement(
        t=t, xi=np.array([c.l, c.alpha, c.psi]), xid=np.array([c.ldot, c.alphadot, c.psidot]),
        r_handle_O=d.site_xpos[self._handle_site][:2].copy(), v_handle_O=v_h, a_handle_O=a_h,
        psi_t=_reference_target_yaw(self), psid_t=float(d.cvel[self._target_id][2]), psidd_t=psidd_t,
        contact_wrench_O=np.array(rep.wrench_O), contact_names=tsr_system.PLACE_NAMES,
    )


def _reference_apply(self, command) -> np.ndarray:
    u = np.array(command, dtype=float)
    if u.shape != (4,):
        raise ValueError(f"command: expected shape (4,) = (T, F_x_O, F_y_O, tau_z), got {u.shape}")
    lo, hi = self.model.actuator_ctrlrange[self._reel]
    u[0] = min(max(u[0], lo), hi)  # the reel can only pull
    if self._F_max is not None:
        n = math.hypot(u[1], u[2])
        if n > self._F_max:
            u[1:3] *= self._F_max / n
    if self._tau_max is not None:
        u[3] = min(max(u[3], -self._tau_max), self._tau_max)
    R = self.data.xmat[self._gripper_id]  # body -> world, row-major
    d = self.data
    d.ctrl[self._reel] = u[0]
    d.ctrl[self._txb] = R[0] * u[1] + R[3] * u[2]  # R^T F
    d.ctrl[self._tyb] = R[1] * u[1] + R[4] * u[2]
    d.ctrl[self._tz] = u[3]
    return u


def _reference_before_control(self, t: float) -> None:
    tau = max(0.0, t - self._t_start)
    self.data.ctrl[self._servos] = tm.finger_targets(tau, self.gripper, rate=self._rate)


# ---------------------------------------------------------------------------------------
# Comparison

def _same(new, ref, what):
    new, ref = np.asarray(new), np.asarray(ref)
    assert new.shape == ref.shape and new.dtype == ref.dtype, (what, new.shape, ref.shape, new.dtype, ref.dtype)
    if ref.dtype.kind in "biu":
        assert np.array_equal(new, ref), (what, new, ref)
        return 0
    if np.array_equal(new, ref, equal_nan=True):  # the usual case, and cheap
        return 0
    np.testing.assert_allclose(new, ref, rtol=RTOL, atol=ATOL, equal_nan=True, err_msg=what)
    return int(np.count_nonzero(~((new == ref) | (np.isnan(new) & np.isnan(ref)))))


def _same_report(new: ContactReport, ref: ContactReport, what: str) -> int:
    assert type(new) is ContactReport and new.names == ref.names
    diff = 0
    for f in ("active", "penetration", "force_O", "point_O", "wrench_O", "reference_point_O", "n_contacts"):
        diff += _same(getattr(new, f), getattr(ref, f), f"{what}.{f}")
    return diff


def _same_measurement(new: TSRMeasurement, ref: TSRMeasurement) -> int:
    assert type(new) is TSRMeasurement and new.contact_names == ref.contact_names and new.t == ref.t
    diff = 0
    for f in ("xi", "xid", "r_handle_O", "v_handle_O", "a_handle_O", "contact_wrench_O"):
        diff += _same(getattr(new, f), getattr(ref, f), f)
    for f in ("psi_t", "psid_t", "psidd_t"):
        a, b = getattr(new, f), getattr(ref, f)
        assert type(a) is type(b) is float, (f, type(a), type(b))
        diff += _same(a, b, f)
    return diff


class _Checker:
    """Wraps a TSRSystem's measure / apply / before_control: each call also runs the reference
    on the same state (the system's internal state restored in between) and compares."""

    def __init__(self, system, start_s: float = 0.0):
        self.s = system
        self.start_s = start_s  # before: the new code only
        self.n_measure = self.n_apply = self.n_before = self.n_active = self.n_contacts = 0
        self.n_inexact = 0
        self.max_active = 0
        self._measure, self._apply, self._before = system.measure, system.apply, system.before_control
        system.measure, system.apply, system.before_control = self.measure, self.apply, self.before_control

    def _yaw_state(self):
        return self.s._psi_t_unwrapped, self.s._psi_t_last

    def measure(self, t):
        s = self.s
        if t < self.start_s:
            return self._measure(t)
        y0 = self._yaw_state()
        ref = _reference_measure(s, t)
        ref_coords, ref_rep, y_ref = s._coords, s._report, self._yaw_state()
        s._psi_t_unwrapped, s._psi_t_last = y0
        new = self._measure(t)
        assert self._yaw_state() == y_ref
        self.n_inexact += _same_measurement(new, ref)
        assert type(s._coords) is tm.TetherCoordinates
        self.n_inexact += _same(np.array(s._coords), np.array(ref_coords), "coords")
        assert all(type(v) is float for v in s._coords)
        self.n_inexact += _same_report(s._report, ref_rep, "report")
        # the standalone functions, and the report about another point
        tc = tm.tether_coordinates(s.model, s.data)
        assert type(tc) is tm.TetherCoordinates
        self.n_inexact += _same(np.array(tc), np.array(ref_coords), "tether_coordinates")
        point = np.array([0.1, 200.0, 0.0])
        self.n_inexact += _same_report(s.contact.report(s.model, s.data, reference_point_O=point),
                                       _reference_report(s, point), "report about a point")
        if isinstance(s.contact, AnalyticContact):
            rep = s.contact.report(s.model, s.data, evaluate=False)
            self.n_inexact += _same_report(rep, _reference_analytic_report(s.contact, evaluate=False),
                                           "report(evaluate=False)")
        self.n_measure += 1
        self.n_active += int(s._report.active.any())
        self.max_active = max(self.max_active, int(s._report.active.sum()))
        self.n_contacts += int(s._report.n_contacts.sum())
        # fresh arrays each call
        assert not np.shares_memory(new.contact_wrench_O, s._report.wrench_O)
        return new

    def apply(self, command):
        d = self.s.data
        if self.s.data.time < self.start_s:
            return self._apply(command)
        ctrl0 = d.ctrl.copy()
        # the controller's command, and saturating / odd ones
        for u in (command, [-5.0, 3.0, -4.0, 0.5], [1e12, 0.0, 0.0, -1e9], [np.nan, 1.0, 2.0, 3.0]):
            d.ctrl[:] = ctrl0
            u_ref = _reference_apply(self.s, u)
            c_ref = d.ctrl.copy()
            d.ctrl[:] = ctrl0
            u_new = self._apply(u)
            assert u_new is not u
            self.n_inexact += _same(u_new, u_ref, "apply u") + _same(d.ctrl, c_ref, "apply ctrl")
        d.ctrl[:] = ctrl0
        self.n_apply += 1
        return self._apply(command)

    def before_control(self, t):
        d = self.s.data
        if t < self.start_s:
            return self._before(t)
        ctrl0 = d.ctrl.copy()
        _reference_before_control(self.s, t)
        c_ref = d.ctrl.copy()
        d.ctrl[:] = ctrl0
        self._before(t)
        assert np.array_equal(d.ctrl, c_ref)
        self.n_before += 1


def _run(overrides, duration):
    sc = load_scenario("vbar_capture", ["controller.name=artc", "controller.params={}", *overrides])
    sim = Simulation(sc)
    chk = _Checker(sim.system)
    res = sim.run(None, duration=duration)
    assert res.status == "completed", res.error
    return sim, chk


# Contacts from ~7.5 s (brief touches while the gripper turns) and from ~25 s on: 42 s covers
# the approach and the contact phase with each model.
@pytest.mark.parametrize("contact", ["analytic", "mujoco"])
def test_measure_apply_before_control_match_the_reference(contact):
    sim, chk = _run([f"tsr.contact.model={contact}", "duration_s=42"], 42.0)
    assert chk.n_measure == 4201 and chk.n_apply == chk.n_before == 4200
    assert chk.n_active > 20, "the run never reached the contact phase"
    print(f"{contact}: {chk.n_measure} measurements, {chk.n_active} with contact (max {chk.max_active} places), "
          f"{chk.n_inexact} values not bit-equal (all within {RTOL:g})")


def test_thrust_and_torque_limits_match_the_reference():
    """apply's saturation branches (the scenario has no thrust or torque limit)."""
    sc = load_scenario("vbar_capture", ["controller.name=none", "controller.params={}",
                                        "tsr.actuators.thrust_max_N=2.0", "tsr.actuators.torque_max_N_m=0.3"])
    sim = Simulation(sc)
    chk = _Checker(sim.system)
    assert sim.run(None, duration=0.5).status == "completed"
    assert chk.n_apply == 50


def test_mujoco_report_with_friction_and_an_elliptic_cone():
    """mj_contactForce's two decodings: pyramidal condim 3 (friction > 0) and elliptic."""
    for cone in (mujoco.mjtCone.mjCONE_PYRAMIDAL, mujoco.mjtCone.mjCONE_ELLIPTIC):
        # the literal gains: the handle slides along the palm from ~25 s (a long contact)
        sc = load_scenario("vbar_capture", ["controller.name=artc", "controller.params={K_units: absolute}",
                                            "tsr.contact.model=mujoco", "tsr.contact.friction=0.3"])
        sim = Simulation(sc)
        sim.model.opt.cone = cone
        chk = _Checker(sim.system, start_s=25.0)  # in contact from ~25 s
        assert sim.run(None, duration=32.0).status == "completed"
        assert chk.n_active > 20 and chk.n_measure == 701


def test_reference_point_given_and_no_reference_site():
    sc = load_scenario("vbar_capture", ["controller.name=none", "controller.params={}"])
    s = tsr_system.TSRSystem(sc)
    s.reset()
    m, d = s.model, s.data
    ana = AnalyticContact(m, d, k_g=500.0)  # no reference site: the origin
    nat = MujocoContact(m)
    mujoco.mj_forward(m, d)
    _same_report(ana.report(m, d), _reference_analytic_report(ana), "analytic, origin")
    _same_report(nat.report(m, d), _reference_mujoco_report(nat, m, d), "mujoco, origin")
    p = np.array([1.0, 2.0, 3.0])
    rep = ana.report(m, d, reference_point_O=p)
    assert rep.reference_point_O is p  # as before: the caller's float array itself
    ro = np.array([1.0, 2.0, 3.0])
    ro.flags.writeable = False
    _same_report(ana.report(m, d, reference_point_O=ro), _reference_analytic_report(ana, ro), "read-only point")
    _same_report(ana.report(m, d, reference_point_O=[1, 2, 3]), _reference_analytic_report(ana, [1, 2, 3]), "list")
    with pytest.raises(ValueError):
        ana.report(m, d, reference_point_O=[1.0, 2.0])
    with pytest.raises(ValueError):
        ana.report(m, mujoco.MjData(m))
    assert contact_models.ContactReport is ContactReport


@pytest.mark.parametrize("joint", ["hinge", "ball", None])
def test_tether_coordinates_match_the_reference_3d(joint):
    """Planar and 3-D chains and the free gripper, in moving states off the plane."""
    tether = None if joint is None else tm.TetherParams(n_segments=4, joint=joint)
    m = tm.build_tsr_model(tether, mujoco_contact=False)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    for k in range(20):
        tm.initial_state(m, d, tether, l=150.0 + 10 * k, alpha=rng.uniform(-3, 3), psi=rng.uniform(-3, 3),
                         ldot=rng.normal(), alphadot=rng.normal(0, 0.1), psidot=rng.normal(0, 0.1))
        d.qvel[:] += rng.normal(0.0, 0.05, m.nv)  # out-of-plane motion too (ball joints, free body)
        mujoco.mj_step(m, d, 5)
        mujoco.mj_forward(m, d)
        new, ref = tm.tether_coordinates(m, d), _reference_tether_coordinates(m, d)
        assert type(new) is tm.TetherCoordinates and all(type(v) is float for v in new)
        _same(np.array(new), np.array(ref), f"{joint} state {k}")
