"""Orbital forcing against closed-form and independent results (docs/model/frames-and-orbit.md, docs/model/README.md)."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tsrsim.core.external_forces import ExternalForces, OrbitalForces, OrbitSettings

W = 0.001033


def _free_body_model(dt, integrator, inertia=(1e-3, 1e-3, 1e-3)):
    spec = mujoco.MjSpec()
    spec.option.gravity = [0, 0, 0]
    spec.option.timestep = dt
    spec.option.integrator = integrator
    body = spec.worldbody.add_body(name="probe")
    body.add_freejoint(name="probe_free")
    body.mass = 1.0
    body.inertia = list(inertia)
    body.explicitinertial = True
    body.add_geom(name="probe_geom", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0], contype=0, conaffinity=0)
    return spec.compile()


def cw_solution(t, r0, v0, w=W):
    """Closed-form Clohessy-Wiltshire solution (x radial, y along-track, z normal)."""
    x0, y0, z0 = r0
    u0, v0_, w0 = v0
    s, c = math.sin(w * t), math.cos(w * t)
    x = (4 - 3 * c) * x0 + s / w * u0 + 2 / w * (1 - c) * v0_
    y = 6 * (s - w * t) * x0 + y0 - 2 / w * (1 - c) * u0 + (4 * s - 3 * w * t) / w * v0_
    z = z0 * c + w0 / w * s
    return np.array([x, y, z])


def _simulate(dt, integrator, r0, v0, t_end, model_name="hill"):
    m = _free_body_model(dt, integrator)
    d = mujoco.MjData(m)
    d.qpos[:3] = r0
    d.qvel[:3] = v0
    orb = OrbitalForces(m, d, OrbitSettings(model_name, W))
    with ExternalForces(m, d, orb):
        mujoco.mj_step(m, d, int(round(t_end / dt)))
    return d.qpos[:3].copy()


R0 = np.array([10.0, 5.0, 3.0])
V0 = np.array([0.01, -2 * W * 10.0 + 0.005, -0.002])
T_ORBIT = 2 * math.pi / W


@pytest.mark.parametrize(
    "integrator, dt, tol_m",
    [
        # RK4 with the forces evaluated at every stage: 4th order; 1e-6 m after one orbit.
        (mujoco.mjtIntegrator.mjINT_RK4, 10.0, 1e-6),
        # Semi-implicit Euler: first order; the bound scales with dt (measured ~0.2 m at 1 s).
        (mujoco.mjtIntegrator.mjINT_EULER, 1.0, 1.0),
    ],
    ids=["RK4", "Euler"],
)
def test_free_point_mass_matches_cw_over_one_orbit(integrator, dt, tol_m):
    t_end = round(T_ORBIT / dt) * dt
    got = _simulate(dt, integrator, R0, V0, t_end)
    ref = cw_solution(t_end, R0, V0)
    assert np.linalg.norm(got - ref) < tol_m


def test_rk4_is_fourth_order():
    """Halving dt cuts the RK4 error by ~16 (callback forces evaluated at every stage)."""
    t_end = 2000.0
    ref = cw_solution(t_end, R0, V0)
    e1 = np.linalg.norm(_simulate(40.0, mujoco.mjtIntegrator.mjINT_RK4, R0, V0, t_end) - ref)
    e2 = np.linalg.norm(_simulate(20.0, mujoco.mjtIntegrator.mjINT_RK4, R0, V0, t_end) - ref)
    assert 12.0 < e1 / e2 < 20.0


def _accel(model_name, r, v):
    m = _free_body_model(1.0, mujoco.mjtIntegrator.mjINT_RK4)
    d = mujoco.MjData(m)
    d.qpos[:3] = r
    d.qvel[:3] = v
    orb = OrbitalForces(m, d, OrbitSettings(model_name, W))
    with ExternalForces(m, d, orb):
        mujoco.mj_forward(m, d)
    return d.qacc[:3].copy()


def test_exact_approaches_hill_as_offsets_shrink():
    """The difference is second order in |r|/R0: relative error ~ |r|/R0 (R0 ~ 7.2e6 m)."""
    direction = np.array([0.6, 0.7, 0.39])
    v = np.array([0.01, -0.02, 0.003])
    rel = []
    for scale in (1e4, 1e3, 1e2):
        r = scale * direction / np.linalg.norm(direction)
        a_h, a_e = _accel("hill", r, v), _accel("exact", r, v)
        tidal = np.linalg.norm(a_h - _accel("hill", np.zeros(3), v))
        rel.append(np.linalg.norm(a_e - a_h) / tidal)
    R0_orbit = OrbitSettings("exact", W).radius_m
    assert rel[0] < 10 * 1e4 / R0_orbit
    assert rel[1] < rel[0] / 5 and rel[2] < rel[1] / 5


def test_gravity_gradient_torque_equals_dumbbell_of_point_masses():
    """A rigid body's gg torque equals the torque of the Hill tidal field on point masses
    with the same inertia (an independent computation)."""
    # Dumbbell along body x: two 0.5 kg masses at +-1 m give I = diag(0, 1, 1) (+eps).
    eps = 1e-6
    angle = 0.4  # rad about z
    quat = (math.cos(angle / 2), 0, 0, math.sin(angle / 2))
    m = _free_body_model(1.0, mujoco.mjtIntegrator.mjINT_RK4, inertia=(eps, 1.0 + eps, 1.0 + eps))
    d = mujoco.MjData(m)
    d.qpos[3:7] = quat
    orb = OrbitalForces(m, d, OrbitSettings("hill", W))
    mujoco.mj_forward(m, d)
    out = np.zeros((m.nbody, 6))
    orb.add_to(out)
    axis = np.array([math.cos(angle), math.sin(angle), 0.0])
    torque = np.zeros(3)
    for sgn in (1, -1):
        p = sgn * axis
        f = 0.5 * np.array([3 * W**2 * p[0], 0.0, -(W**2) * p[2]])
        torque += np.cross(p, f)
    np.testing.assert_allclose(out[1, 3:], torque, atol=1e-9 * W**2)
    assert abs(torque[2]) > 1e-7  # the check is not trivially zero


def test_disabled_body_gets_no_force():
    """No force, no gravity-gradient and no rotating-frame torque (tumbling, asymmetric)."""
    m = _free_body_model(1.0, mujoco.mjtIntegrator.mjINT_RK4, inertia=(1.0, 2.0, 3.0))
    d = mujoco.MjData(m)
    d.qpos[:3] = (100.0, 0, 0)
    d.qpos[3:7] = (0.8, 0.2, 0.4, 0.4)
    d.qvel[3:6] = (0.02, -0.01, 0.015)
    mujoco.mj_forward(m, d)
    enabled = np.zeros((m.nbody, 6))
    OrbitalForces(m, d, OrbitSettings("hill", W, gravity_gradient_torque=False)).add_to(enabled)
    assert np.abs(enabled[1, 3:]).min() > 1e-6  # the same body with forcing on gets a torque
    orb = OrbitalForces(m, d, OrbitSettings("hill", W), disabled_bodies=("probe",))
    out = np.zeros((m.nbody, 6))
    orb.add_to(out)
    assert not out.any()
    with pytest.raises(ValueError, match="no body named 'nope'"):
        OrbitalForces(m, d, OrbitSettings("hill", W), disabled_bodies=("nope",))


def test_native_and_python_callbacks_agree_exactly():
    """A tumbling asymmetric body: forces, gravity-gradient and rotating-frame torques."""
    m = _free_body_model(10.0, mujoco.mjtIntegrator.mjINT_RK4, inertia=(1.0, 2.0, 3.0))
    out = []
    for native in (True, False):
        d = mujoco.MjData(m)
        d.qpos[:3], d.qvel[:3] = R0, V0
        d.qvel[3:6] = (0.02, -0.01, 0.015)
        with ExternalForces(m, d, OrbitalForces(m, d, OrbitSettings("hill", W)), native=native):
            mujoco.mj_step(m, d, 100)
        out.append(np.concatenate([d.qpos, d.qvel]))
    np.testing.assert_array_equal(out[0], out[1])


def test_external_loads_are_applied_with_orbital_forces():
    """A constant load in ExternalForces.loads adds F/m to the CW acceleration."""
    m = _free_body_model(1.0, mujoco.mjtIntegrator.mjINT_RK4)
    d = mujoco.MjData(m)
    d.qpos[:3] = (10.0, 0.0, 0.0)
    ext = ExternalForces(m, d, OrbitalForces(m, d, OrbitSettings("hill", W)))
    ext.loads[1, :3] = (0.0, 2.0, 0.0)
    with ext:
        mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qacc[:3], (3 * W**2 * 10.0, 2.0, 0.0), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("scenario", ["detumble", "vbar_capture"])
def test_subtree_projection_equals_mj_applyFT_per_body(scenario):
    """The native callback's O(n) projection of the body wrenches (orbital forcing, on every
    body of the 20-segment tether too) gives the generalized forces of one mj_applyFT per
    body (what MuJoCo does with xfrc_applied), at random states, to 1e-12 of their scale."""
    from tsrsim.scenario import load_scenario
    from tsrsim.core.loop import Simulation

    sim = Simulation(load_scenario(scenario, ["orbit.enabled=true"]))
    m, d = sim.model, sim.data
    rng = np.random.default_rng(3)
    sim.system.reset()
    q0 = d.qpos.copy()
    for _ in range(5):
        d.qpos[:] = q0
        d.qvel[:] = rng.normal(scale=0.2, size=m.nv)
        mujoco.mj_normalizeQuat(m, d.qpos)
        ext = ExternalForces(m, d, sim.orbital)
        ext.loads[1:] = rng.normal(size=(m.nbody - 1, 6))  # and arbitrary held loads
        mujoco.mj_forward(m, d)
        base = d.qfrc_passive.copy()
        with ext:
            mujoco.mj_forward(m, d)
        got = d.qfrc_passive - base
        want = np.zeros(m.nv)
        for b in range(1, m.nbody):
            mujoco.mj_applyFT(m, d, ext.wrench[b, :3], ext.wrench[b, 3:], d.xipos[b], b, want)
        assert np.abs(want).max() > 0.1
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
        assert not d.xfrc_applied.any()
