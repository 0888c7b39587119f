"""Attitude of a rigid body in the rotating orbital frame (docs/model/frames-and-orbit.md, "Attitude in the rotating frame").

MuJoCo integrates each body's angular velocity relative to the orbital frame O as if O were
inertial; the orbital forcing must add the rotating-frame torque so that the attitude is the
inertial one seen from O. The reference here shares no code with tsrsim: Euler's equations of
the same body in an inertial frame (with the gravity-gradient torque of the radial direction
``R_z(w t) e_x``), quaternion kinematics, scipy's DOP853, then the attitude seen from O,
``R_O = R_z(w t)^T R_I``. The frames coincide at t = 0.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tsrsim.core.external_forces import ExternalForces, OrbitalForces, OrbitSettings

W = 0.001033  # orbital rate, rad/s
INERTIA = np.array([1.0, 2.0, 3.0])  # principal inertia, kg m^2 (asymmetric)
SPIN = math.radians(1.15)  # body rate relative to O at t = 0, rad/s
T_ORBIT = 2.0 * math.pi / W
DT = 0.5  # s, RK4 (12,166 steps per orbit)
# Attitude-angle tolerance after one orbit. Measured with the rotating-frame torque: 2e-10 to
# 2e-9 rad at DT = 0.5 s, 2e-10 to 4e-8 rad at 1 s (RK4 truncation; the reference is good to
# ~1e-10); without it: 30 to 180 deg. 1e-7 rad is 50x the truncation at DT.
TOL_RAD = 1e-7

AXES = {
    "x": (1.0, 0.0, 0.0),
    "y": (0.0, 1.0, 0.0),
    "z": (0.0, 0.0, 1.0),
    "generic": (0.48, -0.6, 0.64),
}
IDENTITY = (1.0, 0.0, 0.0, 0.0)
Q_GENERIC = tuple(np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2]))


def _body_xml(dt):
    return f"""
<mujoco model="tumbler">
  <option timestep="{dt}" gravity="0 0 0" integrator="RK4"/>
  <worldbody>
    <body name="tumbler">
      <freejoint name="tumbler_free"/>
      <inertial pos="0 0 0" mass="1" diaginertia="{INERTIA[0]} {INERTIA[1]} {INERTIA[2]}"/>
      <geom type="box" size="0.1 0.2 0.3" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>"""


def _mujoco_attitude(omega_rel_b, t_end, dt, q0=IDENTITY, settings=None, disabled=()):
    """Quaternion (body -> O) after ``t_end`` of the body released at attitude ``q0`` with
    angular velocity ``omega_rel_b`` relative to O (body axes), under the orbital forcing."""
    m = mujoco.MjModel.from_xml_string(_body_xml(dt))
    d = mujoco.MjData(m)
    d.qpos[3:7] = q0
    d.qvel[3:6] = omega_rel_b  # a free joint's angular velocity is in body axes
    orbital = OrbitalForces(m, d, settings or OrbitSettings("hill", W), disabled_bodies=disabled)
    with ExternalForces(m, d, orbital):
        mujoco.mj_step(m, d, int(round(t_end / dt)))
    return d.qpos[3:7].copy(), d.time


# --- independent inertial reference (numpy + scipy only) --------------------------------

def _qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _qmat(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _inertial_rhs(t, s, gravity_gradient):
    """Euler's equations and quaternion kinematics in an inertial frame (scalar arithmetic:
    the integration over one orbit takes ~1e5 evaluations)."""
    qw, qx, qy, qz, p, q, r = s  # q: body -> inertial; (p, q, r): inertial rate, body axes
    i1, i2, i3 = INERTIA
    t1 = t2 = t3 = 0.0
    if gravity_gradient:
        cr, sr = math.cos(W * t), math.sin(W * t)  # radial direction R_z(w t) ex, inertial axes
        n = qw * qw + qx * qx + qy * qy + qz * qz
        # c = R^T (cr, sr, 0) with R the (normalised) quaternion's matrix
        c1 = ((1 - 2 * (qy * qy + qz * qz) / n) * cr + 2 * (qx * qy + qw * qz) / n * sr)
        c2 = (2 * (qx * qy - qw * qz) / n * cr + (1 - 2 * (qx * qx + qz * qz) / n) * sr)
        c3 = (2 * (qx * qz + qw * qy) / n * cr + 2 * (qy * qz - qw * qx) / n * sr)
        k = 3.0 * W * W
        t1, t2, t3 = k * (i3 - i2) * c2 * c3, k * (i1 - i3) * c3 * c1, k * (i2 - i1) * c1 * c2
    return (0.5 * (-qx * p - qy * q - qz * r), 0.5 * (qw * p + qy * r - qz * q),
            0.5 * (qw * q - qx * r + qz * p), 0.5 * (qw * r + qx * q - qy * p),
            (t1 - (i3 - i2) * q * r) / i1, (t2 - (i1 - i3) * r * p) / i2, (t3 - (i2 - i1) * p * q) / i3)


def _reference_attitude(omega_rel_b, t_end, q0=IDENTITY, gravity_gradient=True):
    """Rotation body -> O at ``t_end`` from the inertial integration (N and O coincide at 0)."""
    # The inertial rate is the rate relative to O plus O's rate w ez, in body axes.
    om0 = np.asarray(omega_rel_b, float) + _qmat(np.asarray(q0)).T @ np.array([0.0, 0.0, W])
    s0 = np.concatenate([q0, om0])
    sol = solve_ivp(_inertial_rhs, (0.0, t_end), s0, method="DOP853", rtol=1e-12, atol=1e-13,
                    args=(gravity_gradient,))
    assert sol.success
    a = W * t_end
    rz = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return rz.T @ _qmat(sol.y[:4, -1])


def _angle(r1, r2):
    """Rotation angle between two attitudes, rad."""
    r = r1.T @ r2
    sin_axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0
    return math.atan2(np.linalg.norm(sin_axis), (np.trace(r) - 1.0) / 2.0)  # exact near 0 too


def _attitude_error(axis, t_end, dt=DT, q0=IDENTITY, settings=None):
    omega = SPIN * np.asarray(AXES[axis])
    q, t = _mujoco_attitude(omega, t_end, dt, q0, settings)
    return _angle(_qmat(q), _reference_attitude(omega, t, q0))


# --- tests ------------------------------------------------------------------------------

@pytest.mark.parametrize("axis", list(AXES))
def test_tumbling_body_matches_inertial_integration_over_one_orbit(axis):
    """Spin about each principal axis and a generic one, gravity gradient on, one orbit."""
    t_end = round(T_ORBIT / DT) * DT
    err = _attitude_error(axis, t_end)
    assert err < TOL_RAD, f"{axis}: attitude {math.degrees(err):.3g} deg off the inertial solution"


def test_generic_attitude_and_exact_model():
    """A generic initial attitude, in both orbit models (at the origin ``exact`` has the
    same gravity gradient, mu / R0^3 = w^2, and the same frame)."""
    t_end = round(T_ORBIT / DT) * DT
    for model in ("hill", "exact"):
        err = _attitude_error("generic", t_end, q0=Q_GENERIC, settings=OrbitSettings(model, W))
        assert err < TOL_RAD, f"{model}: attitude {math.degrees(err):.3g} deg off the inertial solution"


def test_attitude_error_is_rk4_truncation():
    """The remaining difference is the integrator's: halving the step divides it by ~16
    (a missing or wrong torque would leave a step-independent error)."""
    t_end = 2000.0
    e1 = _attitude_error("generic", t_end, dt=1.6)
    e2 = _attitude_error("generic", t_end, dt=0.8)
    assert 12.0 < e1 / e2 < 20.0, (e1, e2)


def test_in_plane_spin_short_horizon():
    """The issue's case: 1.15 deg/s about an in-plane axis, 600 s (without the rotating-frame
    torque this body is 42 deg off)."""
    assert _attitude_error("x", 600.0) < TOL_RAD


def test_rotating_frame_torque_equals_fictitious_forces_on_point_masses():
    """The torque the orbital forcing applies beyond the gravity gradient equals the torque
    about the CoM of the Coriolis and centrifugal forces, -2 m w ez x v_rel + m w^2 (x, y, 0),
    on point masses with the body's inertia (an independent computation)."""
    m = mujoco.MjModel.from_xml_string(_body_xml(1.0))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(7)
    # Point masses at +-a_k along each body axis k (mass mu_k each) give
    # I = diag(s_y + s_z, s_x + s_z, s_x + s_y) with s_k = 2 mu_k a_k^2.
    s = np.array([INERTIA[1] + INERTIA[2] - INERTIA[0], INERTIA[0] + INERTIA[2] - INERTIA[1],
                  INERTIA[0] + INERTIA[1] - INERTIA[2]]) / 2.0
    points, masses = [], []
    for k in range(3):
        for sgn in (1.0, -1.0):
            e = np.zeros(3)
            e[k] = sgn * 0.5
            points.append(e)
            masses.append(s[k] / (2.0 * 0.25))
    for _ in range(5):
        q = rng.normal(size=4)
        d.qpos[:] = np.concatenate([rng.normal(size=3), q / np.linalg.norm(q)])
        d.qvel[:] = rng.normal(scale=0.05, size=6)
        mujoco.mj_forward(m, d)
        with_gg, without = (np.zeros((m.nbody, 6)) for _ in range(2))
        OrbitalForces(m, d, OrbitSettings("hill", W, gravity_gradient_torque=True)).add_to(with_gg)
        OrbitalForces(m, d, OrbitSettings("hill", W, gravity_gradient_torque=False)).add_to(without)
        rmat = d.xmat[1].reshape(3, 3)
        omega_o = rmat @ d.qvel[3:6]  # angular velocity relative to O, O axes
        want = np.zeros(3)
        for p_b, mu in zip(points, masses):
            rho = rmat @ p_b
            v_rel = np.cross(omega_o, rho)  # the CoM's own velocity gives no torque about it
            f = -2.0 * mu * W * np.cross([0.0, 0.0, 1.0], v_rel) + mu * W**2 * np.array([rho[0], rho[1], 0.0])
            want += np.cross(rho, f)
        assert np.abs(want).max() > 1e-6  # not trivially zero
        np.testing.assert_allclose(without[1, 3:], want, rtol=0, atol=1e-12 * np.abs(want).max())
        # The gravity-gradient torque is the tidal part alone, unchanged by the new term.
        c = rmat.T @ np.array([1.0, 0.0, 0.0])
        gg = rmat @ (3.0 * W**2 * np.cross(c, INERTIA * c))
        np.testing.assert_allclose(with_gg[1, 3:] - without[1, 3:], gg, rtol=0, atol=1e-12 * np.abs(gg).max())


def test_rotating_frame_torque_vanishes_for_planar_spin():
    """Spin about the orbit normal along a principal axis (every bundled planar scenario): the
    term is exactly zero, so the body's torque is the gravity gradient's alone."""
    m = mujoco.MjModel.from_xml_string(_body_xml(1.0))
    d = mujoco.MjData(m)
    a = 0.7
    d.qpos[:] = (3.0, -2.0, 0.0, math.cos(a / 2), 0.0, 0.0, math.sin(a / 2))
    d.qvel[:] = (0.01, -0.02, 0.0, 0.0, 0.0, 0.35)
    mujoco.mj_forward(m, d)
    out = np.zeros((m.nbody, 6))
    OrbitalForces(m, d, OrbitSettings("hill", W, gravity_gradient_torque=False)).add_to(out)
    assert not out[1, 3:].any(), out[1, 3:]


def test_disabled_body_keeps_its_rate_relative_to_the_frame():
    """A body with its orbital forcing off (the chapter's target) moves as if O were inertial:
    no rotating-frame torque either, so a tumble relative to O is the torque-free one."""
    omega = SPIN * np.asarray(AXES["generic"])
    t_end = 600.0
    q, _ = _mujoco_attitude(omega, t_end, DT, disabled=("tumbler",))
    # Torque-free motion with omega as the inertial rate: the reference at w -> 0.
    s0 = np.concatenate([[1.0, 0.0, 0.0, 0.0], omega])
    sol = solve_ivp(lambda t, s: np.concatenate([0.5 * _qmul(s[:4], np.concatenate([[0.0], s[4:]])),
                                                 -np.cross(s[4:], INERTIA * s[4:]) / INERTIA]),
                    (0.0, t_end), s0, method="DOP853", rtol=1e-12, atol=1e-13)
    assert _angle(_qmat(q), _qmat(sol.y[:4, -1])) < TOL_RAD


@pytest.mark.parametrize("scenario", ["detumble", "vbar_capture"])
def test_rotating_frame_torque_is_zero_in_the_bundled_planar_models(scenario):
    """Every body with orbital forcing in the bundled models turns about the orbit normal
    along a principal axis (hinges about z): at random joint rates the term is exactly zero
    on every body, so their runs are unchanged (bit-identical)."""
    from tsrsim.scenario import load_scenario
    from tsrsim.core.loop import Simulation

    sim = Simulation(load_scenario(scenario, ["orbit.enabled=true"]))
    m, d = sim.model, sim.data
    disabled = tuple(m.body(b).name for b in range(1, m.nbody) if not sim.orbital.enabled[b])
    settings = OrbitSettings(sim.orbital.settings.model, sim.orbital.settings.rate_rad_s,
                             gravity_gradient_torque=False)
    sim.system.reset()
    rng = np.random.default_rng(5)
    for _ in range(5):
        d.qvel[:] = rng.normal(scale=0.3, size=m.nv)
        mujoco.mj_forward(m, d)
        out = np.zeros((m.nbody, 6))
        OrbitalForces(m, d, settings, disabled_bodies=disabled).add_to(out)
        moving = sim.orbital.enabled & (np.abs(d.cvel[:, 2]) > 1e-3)
        assert moving.sum() >= 3  # bodies with forcing do turn
        assert not out[:, 3:].any(), np.abs(out[:, 3:]).max()
