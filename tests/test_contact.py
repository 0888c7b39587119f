"""Contact models against closed-form and independent results (docs/model/contact.md, docs/model/README.md).

Small MjSpec scenes, zero gravity, no orbital forcing: a fixed target body carrying the
handle cylinder (r_t = 0.05 m, half-length 0.15 m, axis z, through target point
(0.08, -1)), a finger-link capsule (r_g = 0.02 m) on a slide joint along y (or free), and
a palm box whose +y face is the front plane.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.optimize import lsq_linear

from tsrsim.systems.tsr.contact import (
    MIN_IMPEDANCE, TSR_PLACES, AnalyticContact, ContactPlace, MujocoContact, PlaneFace,
    add_mujoco_pairs, closest_points_segments, contact_mass, disable_mujoco_pairs,
    mujoco_contact_params,
)
from tsrsim.core.external_forces import ExternalForces, OrbitalForces, OrbitSettings

K_G = 500.0          # N/m, docs/model/parameters.md
R_T, HL_T = 0.05, 0.15
R_G, HL_G = 0.02, 0.10
HANDLE_XY = np.array([0.08, -1.0])
M_FINGER = 0.5       # kg
LINK = ContactPlace("a0a1", "a0a1_geom")
PALM = ContactPlace("front_plane", "front_plane", PlaneFace((0.0, 1.0, 0.0)))
PALM_HALF = (0.1, 0.01, 0.2)  # box half-sizes: x, thickness (y), z


def _scene(*, link_y=None, link_z=0.05, link_tilt=0.3, joint="slide", com_offset=(0.03, 0.01, 0.0),
           palm_y=None, palm_euler=(0.0, 0.0, 0.0), palm_x=0.0, dt=1e-3,
           integrator=mujoco.mjtIntegrator.mjINT_RK4, joint_damping=0.0):
    """The spec of the test scene (compile it yourself). None: that body is absent.

    link_y: height of the capsule axis above the handle axis (contact at < r_t + r_g);
    the capsule axis is (cos a, 0, sin a), a = link_tilt, perpendicular to the common
    normal y. palm_y: height of the palm's +y face above the handle axis.
    """
    spec = mujoco.MjSpec()
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.timestep = dt
    spec.option.integrator = integrator
    target = spec.worldbody.add_body(name="target")
    target.mass = 500.0
    target.inertia = [40.0, 40.0, 40.0]
    target.explicitinertial = True
    target.add_geom(name="handle", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[R_T, HL_T, 0],
                    pos=[HANDLE_XY[0], HANDLE_XY[1], 0.0], mass=0)
    if link_y is not None:
        link_pos = np.array([HANDLE_XY[0], HANDLE_XY[1] + link_y, link_z])
        geom_pos = [0.0, 0.0, 0.0]
        if joint == "chain":  # a 20 kg gripper on a slide, the finger on a sprung hinge 0.1 m away
            gripper = spec.worldbody.add_body(name="gripper", pos=link_pos - [0.25, 0.0, 0.0])
            gripper.mass, gripper.inertia, gripper.explicitinertial = 20.0, [0.3, 0.3, 0.3], True
            gripper.add_joint(name="gripper_y", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0], damping=joint_damping)
            finger = gripper.add_body(name="finger", pos=[0.15, 0.0, 0.0])
            finger.add_joint(name="finger_hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                             stiffness=[10.0], damping=[0.5])
            geom_pos = [0.1, 0.0, 0.0]
        else:
            finger = spec.worldbody.add_body(name="finger", pos=link_pos)
        finger.mass = M_FINGER
        finger.inertia = [1e-3, 2e-3, 3e-3]
        finger.ipos = list(np.add(com_offset, geom_pos))
        finger.explicitinertial = True
        if joint == "slide":
            finger.add_joint(name="finger_y", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0], damping=joint_damping)
        elif joint == "free":
            finger.add_freejoint(name="finger_free")
        # capsule local z along (cos a, 0, sin a): rotate +z about +y by (pi/2 - a)
        q = np.zeros(4)
        mujoco.mju_axisAngle2Quat(q, np.array([0.0, 1.0, 0.0]), math.pi / 2 - link_tilt)
        finger.add_geom(name="a0a1_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[R_G, HL_G, 0], quat=q,
                        pos=geom_pos, mass=0)
        finger.add_site(name="capture_centre", pos=[0.04, 0.1, 0.0])
    if palm_y is not None:
        palm = spec.worldbody.add_body(name="palm", pos=[HANDLE_XY[0] + palm_x, HANDLE_XY[1] - palm_y, 0.0],
                                       euler=list(palm_euler))
        palm.mass, palm.inertia, palm.explicitinertial = 2.0, [0.01, 0.01, 0.01], True
        palm.ipos = [0.02, -0.05, 0.01]
        palm.add_joint(name="palm_y", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0], damping=joint_damping)
        # the +y face is the front plane: box centre half a thickness below it
        palm.add_geom(name="front_plane", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(PALM_HALF),
                      pos=[0.0, -PALM_HALF[1], 0.0], mass=0)
        palm.add_site(name="palm_centre", pos=[0.0, 0.0, 0.0])
    return spec


def _compiled(spec, analytic=True):
    places = [p for p in (LINK, PALM) if spec.geom(p.geom) is not None]
    if analytic:
        disable_mujoco_pairs(spec, places, "handle")
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d, places


def _body(m, name):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)


# ---------------------------------------------------------------------------------------
# Segment-segment closest points

def _reference_distance(p0, p1, q0, q1):
    """Bounded least squares min |p0 + s (p1-p0) - q0 - t (q1-q0)|, s, t in [0, 1] (BVLS)."""
    A = np.column_stack([p1 - p0, -(q1 - q0)])
    res = lsq_linear(A, q0 - p0, bounds=(0.0, 1.0), method="bvls", tol=1e-15)
    return float(np.linalg.norm(A @ res.x - (q0 - p0)))


def _segment_cases():
    rng = np.random.default_rng(20240601)
    cases = []
    for _ in range(300):  # general position
        cases.append(tuple(rng.normal(size=(4, 3))))
    for _ in range(60):   # exactly parallel (same or opposite direction), overlapping or not
        p0, u = rng.normal(size=3), rng.normal(size=3)
        q0 = p0 + rng.normal(size=3) * 0.3 + u * rng.uniform(-2, 2)
        cases.append((p0, p0 + u, q0, q0 + u * rng.choice([-1.7, -0.4, 0.6, 2.5])))
    for _ in range(60):   # crossing: both pass through one point
        x, u, v = rng.normal(size=(3, 3))
        a, b = rng.uniform(0.05, 0.95, size=2)
        cases.append((x - a * u, x + (1 - a) * u, x - b * v, x + (1 - b) * v))
    for _ in range(30):   # collinear
        p0, u = rng.normal(size=3), rng.normal(size=3)
        s0, s1 = rng.uniform(-2, 3, size=2)
        cases.append((p0, p0 + u, p0 + s0 * u, p0 + s1 * u))
    for _ in range(20):   # degenerate: a point against a segment, a point against a point
        p0, q0, q1 = rng.normal(size=(3, 3))
        cases.append((p0, p0.copy(), q0, q1))
        cases.append((q0, q1, p0, p0.copy()))
    cases.append((np.zeros(3), np.zeros(3), np.ones(3), np.ones(3)))
    # the contact geometry itself: a link perpendicular to the handle, near its end
    cases.append((np.array([-0.1, 0.068, 0.14]), np.array([0.1, 0.068, 0.16]),
                  np.array([0.0, 0.0, -0.15]), np.array([0.0, 0.0, 0.15])))
    return cases


def test_segment_closest_points_match_bounded_least_squares():
    worst = 0.0
    for p0, p1, q0, q1 in _segment_cases():
        pp, pq, s, t, dist = closest_points_segments(p0, p1, q0, q1)
        assert 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0
        np.testing.assert_allclose(pp, p0 + s * (p1 - p0), rtol=0, atol=1e-15)
        np.testing.assert_allclose(pq, q0 + t * (q1 - q0), rtol=0, atol=1e-15)
        assert dist == pytest.approx(np.linalg.norm(pq - pp), abs=1e-15)
        ref = _reference_distance(p0, p1, q0, q1)
        scale = max(1.0, np.linalg.norm(p1 - p0), np.linalg.norm(q1 - q0), ref)
        worst = max(worst, abs(dist - ref) / scale)
        assert abs(dist - ref) <= 1e-9 * scale, (p0, p1, q0, q1, dist, ref)
    print(f"segment closest points: worst |d - d_ref| / scale = {worst:.2e}")


def test_segment_closest_points_against_sampling():
    """An independent brute-force check: no sampled pair is closer than the result."""
    rng = np.random.default_rng(7)
    grid = np.linspace(0.0, 1.0, 401)
    for _ in range(25):
        p0, p1, q0, q1 = rng.normal(size=(4, 3))
        dist = closest_points_segments(p0, p1, q0, q1)[4]
        P = p0 + grid[:, None] * (p1 - p0)
        Q = q0 + grid[:, None] * (q1 - q0)
        sampled = np.sqrt(((P[:, None, :] - Q[None, :, :]) ** 2).sum(-1)).min()
        assert dist <= sampled + 1e-12
        assert sampled - dist < 1e-4  # the grid (step 1/400) gets close to the optimum


def test_parallel_overlap_returns_its_middle():
    pp, pq, s, t, dist = closest_points_segments([0, 0, 0], [1, 0, 0], [0.2, 1, 0], [2, 1, 0])
    np.testing.assert_allclose(pp, [0.6, 0, 0], atol=1e-15)
    np.testing.assert_allclose(pq, [0.6, 1, 0], atol=1e-15)
    assert dist == pytest.approx(1.0, abs=1e-15)


# ---------------------------------------------------------------------------------------
# Analytic model: static press

def _torque(point, com, force):
    return np.cross(np.asarray(point) - np.asarray(com), force)


def test_analytic_static_press_capsule():
    delta = -0.002
    m, d, places = _compiled(_scene(link_y=R_T + R_G + delta))
    contact = AnalyticContact(m, d, places, "handle", k_g=K_G, reference_site="capture_centre")
    rep = contact.report(m, d)
    i = rep.index("a0a1")
    # independent expectation: the common normal is -y (link above, handle below)
    n = np.array([0.0, -1.0, 0.0])
    F = K_G * abs(delta) * n
    point = np.array([HANDLE_XY[0], HANDLE_XY[1] + R_T + 0.5 * delta, 0.05])  # midway between surfaces
    assert rep.active[i]
    assert rep.penetration[i] == pytest.approx(-delta, rel=1e-12)
    assert contact.delta[0] == pytest.approx(delta, rel=1e-9)
    np.testing.assert_allclose(rep.force_O[i], F, rtol=0, atol=1e-9 * np.linalg.norm(F))
    np.testing.assert_allclose(rep.point_O[i], point, rtol=0, atol=1e-12)

    loads = np.zeros((m.nbody, 6))
    loads[:, 0] = 7.0  # someone else's load, kept
    contact.apply(loads)
    contact.apply(loads)  # re-applying replaces, does not accumulate
    bt, bf = _body(m, "target"), _body(m, "finger")
    np.testing.assert_allclose(loads[bt, :3] - [7, 0, 0], F, atol=1e-12)
    np.testing.assert_allclose(loads[bf, :3] - [7, 0, 0], -F, atol=1e-12)  # eq. 9.24
    np.testing.assert_allclose(loads[bt, 3:], _torque(point, d.xipos[bt], F), atol=1e-12)   # eq. 9.26
    np.testing.assert_allclose(loads[bf, 3:], _torque(point, d.xipos[bf], -F), atol=1e-12)  # eq. 9.25
    assert np.linalg.norm(loads[bf, 3:]) > 1e-3  # the CoM offset makes the torque non-trivial
    # total angular momentum balance about the origin
    total = (np.cross(d.xipos[bt], F) + loads[bt, 3:]) + (np.cross(d.xipos[bf], -F) + loads[bf, 3:])
    np.testing.assert_allclose(total, 0.0, atol=1e-12)
    # the wrench about the capture centre site
    c = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "capture_centre")]
    Mz = np.cross(point - c, F)[2]
    np.testing.assert_allclose(rep.wrench_O[i], [F[0], F[1], Mz], atol=1e-12)


def test_analytic_no_contact_when_apart():
    m, d, places = _compiled(_scene(link_y=R_T + R_G + 0.01))
    contact = AnalyticContact(m, d, places, "handle", k_g=K_G)
    rep = contact.report(m, d)
    assert not rep.active.any() and not rep.force_O.any() and not rep.penetration.any()
    assert contact.delta[0] == pytest.approx(0.01, rel=1e-9)


def test_analytic_front_plane():
    delta = -0.002
    m, d, places = _compiled(_scene(palm_y=R_T + delta))
    contact = AnalyticContact(m, d, places, "handle", k_g=K_G, reference_site="palm_centre")
    rep = contact.report(m, d)
    i = rep.index("front_plane")
    F = K_G * abs(delta) * np.array([0.0, 1.0, 0.0])  # along the plane's outward normal
    assert rep.active[i]
    np.testing.assert_allclose(rep.force_O[i], F, atol=1e-12)
    # handle parallel to the face: loaded at the middle of the line contact
    np.testing.assert_allclose(rep.point_O[i], [HANDLE_XY[0], HANDLE_XY[1] - R_T - 0.5 * delta, 0.0], atol=1e-12)

    # the handle beside the face by more than its radius: no contact, however deep the
    # infinite plane would be
    m, d, places = _compiled(_scene(palm_y=R_T + delta, palm_x=PALM_HALF[0] + R_T + 0.01))
    contact = AnalyticContact(m, d, places, "handle", k_g=K_G)
    assert not contact.report(m, d).active.any()
    assert np.isnan(contact.delta[0])


def test_analytic_front_plane_edge_and_side_wall():
    """Beside the face, within r_t, the palm block's rounded edge and side wall touch the
    handle: delta = distance from the axis to the block - r_t, n from the block to the axis.
    A lateral approach below the face level ramps up from zero (no switch-on at depth)."""
    # in front of the face level, 10 mm beside its edge: the edge (a line) is the contact
    gap, beside = R_T - 0.002, 0.01
    m, d, places = _compiled(_scene(palm_y=gap, palm_x=PALM_HALF[0] + beside))
    rep = AnalyticContact(m, d, places, "handle", k_g=K_G).report(m, d)
    dist = math.hypot(beside, gap)
    n = np.array([-beside, gap, 0.0]) / dist  # from the edge to the axis (the palm is at +x)
    assert rep.active[0]
    assert rep.penetration[0] == pytest.approx(R_T - dist, rel=1e-12)
    np.testing.assert_allclose(rep.force_O[0], K_G * (R_T - dist) * n, atol=1e-12)
    # below the face level (inside the block's depth), beside its side wall: lateral push,
    # growing linearly from zero at one radius
    forces = []
    for beside in (R_T + 0.001, 0.04, 0.02, 0.001):
        m, d, places = _compiled(_scene(palm_y=-0.01, palm_x=PALM_HALF[0] + beside))
        rep = AnalyticContact(m, d, places, "handle", k_g=K_G).report(m, d)
        forces.append(rep.force_O[0].copy())
        if beside > R_T:
            assert not rep.active[0]
        else:
            np.testing.assert_allclose(rep.force_O[0], [-K_G * (R_T - beside), 0.0, 0.0], atol=1e-12)
    assert forces[0][0] == 0.0 and forces[1][0] > -6.0  # no jump on arrival


def test_analytic_front_plane_tilted():
    """A tilted face: the deepest end of the handle axis sets delta; force along the normal."""
    tilt = 0.05  # rad about x
    m, d, places = _compiled(_scene(palm_y=R_T - 0.001, palm_euler=(tilt, 0.0, 0.0)))
    contact = AnalyticContact(m, d, places, "handle", k_g=K_G)
    rep = contact.report(m, d)
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "front_plane")
    R, c = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]
    n = R[:, 1]
    ends = [np.array([HANDLE_XY[0], HANDLE_XY[1], z]) for z in (-HL_T, HL_T)]
    sd = [n @ (e - c) - PALM_HALF[1] for e in ends]  # signed distance of each end to the face
    pen = R_T - min(sd)
    assert rep.active[0]
    assert rep.penetration[0] == pytest.approx(pen, rel=1e-12)
    np.testing.assert_allclose(rep.force_O[0], K_G * pen * n, atol=1e-12)
    # the penetration profile's centroid: toward the deeper end, inside the axis
    deep = ends[int(np.argmin(sd))]
    assert np.linalg.norm(rep.point_O[0][2] - deep[2]) < HL_T


def test_analytic_damping_adds_and_never_pulls():
    delta, k_c, v = -0.002, 20.0, 0.03
    m, d, places = _compiled(_scene(link_y=R_T + R_G + delta))
    contact = AnalyticContact(m, d, places, "handle", k_g=K_G, k_c=k_c)
    d.qvel[0] = -v  # the link moves down, toward the handle: intrusion grows
    mujoco.mj_forward(m, d)
    rep = contact.report(m, d)
    assert contact.deltadot[0] == pytest.approx(-v, rel=1e-12)
    np.testing.assert_allclose(rep.force_O[0], [0.0, -(K_G * abs(delta) + k_c * v), 0.0], atol=1e-12)
    d.qvel[0] = +v  # receding: the damping subtracts
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(contact.report(m, d).force_O[0], [0.0, -(K_G * abs(delta) - k_c * v), 0.0], atol=1e-12)
    d.qvel[0] = 0.2  # receding fast: k_g |delta| - k_c deltadot < 0 -> clipped, never pulls
    mujoco.mj_forward(m, d)
    rep = contact.report(m, d)
    assert rep.active[0] and not rep.force_O.any()
    loads = np.zeros((m.nbody, 6))
    contact.apply(loads)
    assert not loads.any()


def test_all_seven_places_in_report_order():
    """The TSR list over a scene that has only some of its geoms is an error naming the geom."""
    m, d, _ = _compiled(_scene(link_y=0.1))
    with pytest.raises(ValueError, match="a1a2_geom"):
        AnalyticContact(m, d, TSR_PLACES, "handle")
    assert [p.name for p in TSR_PLACES] == ["a0a1", "a1a2", "b0b1", "b1b2", "c0c1", "c1c2", "front_plane"]


def test_passive_equals_held_loads_in_generalised_forces():
    """passive() (mj_applyFT into qfrc_passive) = J^T of the loads apply() writes."""
    m, d, places = _compiled(_scene(link_y=R_T + R_G - 0.002, joint="free", palm_y=R_T - 0.001))
    d.qvel[:] = np.random.default_rng(3).normal(size=m.nv) * 0.01
    mujoco.mj_forward(m, d)
    contact = AnalyticContact(m, d, places, "handle", k_g=K_G, k_c=5.0)
    d.qfrc_passive[:] = 0.0
    contact.passive(m, d)
    qfrc_stage = d.qfrc_passive.copy()
    d.xfrc_applied[:] = 0.0
    contact.apply(d.xfrc_applied)
    qfrc_held = np.zeros(m.nv)
    for b in range(1, m.nbody):
        mujoco.mj_applyFT(m, d, d.xfrc_applied[b, :3], d.xfrc_applied[b, 3:], d.xipos[b], b, qfrc_held)
    assert np.abs(qfrc_stage).max() > 0.1
    np.testing.assert_allclose(qfrc_stage, qfrc_held, rtol=0, atol=1e-13)


# ---------------------------------------------------------------------------------------
# Held loads vs per-stage evaluation

def _no_orbit(m, d):
    """ExternalForces with every body's orbital forcing off, so its callback (and loads) run."""
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, m.nbody)]
    return ExternalForces(m, d, OrbitalForces(m, d, OrbitSettings(), disabled_bodies=tuple(names)))


def _run(mode, m, d, contact, n):
    external = _no_orbit(m, d)
    if mode == "held":
        with external:
            contact.step_held(external.loads, n)
    else:  # per stage: the contact inside the passive callback, as the TSR system runs it
        external.contact = contact
        with external:
            mujoco.mj_step(m, d, n)


def test_held_and_per_stage_identical_in_static_press():
    delta = -0.002
    results = {}
    for mode in ("held", "stage"):
        m, d, places = _compiled(_scene(link_y=R_T + R_G + delta, com_offset=(0, 0, 0)))
        contact = AnalyticContact(m, d, places, "handle", k_g=K_G)
        d.qfrc_applied[0] = -K_G * abs(delta)  # presses down with exactly the contact force
        _run(mode, m, d, contact, 200)
        results[mode] = (d.qpos.copy(), d.qvel.copy())
    for mode, (q, v) in results.items():
        assert abs(q[0]) < 1e-12 and abs(v[0]) < 1e-12, mode
    np.testing.assert_allclose(results["held"][0], results["stage"][0], rtol=0, atol=1e-15)


def _impact(mode, dt, v0=0.1, gap=0.005, integrator=mujoco.mjtIntegrator.mjINT_RK4):
    """Elastic impact of the slide-jointed link on the handle: impulse / exact (2 m v0)."""
    m, d, places = _compiled(_scene(link_y=R_T + R_G + gap, com_offset=(0, 0, 0), dt=dt, integrator=integrator))
    contact = AnalyticContact(m, d, places, "handle", k_g=K_G)
    d.qvel[0] = -v0
    mujoco.mj_forward(m, d)
    t_contact = math.pi * math.sqrt(M_FINGER / K_G)
    n = int(round((2 * gap / v0 + t_contact) / dt))
    _run(mode, m, d, contact, n)
    mujoco.mj_forward(m, d)
    assert contact.delta[0] > 0 and d.qvel[0] > 0  # separated, moving away
    return M_FINGER * (d.qvel[0] + v0) / (2 * M_FINGER * v0)


@pytest.mark.parametrize("dt", [1e-3, 5e-3])
def test_held_vs_per_stage_impact_impulse(dt):
    held, stage = _impact("held", dt), _impact("stage", dt)
    print(f"dt={dt:g}: impulse/exact held {held:.6f}, per-stage {stage:.6f}, difference {held - stage:+.2e}")
    # per-stage RK4 resolves the contact (the kink at contact onset limits its order)
    assert abs(stage - 1.0) < (2e-4 if dt == 1e-3 else 3e-3)
    # held loads are a zero-order hold over each RK4 step: first order in dt (about 13 dt)
    assert 5.0 * dt < held - 1.0 < 15.0 * dt


# ---------------------------------------------------------------------------------------
# MuJoCo native contact

def test_contact_params_formula():
    solref, solimp = mujoco_contact_params(500.0, 3.0, 2.0, d=1e-4, n_points=2)
    scale = (1 - 1e-4) / (2 * 2.0)
    assert solref == pytest.approx([-500.0 * scale, -3.0 * scale], rel=1e-15)
    assert solimp[0] == solimp[1] == 1e-4
    with pytest.raises(ValueError, match="impedance"):
        mujoco_contact_params(500.0, 0.0, 1.0, d=0.0)


def _mujoco_scene(friction=0.0, cone=mujoco.mjtCone.mjCONE_PYRAMIDAL, disableflags=0, **kw):
    spec = _scene(**kw)
    spec.option.cone = cone
    spec.option.disableflags |= disableflags
    places = [p for p in (LINK, PALM) if spec.geom(p.geom) is not None]
    params = add_mujoco_pairs(spec, places, "handle", k_N_m=K_G, friction=friction)
    m = spec.compile()
    return m, mujoco.MjData(m), places, params


def _press_until_rest(m, d, body, force_y, steps=4000):
    d.xfrc_applied[:] = 0.0
    d.xfrc_applied[body, 1] = force_y
    mujoco.mj_step(m, d, steps)
    mujoco.mj_forward(m, d)
    assert np.abs(d.qvel).max() < 1e-7


def _normal_forces(m, d):
    f6 = np.zeros(6)
    out = []
    for c in range(d.ncon):
        mujoco.mj_contactForce(m, d, c, f6)
        out.append(f6[0])
    return np.array(out)


@pytest.mark.parametrize("joint", ["slide", "chain"])
def test_mujoco_static_press_stiffness(joint):
    """1 N press: achieved stiffness = normal force / penetration = 500 N/m.

    ``chain``: the finger on a sprung hinge of a 20 kg gripper on a slide, pressed through
    the gripper: another effective mass, the same stiffness.
    """
    m, d, places, params = _mujoco_scene(link_y=R_T + R_G + 0.001, link_tilt=0.0, joint=joint,
                                         com_offset=(0, 0, 0), joint_damping=100.0 if joint == "chain" else 5.0)
    _press_until_rest(m, d, _body(m, "gripper" if joint == "chain" else "finger"), -1.0,
                      steps=10000 if joint == "chain" else 4000)
    assert d.ncon == 1
    # the mass used is the one MuJoCo regularises with: 1 / efc_diagA of the contact row
    assert params["a0a1"]["m_eff_kg"] == pytest.approx(1.0 / d.efc_diagA[d.contact.efc_address[0]], rel=1e-9)
    f_n = _normal_forces(m, d)[0]
    k = f_n / -d.contact.dist[0]
    print(f"MuJoCo static press ({joint}): m_eff = {params['a0a1']['m_eff_kg']:.4f} kg, "
          f"f_n = {f_n:.9f} N, k = {k:.6f} N/m")
    assert f_n == pytest.approx(1.0, rel=1e-3)
    assert k == pytest.approx(K_G, rel=1e-5)
    assert MujocoContact(m, places, "handle").stiffness_N_m(m)["a0a1"] == pytest.approx(K_G, rel=1e-12)


@pytest.mark.parametrize("cone", [mujoco.mjtCone.mjCONE_PYRAMIDAL, mujoco.mjtCone.mjCONE_ELLIPTIC])
def test_mujoco_static_press_with_friction(cone):
    m, d, _, _ = _mujoco_scene(friction=0.5, cone=cone, link_y=R_T + R_G + 0.001, link_tilt=0.0,
                               com_offset=(0, 0, 0), joint_damping=5.0)
    _press_until_rest(m, d, _body(m, "finger"), -1.0)
    assert 1.0 / -d.contact.dist[0] == pytest.approx(K_G, rel=1e-5)


@pytest.mark.parametrize("multiccd", [True, False])
def test_mujoco_static_press_front_plane(multiccd):
    """The line contact gives two MuJoCo contacts (multi-CCD), each with half the stiffness."""
    flags = 0 if multiccd else mujoco.mjtDisableBit.mjDSBL_MULTICCD
    m, d, places, params = _mujoco_scene(palm_y=R_T + 0.001, joint_damping=20.0, disableflags=flags)
    n = 2 if multiccd else 1
    assert params["front_plane"]["n_points"] == n
    _press_until_rest(m, d, _body(m, "palm"), 1.0)
    rep = MujocoContact(m, places, "handle").report(m, d)
    assert rep.n_contacts[0] == n
    k = 1.0 / rep.penetration[0]
    print(f"MuJoCo static press (front plane, {n} contact(s)): k = {k:.6f} N/m")
    assert k == pytest.approx(K_G, rel=1e-5)
    np.testing.assert_allclose(rep.force_O[0], [0.0, 1.0, 0.0], atol=1e-6)


def _native_impact(dimp, dt=1e-3, v0=0.1, gap=0.005):
    """Elastic impact in MuJoCo's contact: (impulse / 2 m v0, contact duration s)."""
    spec = _scene(link_y=R_T + R_G + gap, com_offset=(0, 0, 0), dt=dt)
    add_mujoco_pairs(spec, [LINK], "handle", k_N_m=K_G, d=dimp)
    m = spec.compile()
    d = mujoco.MjData(m)
    d.qvel[0] = -v0
    steps_in_contact = 0
    while not (d.qvel[0] > 0 and d.ncon == 0 and steps_in_contact):
        mujoco.mj_step(m, d)
        steps_in_contact += d.ncon > 0
        assert d.time < 2.0, "no rebound"
    return (d.qvel[0] + v0) / (2 * v0), steps_in_contact * dt


def test_native_impact_needs_minimal_impedance():
    """d = 1e-4: MuJoCo's contact is the spring (impulse, half period pi sqrt(m/k)).

    d = 0.9 keeps the static stiffness but inflates the inertia seen by the contact by
    1 + d/(1-d) A/efc_diagA (= 10 here, A = efc_diagA = 1/m): the impact lasts sqrt(10)x longer.
    """
    half_period = math.pi * math.sqrt(M_FINGER / K_G)
    impulse, duration = _native_impact(MIN_IMPEDANCE)
    assert impulse == pytest.approx(1.0, abs=1e-5)
    assert duration == pytest.approx(half_period, abs=2e-3)
    impulse, duration_09 = _native_impact(0.9)
    assert impulse == pytest.approx(1.0, abs=1e-5)
    assert duration_09 == pytest.approx(half_period * math.sqrt(10.0), rel=0.02)
    print(f"native impact: contact {duration:.3f} s (d = 1e-4), {duration_09:.3f} s (d = 0.9), "
          f"spring {half_period:.4f} s")


def test_diagexact_is_refused():
    spec = _scene(link_y=0.1)
    spec.option.enableflags |= mujoco.mjtEnableBit.mjENBL_DIAGEXACT
    with pytest.raises(ValueError, match="DIAGEXACT"):
        add_mujoco_pairs(spec, [LINK], "handle")


def test_disable_mujoco_pairs():
    spec = _scene(link_y=R_T + R_G - 0.002)
    add_mujoco_pairs(spec, [LINK], "handle")
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert d.ncon == 1
    with pytest.raises(ValueError, match="explicit contact pair"):
        disable_mujoco_pairs(m, [LINK], "handle")
    disable_mujoco_pairs(spec, [LINK], "handle")
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert m.npair == 0 and d.ncon == 0


@pytest.mark.parametrize("where", ["link", "plane"])
def test_reports_of_both_models_agree(where):
    """Same configuration, both models: same direction; magnitude within the stiffness tolerance."""
    kw = dict(link_y=R_T + R_G - 0.002) if where == "link" else dict(palm_y=R_T - 0.002)
    m, d, places, _ = _mujoco_scene(**kw)
    mujoco.mj_forward(m, d)
    site = "capture_centre" if where == "link" else "palm_centre"
    native = MujocoContact(m, places, "handle", reference_site=site).report(m, d)
    analytic = AnalyticContact(m, d, places, "handle", k_g=K_G, reference_site=site).report(m, d)
    assert native.names == analytic.names
    np.testing.assert_array_equal(native.active, analytic.active)
    i = 0
    fn, fa = native.force_O[i], analytic.force_O[i]
    cos = fn @ fa / (np.linalg.norm(fn) * np.linalg.norm(fa))
    assert 1.0 - cos < 1e-12
    # MuJoCo at rest without a load: f = k |r| R / (A + R), 3e-4 below k |r| here
    assert np.linalg.norm(fn) == pytest.approx(np.linalg.norm(fa), rel=1e-3)
    assert native.penetration[i] == pytest.approx(analytic.penetration[i], rel=1e-6)
    np.testing.assert_allclose(native.point_O[i], analytic.point_O[i], atol=1e-6)
    # M_z: the points agree to MuJoCo's collision tolerance (1e-6 m) -> 1e-6 N m at 1 N
    np.testing.assert_allclose(native.wrench_O[i], analytic.wrench_O[i], rtol=1e-3, atol=1e-6)


def test_effective_mass_from_model():
    m, _, _, _ = _mujoco_scene(link_y=0.1, joint="free")
    # a fixed target adds nothing; a free finger's translational invweight0 is 1/m
    assert contact_mass(m, "a0a1_geom", "handle") == pytest.approx(M_FINGER, rel=1e-6)


# ---------------------------------------------------------------------------------------
# A seven-place gripper: both models, one report format

def _gripper_spec(gap_link=-0.003, gap_plane=-0.002):
    """A free 20 kg gripper with the TSR's seven contact geoms, a free 500 kg target.

    Fingers a (z = +0.1) and b (z = -0.1) rise from x = +0.1 and bend toward -x; the thumb
    c rises from x = -0.1 and bends toward +x; their second links cross above the handle
    at height ``r_t + r_g + gap_link``; the palm's +y face is ``r_t + gap_plane`` below it.
    """
    spec = mujoco.MjSpec()
    spec.option.gravity = [0.0, 0.0, 0.0]
    target = spec.worldbody.add_body(name="target", pos=[0.0, 0.0, 0.0])
    target.add_freejoint(name="target_free")
    target.mass, target.inertia, target.explicitinertial = 500.0, [40.0, 40.0, 40.0], True
    target.add_geom(name="handle", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[R_T, HL_T, 0],
                    pos=[HANDLE_XY[0], HANDLE_XY[1], 0.0], mass=0)
    face_y = HANDLE_XY[1] - R_T - gap_plane
    gripper = spec.worldbody.add_body(name="gripper", pos=[HANDLE_XY[0], face_y - 0.25, 0.0])
    gripper.add_freejoint(name="gripper_free")
    gripper.mass, gripper.inertia, gripper.explicitinertial = 20.0, [0.3, 0.3, 0.3], True
    gripper.add_geom(name="front_plane", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(PALM_HALF),
                     pos=[0.0, 0.25 - PALM_HALF[1], 0.0], mass=0)
    gripper.add_site(name="capture_centre", pos=[0.03, 0.30, 0.0])
    l1 = (R_T + gap_plane) + (R_T + R_G + gap_link)  # first links reach from the face to the crossing height
    for f, x0, z, sgn in (("a", 0.1, 0.1, -1.0), ("b", 0.1, -0.1, -1.0), ("c", -0.1, 0.0, 1.0)):
        b0 = gripper.add_body(name=f"{f}0", pos=[x0, 0.25, z])
        b0.add_joint(name=f"{f}0", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
        b0.add_geom(name=f"{f}0{f}1_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[R_G, 0, 0],
                    fromto=[0, 0, 0, 0, l1, 0], mass=0.3)
        b1 = b0.add_body(name=f"{f}1", pos=[0.0, l1, 0.0])
        b1.add_joint(name=f"{f}1", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
        b1.add_geom(name=f"{f}1{f}2_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[R_G, 0, 0],
                    fromto=[0, 0, 0, sgn * 0.2, 0, 0], mass=0.2)
    return spec


def test_seven_places_both_models_one_format():
    spec = _gripper_spec()
    params = add_mujoco_pairs(spec, TSR_PLACES, "handle", k_N_m=K_G)
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    native = MujocoContact(m, TSR_PLACES, "handle", reference_site="capture_centre").report(m, d)
    analytic = AnalyticContact(m, d, TSR_PLACES, "handle", k_g=K_G, reference_site="capture_centre").report(m, d)
    expected_active = ["a1a2", "b1b2", "c1c2", "front_plane"]
    for rep in (native, analytic):
        assert rep.names == ("a0a1", "a1a2", "b0b1", "b1b2", "c0c1", "c1c2", "front_plane")
        assert [n for n, a in zip(rep.names, rep.active) if a] == expected_active
    i = analytic.index("a1a2")
    assert analytic.penetration[i] == pytest.approx(0.003, rel=1e-9)
    np.testing.assert_allclose(analytic.force_O[i], [0.0, -K_G * 0.003, 0.0], atol=1e-12)
    np.testing.assert_allclose(analytic.force_O[-1], [0.0, K_G * 0.002, 0.0], atol=1e-12)
    # M_z about the capture centre of a force (0, -f, 0) at x_p: -(x_p - x_c) f
    assert analytic.point_O[i, 0] == pytest.approx(HANDLE_XY[0], abs=1e-12)
    assert analytic.wrench_O[i, 2] == pytest.approx(0.03 * K_G * 0.003, rel=1e-9)
    for k in np.flatnonzero(analytic.active):
        fa, fn = analytic.force_O[k], native.force_O[k]
        assert 1.0 - fa @ fn / (np.linalg.norm(fa) * np.linalg.norm(fn)) < 1e-9
        assert np.linalg.norm(fn) == pytest.approx(np.linalg.norm(fa), rel=1e-3)
        np.testing.assert_allclose(native.wrench_O[k], analytic.wrench_O[k], rtol=1e-3, atol=1e-6)
    # the gripper links' effective masses differ; the stiffness is 500 N/m for every place
    masses = {name: p["m_eff_kg"] for name, p in params.items()}
    assert max(masses.values()) / min(masses.values()) > 2.0
    stiff = MujocoContact(m, TSR_PLACES, "handle").stiffness_N_m(m)
    assert all(v == pytest.approx(K_G / (2 if n == "front_plane" else 1), rel=1e-12) for n, v in stiff.items())


def test_callback_build_with_contact_replaces_the_one_without():
    """A simulation without contact registered first installs the callback build without
    contact; a simulation with contact registered next swaps in the build with contact, which
    serves both: the static press still balances (the contact acts at every stage)."""
    from tsrsim.core import _external_kernels as k

    delta = -0.002
    m0, d0, _ = _compiled(_scene(link_y=R_T + R_G + delta, com_offset=(0, 0, 0)))
    m, d, places = _compiled(_scene(link_y=R_T + R_G + delta, com_offset=(0, 0, 0)))
    contact = AnalyticContact(m, d, places, "handle", k_g=K_G)
    d.qfrc_applied[0] = -K_G * abs(delta)
    d0.qfrc_applied[0] = -K_G * abs(delta)  # no contact here: this one moves
    plain, with_contact = _no_orbit(m0, d0), _no_orbit(m, d)
    with_contact.contact = contact
    with plain:
        assert mujoco.get_mjcb_passive() is k.passive_callback(None)
        with with_contact:
            assert mujoco.get_mjcb_passive() is k.passive_callback(AnalyticContact.kernel)
            for _ in range(200):
                mujoco.mj_step(m0, d0)
                mujoco.mj_step(m, d)
        assert mujoco.get_mjcb_passive() is k.passive_callback(AnalyticContact.kernel)
    assert mujoco.get_mjcb_passive() is None
    assert abs(d.qpos[0]) < 1e-12 and abs(d.qvel[0]) < 1e-12
    assert abs(d0.qvel[0]) > 1e-3  # the simulation without contact got no contact force
