"""TSR model layer (tsrsim.systems.tsr.model, models/tsr): structure, tether, reel, fingers, cage.

Orbital forcing is off throughout (plain MuJoCo, zero gravity): these tests check the model,
not the orbital environment.
"""
from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest
from scipy import ndimage

from tsrsim.paths import models_dir
from tsrsim.systems.tsr import model as T

R_T = 0.05  # handle radius, m (docs/model/tsr.md)
_NAMED = [
    (mujoco.mjtObj.mjOBJ_BODY, "nbody", 1),
    (mujoco.mjtObj.mjOBJ_JOINT, "njnt", 0),
    (mujoco.mjtObj.mjOBJ_GEOM, "ngeom", 0),
    (mujoco.mjtObj.mjOBJ_SITE, "nsite", 0),
    (mujoco.mjtObj.mjOBJ_ACTUATOR, "nu", 0),
    (mujoco.mjtObj.mjOBJ_EQUALITY, "neq", 0),
    (mujoco.mjtObj.mjOBJ_TENDON, "ntendon", 0),
]


def _qadr(m, name):
    return m.jnt_qposadr[m.joint(name).id]


def _dadr(m, name):
    return m.jnt_dofadr[m.joint(name).id]


def _build(tether=T.TetherParams(), **kw):
    model = T.build_tsr_model(tether, **kw)
    return model, mujoco.MjData(model)


def _kinetic_energy(m, d):
    mv = np.zeros(m.nv)
    mujoco.mj_mulM(m, d, mv, d.qvel)
    return 0.5 * float(d.qvel @ mv)


# ------------------------------------------------------------------------------ structure
CASES = [(n, j) for n in (1, 5, 20) for j in ("hinge", "ball")]


@pytest.mark.parametrize("n,joint", CASES, ids=[f"N{n}-{j}" for n, j in CASES])
def test_compiles_named_and_steps_without_warnings(n, joint):
    tp = T.TetherParams(n_segments=n, joint=joint)
    m, d = _build(tp)
    for obj, count, start in _NAMED:
        for i in range(start, getattr(m, count)):
            assert mujoco.mj_id2name(m, obj, i), f"unnamed {obj.name} #{i}"
    assert m.neq == n - 1 and m.ntendon == 1
    T.initial_state(m, d, tp)
    rng = np.random.default_rng(1)
    servos = [m.actuator(a).id for a in T.SERVO_NAMES]
    other = [m.actuator(a).id for a in T.THRUST_NAMES + (T.REEL_NAME,)]
    for k in range(int(1.0 / m.opt.timestep)):
        d.ctrl[servos] = T.finger_targets(d.time)
        d.ctrl[other] = rng.normal(scale=0.5, size=len(other))  # negative reel commands clamp to 0
        mujoco.mj_step(m, d)
    assert all(w.number == 0 for w in d.warning), [w.number for w in d.warning]
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
    assert abs(d.time - 1.0) < 1e-9


def test_free_gripper_variant():
    m, d = _build(None)
    assert T.tether_segments(m) == 0 and m.joint("gripper_free").type == mujoco.mjtJoint.mjJNT_FREE
    mujoco.mj_forward(m, d)
    # built in the capture pose: capture centre on the handle axis, fingers clear of it
    np.testing.assert_allclose(d.site_xpos[m.site("capture_center").id], d.site_xpos[m.site("handle_center").id], atol=1e-12)
    assert d.ncon == 0
    T.initial_state(m, d, None)
    c = T.tether_coordinates(m, d)
    assert c.l == pytest.approx(198.25, abs=1e-9) and c.psi == pytest.approx(math.pi / 2, abs=1e-12)
    assert c.psidot == pytest.approx(math.radians(5), abs=1e-12)


@pytest.mark.parametrize("n", [1, 5, 20])
def test_tether_mass_and_geometry(n):
    tp = T.TetherParams(n_segments=n)
    m, d = _build(tp)
    masses = [m.body_mass[m.body(f"tether_{i}").id] for i in range(n)]
    assert sum(masses) == pytest.approx(tp.rho_kg_m * tp.length_m, rel=1e-12)
    np.testing.assert_allclose(masses, tp.rho_kg_m * tp.length_m / n, rtol=1e-12)
    mujoco.mj_forward(m, d)
    # straight build pose along initial alpha, A at l from O; each capsule has the segment length
    A = d.site_xpos[m.site("attach").id]
    np.testing.assert_allclose(A, [0.0, tp.length_m, 0.0], atol=1e-9)
    for i in range(n):
        assert m.geom(f"tether_{i}_geom").size[1] * 2 == pytest.approx(tp.length_m / n)
        assert m.geom(f"tether_{i}_geom").contype == 0 and m.geom(f"tether_{i}_geom").conaffinity == 0
    # bending damping only between segments: alpha (root hinge), the slides and the gripper's
    # yaw relative to the tether stay undamped
    damping = {m.joint(j).name: m.dof_damping[m.jnt_dofadr[j]] for j in range(m.njnt) if m.jnt_type[j] != 0}
    for name, c in damping.items():
        expect = tp.bending_damping_N_m_s if name.startswith("tether_hinge_") and name != "tether_hinge_0" else None
        if expect is not None:
            assert c == expect, name
        elif name.startswith(("tether_", "gripper_")):
            assert c == 0.0, name
    if n == 1:  # the chapter's rigid rod: one segment from O to A, a hinge and the reel slide, no coupling
        assert [m.joint(j).name for j in range(m.njnt)][:3] == ["tether_hinge_0", "tether_slide_0", "gripper_hinge"]
        assert m.neq == 0


def test_gripper_mass_properties_match_the_plant():
    """Body + fingers: 20 kg, CoM at O_b, inertia diag(0.3) about O_b at the modelled pose;
    gripper.xml carries the body values the builder computes."""
    gp = T.GripperParams()
    m, d = _build(None)
    d.qpos[:] = m.qpos0  # the modelled pose (joint refs), gripper in the capture pose
    mujoco.mj_forward(m, d)
    g = m.body("gripper").id
    assert m.body_subtreemass[g] == pytest.approx(gp.mass_kg, rel=1e-12)
    np.testing.assert_allclose(d.subtree_com[g], d.xpos[g], atol=1e-12)
    R = d.xmat[g].reshape(3, 3)
    inertia = np.zeros((3, 3))
    for b in range(m.nbody):
        if b == g or m.body_parentid[b] == g or m.body_parentid[m.body_parentid[b]] == g:
            p = R.T @ (d.xipos[b] - d.xpos[g])
            Rb = R.T @ d.ximat[b].reshape(3, 3)
            inertia += Rb @ np.diag(m.body_inertia[b]) @ Rb.T + m.body_mass[b] * (p @ p * np.eye(3) - np.outer(p, p))
    np.testing.assert_allclose(inertia, np.diag(gp.inertia_diag), atol=1e-12)
    # the numbers written in gripper.xml are the builder's
    xml = mujoco.MjSpec.from_file(str(models_dir() / "tsr" / "gripper.xml")).body("gripper")
    m_b, c, full = T.gripper_body_inertial(gp)
    assert xml.mass == pytest.approx(m_b)
    np.testing.assert_allclose(xml.ipos, c, atol=1e-12)
    np.testing.assert_allclose(xml.fullinertia, full, atol=1e-10)


def test_geometry_constants_match_gripper_xml():
    m, d = _build(None)
    d.qpos[:] = m.qpos0
    mujoco.mj_forward(m, d)
    g = m.body("gripper").id
    R, p0 = d.xmat[g].reshape(3, 3), d.xpos[g]

    def body_xyz(p):
        return R.T @ (p - p0)

    np.testing.assert_allclose(body_xyz(d.site_xpos[m.site("capture_center").id]), [*T.H_B, 0], atol=1e-12)
    np.testing.assert_allclose(body_xyz(d.site_xpos[m.site("attach").id]), [0, -0.25, 0], atol=1e-12)
    np.testing.assert_allclose(body_xyz(d.site_xpos[m.site("thrust_site").id]), 0, atol=1e-12)
    fp = m.geom("front_plane")
    assert body_xyz(d.geom_xpos[fp.id])[1] + fp.size[1] == pytest.approx(T.FRONT_PLANE_Y_B)
    for f, z in (("a", T.FINGER_Z0), ("b", -T.FINGER_Z0)):
        np.testing.assert_allclose(body_xyz(d.xpos[m.body(f"{f}0{f}1").id]), [*T.A0_B, z], atol=1e-12)
    np.testing.assert_allclose(body_xyz(d.xpos[m.body("c0c1").id]), [*T.C0_B, 0], atol=1e-12)
    for name in T.FINGER_BODIES:
        geom = m.geom(f"{name}_geom")
        assert geom.type == mujoco.mjtGeom.mjGEOM_CAPSULE and geom.size[0] == T.LINK_RADIUS
        assert 2 * geom.size[1] == pytest.approx(T.LINK_LENGTHS[0 if name[1] == "0" else 1])
    # qpos = gamma: the modelled pose is the open schedule start and the held thumb
    np.testing.assert_allclose([m.qpos0[_qadr(m, j)] for j in T.FINGER_JOINTS],
                               [T.GAMMA_OPEN, T.GAMMA_2, T.GAMMA_OPEN, T.GAMMA_2, *T.GAMMA_THUMB], atol=1e-9)


def test_gamma_convention():
    """First joint: link angle from +x_b (ccw); second: clockwise flexion, link at gamma1 - gamma2."""
    m, d = _build(None)
    g1, g2, g5, g6 = map(math.radians, (70.0, 130.0, 100.0, 150.0))
    for j, v in zip(T.FINGER_JOINTS, (g1, g2, g1, g2, g5, g6)):
        d.qpos[_qadr(m, j)] = v
    mujoco.mj_forward(m, d)
    g = m.body("gripper").id
    R, p0 = d.xmat[g].reshape(3, 3), d.xpos[g]
    L1, L2 = T.LINK_LENGTHS

    def u(a):
        return np.array([math.cos(a), math.sin(a)])

    a2 = np.array(T.A0_B) + L1 * u(g1) + L2 * u(g1 - g2)
    c2 = np.array(T.C0_B) + L1 * u(g5) + L2 * u(g5 - g6)
    for site, expect in (("a2", a2), ("b2", a2), ("c2", c2)):
        np.testing.assert_allclose((R.T @ (d.site_xpos[m.site(site).id] - p0))[:2], expect, atol=1e-12)


# ---------------------------------------------------------------------------- coordinates
@pytest.mark.parametrize("joint", ["hinge", "ball"])
def test_tether_coordinates_of_the_initial_state(joint):
    tp = T.TetherParams(n_segments=5, joint=joint)
    m, d = _build(tp)
    T.initial_state(m, d, tp)
    c = T.tether_coordinates(m, d)
    assert c.l == pytest.approx(198.25, abs=1e-9)
    assert c.alpha == pytest.approx(math.pi / 2, abs=1e-12)
    assert c.psi == pytest.approx(math.pi / 2, abs=1e-12)  # docs/model/parameters.md as written (README, psi)
    assert (c.ldot, c.alphadot) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert c.psidot == pytest.approx(math.radians(5.0), abs=1e-12)
    # psi = 90 deg: the forward axis y_b points along -x, the centroid is at A + R(psi) d_b
    g = m.body("gripper").id
    np.testing.assert_allclose(d.xmat[g].reshape(3, 3)[:, 1], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(d.xpos[g], [-0.25, 198.25, 0], atol=1e-9)
    # the target as placed by docs/model/parameters.md: the handle at (0.08, 199), clear of the gripper
    np.testing.assert_allclose(d.site_xpos[m.site("handle_center").id], [0.08, 199.0, 0], atol=1e-12)
    assert d.ncon == 0


@pytest.mark.parametrize("joint", ["hinge", "ball"])
def test_tether_coordinates_round_trip(joint):
    tp = T.TetherParams(n_segments=4, joint=joint)
    m, d = _build(tp)
    xi = dict(l=201.3, alpha=math.radians(80.0), psi=math.radians(-30.0), ldot=0.02,
              alphadot=math.radians(0.1), psidot=math.radians(-3.0))
    T.initial_state(m, d, tp, **xi)
    c = T.tether_coordinates(m, d)
    assert tuple(c) == pytest.approx(tuple(xi.values()), abs=1e-10)
    if joint == "hinge":  # psi = sum of the hinge angles (all refs chosen so)
        hinges = [d.qpos[_qadr(m, f"tether_hinge_{i}")] for i in range(4)] + [d.qpos[_qadr(m, "gripper_hinge")]]
        assert sum(hinges) == pytest.approx(xi["psi"], abs=1e-12)


def test_psi_zero_is_the_capture_attitude():
    """docs/model/tsr.md: at psi = 0 the body axes are the orbital axes and the capture centre is at
    A + (d_b + h) = (0, l + 0.70)."""
    tp = T.TetherParams(n_segments=3)
    m, d = _build(tp)
    T.initial_state(m, d, tp, psi=0.0, psidot=0.0)
    np.testing.assert_allclose(d.xmat[m.body("gripper").id].reshape(3, 3), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(d.site_xpos[m.site("capture_center").id], [0.0, 198.25 + 0.25 + 0.45, 0.0], atol=1e-9)


# ------------------------------------------------------------------------------- the reel
def _angular_momentum_z(m, d):
    """z angular momentum about O of the platform's subtree (tether + gripper)."""
    mujoco.mj_forward(m, d)
    mujoco.mj_subtreeVel(m, d)
    g = m.body("platform").id
    p, v = d.subtree_com[g], d.subtree_linvel[g]
    return d.subtree_angmom[g][2] + m.body_subtreemass[g] * (p[0] * v[1] - p[1] * v[0])


def test_rigid_rod_free_flight():
    """N = 1, no reel force, no orbit: a frictionless slide (uniform motion of l), and energy
    and angular momentum about O conserved from the initial state of docs/model/parameters.md."""
    tp = T.TetherParams(n_segments=1)
    m, d = _build(tp, timestep=0.005, mujoco_contact=False)  # the gripper would reach the handle
    # gripper aligned with the tether (psi = alpha - 90 deg): nothing couples into the slide
    T.initial_state(m, d, tp, psi=0.0, psidot=0.0, ldot=0.1)
    for _ in range(2000):
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    c = T.tether_coordinates(m, d)
    assert c.l == pytest.approx(198.25 + 0.1 * d.time, abs=1e-9)
    assert c.alpha == pytest.approx(math.pi / 2, abs=1e-12) and c.ldot == pytest.approx(0.1, abs=1e-12)

    T.initial_state(m, d, tp)  # psidot = 5 deg/s with T = 0: l moves through the offset d_b
    L0, E0 = _angular_momentum_z(m, d), _kinetic_energy(m, d)
    for _ in range(2000):
        mujoco.mj_step(m, d)
    L1, E1 = _angular_momentum_z(m, d), _kinetic_energy(m, d)
    c = T.tether_coordinates(m, d)
    print(f"N = 1 free flight 10 s: dl {c.l - 198.25:+.2e} m, dL/L {abs(L1 / L0 - 1):.1e}, dE/E {abs(E1 / E0 - 1):.1e}")
    assert L1 == pytest.approx(L0, rel=1e-9)
    assert E1 == pytest.approx(E0, rel=1e-6)


def test_reel_cannot_push_and_pulls_with_the_tension():
    tp = T.TetherParams(n_segments=5)
    m, d = _build(tp)
    T.initial_state(m, d, tp)
    reel = m.actuator(T.REEL_NAME).id
    slides = [_dadr(m, f"tether_slide_{i}") for i in range(5)]
    d.ctrl[reel] = -5.0
    mujoco.mj_forward(m, d)
    assert d.actuator_force[reel] == 0.0
    np.testing.assert_array_equal(d.qfrc_actuator[slides], 0.0)
    d.ctrl[reel] = 2.0
    mujoco.mj_forward(m, d)
    assert d.actuator_force[reel] == 2.0
    # -T on every slide: with l = N (L0 + s) the generalised force on l is exactly -T
    np.testing.assert_allclose(d.qfrc_actuator[slides], -2.0, atol=1e-12)
    # the tendon is the deployed length minus the build length
    T.initial_state(m, d, tp, l=199.0)
    assert d.ten_length[m.tendon(T.TETHER_TENDON).id] == pytest.approx(0.75, abs=1e-12)


def test_reel_moves_all_slides_together():
    """N = 5, a tension of 1 N for 10 s: every slide moves with the first (spread < 1e-6 m)."""
    tp = T.TetherParams(n_segments=5)
    m, d = _build(tp)
    T.initial_state(m, d, tp)
    reel = m.actuator(T.REEL_NAME).id
    spread = 0.0
    for _ in range(int(10.0 / m.opt.timestep)):
        d.ctrl[reel] = 1.0
        mujoco.mj_step(m, d)
        s = T.slide_positions(m, d)
        spread = max(spread, float(s.max() - s.min()))
    c = T.tether_coordinates(m, d)
    print(f"reel 1 N for 10 s, N = 5: l {c.l - 198.25:+.3f} m, max slide spread {spread:.2e} m")
    assert c.l < 198.25 - 1.0  # reeled in
    assert spread < 1e-6
    # the deployed length N (L0 + s) is the chain's arc length: >= |OA|, close for a taut tether
    deployed = 5 * (tp.segment_length_m + s.mean())
    assert c.l <= deployed + 1e-9 and deployed - c.l < 0.01


@pytest.mark.parametrize("delta_m", [-1.0, 1.0])
def test_reel_follows_a_length_command(delta_m):
    """A tension-only length loop moves l by delta_m in 20 s. The reel only pulls: a constant
    0.5 N outward thrust keeps the tether taut, and paying out is letting the thrust win."""
    tp = T.TetherParams(n_segments=5)
    m, d = _build(tp, mujoco_contact=False)  # paying out 1 m would reach the handle
    T.initial_state(m, d, tp, psi=0.0, psidot=0.0)  # gripper aligned: y_b along the tether
    reel, thrust = m.actuator(T.REEL_NAME).id, m.actuator("thrust_yb").id
    mass = T.GripperParams().mass_kg + tp.rho_kg_m * tp.length_m
    kp, kd, push = 200.0, 2 * math.sqrt(200.0 * mass), 0.5
    worst, tmin = 0.0, math.inf
    for _ in range(int(25.0 / m.opt.timestep)):
        x = min(d.time / 20.0, 1.0)  # smoothstep reference
        l_ref = 198.25 + delta_m * (3 * x * x - 2 * x ** 3)
        ld_ref = delta_m * (6 * x - 6 * x * x) / 20.0 if x < 1 else 0.0
        ldd_ref = delta_m * (6 - 12 * x) / 400.0 if x < 1 else 0.0
        c = T.tether_coordinates(m, d)
        d.ctrl[thrust] = push
        d.ctrl[reel] = push - mass * ldd_ref + kp * (c.l - l_ref) + kd * (c.ldot - ld_ref)
        mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)  # the constraint forces at the new state
        tmin = min(tmin, float(T.segment_axial_forces(m, d).min()))  # the chain's, not the command's
        worst = max(worst, abs(c.l - l_ref))
    c = T.tether_coordinates(m, d)
    print(f"length change {delta_m:+.0f} m in 20 s: final l - l0 = {c.l - 198.25:+.4f} m, "
          f"worst tracking error {worst * 1e3:.2f} mm, min tension {tmin:.3f} N")
    assert c.l - 198.25 == pytest.approx(delta_m, abs=2e-3)
    assert worst < 5e-3 and tmin > 0.0  # every segment in tension throughout


def test_segment_axial_forces_closed_form():
    """A straight tether at rest, the reel pulling with T, the gripper's thrust F along the
    tether, outward. The coupled slides extend together (each by a_s): segment j moves out
    with (j + 1) a_s, the gripper with N a_s, so slide i carries F - S_i a_s with
    S_i = sum_{j >= i} (j + 1) m_j + N m_gripper, and the reel's N T is their sum:
    a_s = N (F - T) / sum_i S_i. F = T: nothing accelerates, every segment carries T."""
    n = 5
    tp = T.TetherParams(n_segments=n)
    m, d = _build(tp, mujoco_contact=False)
    reel, thrust = m.actuator(T.REEL_NAME).id, m.actuator("thrust_yb").id
    m_seg = [m.body_mass[m.body(f"tether_{j}").id] for j in range(n)]
    m_grip = m.body_subtreemass[m.body("gripper").id]
    S = np.array([sum((j + 1) * m_seg[j] for j in range(i, n)) + n * m_grip for i in range(n)])
    tension = 2.0
    for push in (2.0, 6.0):
        T.initial_state(m, d, tp, psi=0.0, psidot=0.0)  # y_b along the tether, all at rest
        d.qvel[:] = 0.0
        d.ctrl[reel], d.ctrl[thrust] = tension, push
        mujoco.mj_forward(m, d)
        a_s = n * (push - tension) / S.sum()
        expected = push - S * a_s
        np.testing.assert_allclose(T.segment_axial_forces(m, d), expected, atol=1e-3)  # coupling: 1e-4 leak
        assert (np.ptp(expected) > 0.1) == (push != tension)


# ------------------------------------------------------------------------------- fingers
def test_fingers_follow_the_closing_schedule():
    tp = T.TetherParams(n_segments=1)
    m, d = _build(tp)
    T.initial_state(m, d, tp)  # handle 1 m away: no contact
    servos = [m.actuator(a).id for a in T.SERVO_NAMES]
    q = [_qadr(m, j) for j in T.FINGER_JOINTS]
    worst = 0.0
    t_close = (T.GAMMA_OPEN - T.GAMMA_CLOSED) / -T.GAMMA_RATE
    for _ in range(int((t_close + 2.0) / m.opt.timestep)):
        d.ctrl[servos] = T.finger_targets(d.time)
        mujoco.mj_step(m, d)
        worst = max(worst, float(np.abs(d.qpos[q] - T.finger_targets(d.time)).max()))
    assert d.ncon == 0
    print(f"finger schedule: worst tracking error {math.degrees(worst):.3f} deg")
    assert math.degrees(worst) < 0.5
    np.testing.assert_allclose(d.qpos[q[0]], T.GAMMA_CLOSED, atol=math.radians(0.05))
    # the servo range stops the closing at the closed limit even if the command goes on
    d.ctrl[servos[0]] = 0.0
    for _ in range(400):
        mujoco.mj_step(m, d)
    assert d.qpos[q[0]] == pytest.approx(T.GAMMA_CLOSED, abs=math.radians(0.05))


def _welded_gripper(gamma1, *, contact=True):
    """Gripper fixed in the capture pose (free joint removed), target free, fingers at gamma1."""
    spec = T.build_tsr_spec(None, mujoco_contact=contact)
    spec.delete(spec.joint("gripper_free"))
    m = spec.compile()
    d = mujoco.MjData(m)
    pose = (gamma1, T.GAMMA_2, gamma1, T.GAMMA_2, *T.GAMMA_THUMB)
    for j, a, v in zip(T.FINGER_JOINTS, T.SERVO_NAMES, pose):
        d.qpos[_qadr(m, j)] = v
        d.ctrl[m.actuator(a).id] = v
    mujoco.mj_forward(m, d)
    return m, d


def _link_segments_b(m, d):
    """In-plane axis segments of the 6 finger capsules, gripper body axes."""
    g = m.body("gripper").id
    R, p0 = d.xmat[g].reshape(3, 3), d.xpos[g]
    segs = []
    for name in T.FINGER_BODIES:
        gid = m.geom(f"{name}_geom").id
        axis = d.geom_xmat[gid].reshape(3, 3)[:, 2] * m.geom_size[gid][1]
        c = d.geom_xpos[gid]
        segs.append(((R.T @ (c - axis - p0))[:2], (R.T @ (c + axis - p0))[:2]))
    return segs


def _free_region(m, d, res=0.002):
    """Handle-centre positions (body x_b y_b) reachable from h without touching a link or the
    palm: (bounded?, largest distance from h). Planar: the handle spans every finger height."""
    segs = _link_segments_b(m, d)
    fp = m.geom("front_plane")
    half_x, face = fp.size[0], T.FRONT_PLANE_Y_B
    xs = np.arange(-0.8, 0.8, res)
    ys = np.arange(0.0, 1.6, res)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.stack([X, Y], -1)
    free = np.ones(X.shape, bool)
    for a, b in segs:
        ab = b - a
        t = np.clip(((P - a) @ ab) / (ab @ ab), 0, 1)
        free &= np.linalg.norm(P - (a + t[..., None] * ab), axis=-1) >= R_T + T.LINK_RADIUS
    dx = np.maximum(np.abs(X) - half_x, 0)
    dy = np.maximum(np.maximum(Y - face, (face - 2 * fp.size[1]) - Y), 0)
    free &= np.hypot(dx, dy) >= R_T
    labels, _ = ndimage.label(free)
    i, j = np.argmin(abs(xs - T.H_B[0])), np.argmin(abs(ys - T.H_B[1]))
    assert free[i, j], "the handle at the capture centre intersects the gripper"
    comp = labels == labels[i, j]
    bounded = not (comp[0].any() or comp[-1].any() or comp[:, 0].any() or comp[:, -1].any())
    return bounded, float(np.hypot(X[comp] - T.H_B[0], Y[comp] - T.H_B[1]).max())


def test_closed_fingers_cage_the_handle_geometrically():
    m, d = _welded_gripper(T.GAMMA_CLOSED)
    assert d.ncon == 0  # closing stops before squeezing a centred handle
    bounded, radius = _free_region(m, d)
    print(f"cage at gamma1 = {math.degrees(T.GAMMA_CLOSED):.0f} deg: free radius of the handle centre {radius * 1e3:.1f} mm")
    assert bounded and radius < R_T
    m, d = _welded_gripper(T.GAMMA_OPEN)
    assert not _free_region(m, d)[0]  # open: the handle can leave


def _handle_sweep_contacts(gamma1, rho=0.70, e_deg=np.arange(100.0, -0.1, -0.5)):
    """Contacts while the handle axis moves along the arc that it follows in the gripper frame
    when the gripper turns about A toward the capture attitude (psi - psi_r = e from 100 deg to
    0, |A handle| = rho = |d_b + h|): body position A + rho (sin e, cos e)."""
    m, d = _welded_gripper(gamma1)
    g = m.body("gripper").id
    R, p0 = d.xmat[g].reshape(3, 3), d.xpos[g]
    a = _qadr(m, "target_free")
    handle_in_target = d.site_xpos[m.site("handle_center").id] - d.qpos[a:a + 3]
    A_b = np.array([0.0, -0.25, 0.0])
    hits = []
    for e in np.radians(e_deg):
        handle = p0 + R @ (A_b + rho * np.array([math.sin(e), math.cos(e), 0.0]))
        d.qpos[a:a + 3] = handle - handle_in_target
        mujoco.mj_forward(m, d)
        if d.ncon:
            hits.append(round(math.degrees(e), 1))
    return hits


def test_open_fingers_let_the_handle_in_from_the_side():
    """The docs/model/parameters.md start (psi = 90 deg from the capture attitude) brings the handle in from
    the +x_b side while the gripper turns: the path is free with the fingers open and until
    gamma1 = 76 deg (t = 22 s of the closing schedule); at 70 deg the gate is shut."""
    assert _handle_sweep_contacts(T.GAMMA_OPEN) == []
    assert _handle_sweep_contacts(math.radians(76.0)) == []
    assert _handle_sweep_contacts(math.radians(70.0)) != []


def _closed_on_the_handle():
    """The welded gripper with the handle at the capture centre, closed by the servos on the
    chapter's schedule (120 -> 52 deg at 2 deg/s); asserts that closing never touches the handle."""
    m, d = _welded_gripper(T.GAMMA_OPEN)
    servos = [m.actuator(a).id for a in T.SERVO_NAMES]
    t_close = (T.GAMMA_OPEN - T.GAMMA_CLOSED) / -T.GAMMA_RATE
    for _ in range(int((t_close + 1.0) / m.opt.timestep)):
        d.ctrl[servos] = T.finger_targets(d.time)
        mujoco.mj_step(m, d)
        assert d.ncon == 0, f"the closing fingers touch the centred handle at t = {d.time:.2f} s"
    assert d.qpos[_qadr(m, "a0")] == pytest.approx(T.GAMMA_CLOSED, abs=math.radians(0.05))
    return m, d


def _pull(m, d, theta, force=20.0, duration=3.0):
    """From the state of (m, d), pull the handle (at its centre) along body direction theta;
    largest in-plane distance of the handle axis from the capture centre, m."""
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    tb, hs, cs = m.body("target").id, m.site("handle_center").id, m.site("capture_center").id
    R = d.xmat[m.body("gripper").id].reshape(3, 3)
    f = R @ np.array([math.cos(theta), math.sin(theta), 0.0]) * force
    worst = 0.0
    for _ in range(int(duration / m.opt.timestep)):
        d.xfrc_applied[tb, :3] = f
        d.xfrc_applied[tb, 3:] = np.cross(d.site_xpos[hs] - d.xipos[tb], f)
        mujoco.mj_step(m, d)
        rel = R.T @ (d.site_xpos[hs] - d.site_xpos[cs])
        worst = max(worst, math.hypot(rel[0], rel[1]))
    assert all(w.number == 0 for w in d.warning)
    d.xfrc_applied[:] = 0.0
    mujoco.mj_setState(m, d, state, spec)
    mujoco.mj_forward(m, d)
    return worst


def test_closed_fingers_hold_the_handle_against_a_pull():
    """MuJoCo contact on: with the handle at the capture centre the fingers close on schedule
    without touching it; then a 20 N pull in 8 in-plane directions cannot take it out
    (displacement < r_t). The open gripper lets it go through its open +x_b side."""
    m, d = _closed_on_the_handle()
    closed = [_pull(m, d, 2 * math.pi * k / 8) for k in range(8)]
    print("pull on the caged handle, displacement per direction (mm):", [round(x * 1e3, 1) for x in closed])
    assert max(closed) < R_T
    m, d = _welded_gripper(T.GAMMA_OPEN)
    assert _pull(m, d, 0.0) > 0.1


def test_contact_switch():
    for on in (True, False):
        m, _ = _build(T.TetherParams(n_segments=2), mujoco_contact=on)
        for name in T.CONTACT_GEOMS:
            assert (m.geom(name).contype[0], m.geom(name).conaffinity[0]) == ((1, 2) if on else (0, 0))
        assert (m.geom("handle").contype[0], m.geom("handle").conaffinity[0]) == ((2, 1) if on else (0, 0))
        contact_geoms = set(T.CONTACT_GEOMS) | {"handle"}
        for i in range(m.ngeom):
            if m.geom(i).name not in contact_geoms:
                assert m.geom_contype[i] == 0 and m.geom_conaffinity[i] == 0, m.geom(i).name


# -------------------------------------------------------------------------- scene and API
def test_scene_xml_is_generated_from_the_builder():
    path = models_dir() / "tsr" / "scene.xml"
    assert path.read_text() == T.scene_xml(), "stale: python -m tsrsim.systems.tsr.model --write-scene"
    a = mujoco.MjModel.from_xml_path(str(path))
    b = T.build_tsr_model()
    for f in ("qpos0", "body_pos", "body_quat", "body_mass", "body_inertia", "body_ipos", "jnt_type",
              "jnt_pos", "jnt_axis", "dof_damping", "dof_armature", "geom_size", "geom_pos", "geom_quat",
              "geom_contype", "eq_data", "eq_solref", "eq_solimp", "actuator_gainprm", "actuator_biasprm",
              "actuator_gear", "actuator_ctrlrange", "tendon_damping"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    d = mujoco.MjData(a)
    mujoco.mj_resetDataKeyframe(a, d, a.key("initial").id)
    e = mujoco.MjData(b)
    T.initial_state(b, e)
    np.testing.assert_array_equal(d.qpos, e.qpos)
    np.testing.assert_array_equal(d.qvel, e.qvel)


def test_saved_xml_reloads():
    """spec.to_xml() as saved by default (compiled values, 6 digits) loads back: the logs keep it."""
    spec = T.build_tsr_spec(T.TetherParams(n_segments=3))
    m = spec.compile()
    m2 = mujoco.MjModel.from_xml_string(spec.to_xml())
    assert (m2.nq, m2.nv, m2.nu, m2.neq) == (m.nq, m.nv, m.nu, m.neq)
    np.testing.assert_array_equal(m2.actuator("reel").ctrlrange, [0.0, T.UNLIMITED_TENSION_N])
    np.testing.assert_allclose(m2.body_mass, m.body_mass, rtol=1e-5)


def test_parameter_errors_name_the_field():
    with pytest.raises(ValueError, match="n_segments"):
        T.TetherParams(n_segments=0)
    with pytest.raises(ValueError, match="joint"):
        T.TetherParams(joint="slide")
    with pytest.raises(ValueError, match="rho_kg_m"):
        T.TetherParams(rho_kg_m=-1.0)
    with pytest.raises(ValueError, match="mass_kg"):
        T.GripperParams(mass_kg=0.05)
    with pytest.raises(ValueError, match="inertia"):
        T.TargetParams(inertia=(1.0, 1.0, 5.0))
    with pytest.raises(ValueError, match="integrator"):
        T.build_tsr_spec(integrator="Verlet")
    with pytest.raises(ValueError, match="N = 5"):
        m, d = _build(T.TetherParams(n_segments=5))
        T.initial_state(m, d, T.TetherParams(n_segments=4))


# ------------------------------------------------------------------ chain length and step
def _rate_independent(model) -> float:
    """max eig(M^-1 D) by scipy's generalized symmetric solver (independent of damping_rate_max)."""
    from scipy.linalg import eigh

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    return float(eigh(np.diag(model.dof_damping), M, eigvals_only=True).max())


@pytest.mark.parametrize("n", [20, 60, 120])
def test_physics_substeps_rule(n):
    """The MuJoCo step is the scenario's divided by the least k with h/k * max eig(M^-1 D) <=
    RK4_DAMPING_STEP_LIMIT (RK4's real-axis limit 2.785 with a margin); Euler needs none."""
    from tsrsim.scenario import load_scenario
    from tsrsim.systems.tsr.system import TSRSystem

    s = TSRSystem(load_scenario("vbar_capture", [f"tsr.tether.n_segments={n}"]))
    h = s.scenario.physics.timestep_s
    k = s.physics_substeps
    rate = _rate_independent(s.model)
    assert s.model.opt.timestep == pytest.approx(h / k, rel=1e-15)
    assert h / k * rate <= T.RK4_DAMPING_STEP_LIMIT < 2.785
    assert k == 1 or h / (k - 1) * rate > T.RK4_DAMPING_STEP_LIMIT  # the least such k
    if n == 20:
        assert k == 1  # the bundled scenario keeps its step
    if n == 120:
        assert k > 1
    s_euler = TSRSystem(load_scenario("vbar_capture", [f"tsr.tether.n_segments={n}", "physics.integrator=Euler"]))
    assert s_euler.physics_substeps == 1  # MuJoCo's Euler takes joint damping implicitly


def test_longest_chain_the_schema_allows_runs_and_logs_its_step(tmp_path):
    """N = the schema's bound (120): the capture diverged at t = 0.05 s with the scenario's
    5 ms RK4 step; with the automatic substeps it runs (0.5 s here: the instability grew from
    the first steps) and the log says which MuJoCo step acted."""
    from tsrsim.io.log import read_log
    from tsrsim.scenario import load_scenario
    from tsrsim.systems.tsr.config import TetherConfig
    from tsrsim.core.loop import Simulation

    n = next(f for f in dataclasses.fields(TetherConfig) if f.name == "n_segments").metadata["le"]
    sc = load_scenario("vbar_capture", [f"tsr.tether.n_segments={n}", "duration_s=0.5"])
    sim = Simulation(sc)
    res = sim.run(tmp_path / "long.mcap")
    assert res.status == "completed", res.error
    meta = read_log(tmp_path / "long.mcap").metadata["tsr_physics"]
    k = sim.system.physics_substeps
    assert k > 1 and meta["substeps_per_physics_step"] == str(k)
    assert float(meta["mujoco_dt_s"]) == pytest.approx(sc.physics.timestep_s / k, rel=1e-15)


def test_chain_longer_than_tested_is_refused_with_the_reason():
    from tsrsim.errors import ScenarioError
    from tsrsim.scenario import load_scenario

    load_scenario("vbar_capture", ["tsr.tether.n_segments=120"])
    with pytest.raises(ScenarioError, match=r"tsr\.tether\.n_segments.*<= 120 \(the largest chain tested"):
        load_scenario("vbar_capture", ["tsr.tether.n_segments=121"])
