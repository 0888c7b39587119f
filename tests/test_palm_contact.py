"""The analytic palm (front plane) against the handle, in the BUNDLED geometry, and the static
stiffness of every contact place in both contact models (issue 10, item 6).

The bundled handle (half-length 0.15 m) is longer than the palm face (half-height 0.12 m):
the analytic model must measure the penetration over the face's interior, not from the two
axis end points only. The reference penetrations below come from an independent NumPy
computation (the signed distance of a box, sampled densely along the handle axis), sharing
no code with ``tsrsim.systems.tsr.contact``.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tsrsim.systems.tsr.contact import TSR_PLACES, AnalyticContact, MujocoContact
from tsrsim.scenario import load_scenario
from tsrsim.systems.tsr.system import TSRSystem

PALM = TSR_PLACES[-1]
assert PALM.name == "front_plane"


def _system(contact: str) -> TSRSystem:
    s = TSRSystem(load_scenario("vbar_capture", [f"tsr.contact.model={contact}"]))
    s.reset()
    return s


def _place_handle(m, d, centre_w, axis_w) -> None:
    """Pose the target (at rest) so that the handle's axis centre is ``centre_w`` and its axis ``axis_w``."""
    hg = m.geom("handle").id
    assert np.allclose(m.geom_quat[hg], [1, 0, 0, 0])  # the handle axis is the target's z
    q = np.zeros(4)
    mujoco.mju_quatZ2Vec(q, np.asarray(axis_w, dtype=float))
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    adr, dadr = m.jnt_qposadr[m.joint("target_free").id], m.jnt_dofadr[m.joint("target_free").id]
    d.qpos[adr:adr + 3] = np.asarray(centre_w) - R.reshape(3, 3) @ m.geom_pos[hg]
    d.qpos[adr + 3:adr + 7] = q
    d.qvel[dadr:dadr + 6] = 0.0
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.geom_xpos[hg], centre_w, atol=1e-12)


def _palm_frame(m, d):
    """(face centre, R of the palm box (columns: x_b, y_b = outward normal, z_b), half-sizes)."""
    g = m.geom(PALM.geom).id
    R = d.geom_xmat[g].reshape(3, 3)
    size = m.geom_size[g].copy()
    return d.geom_xpos[g] + R[:, 1] * size[1], R, size


def _reference_penetration(m, d, n_samples=400_001) -> float:
    """r_t - min over the handle axis of the palm box's signed distance (independent NumPy)."""
    g, hg = m.geom(PALM.geom).id, m.geom("handle").id
    R, c, half = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g], m.geom_size[g]
    r_t, hl = m.geom_size[hg, 0], m.geom_size[hg, 1]
    u = d.geom_xmat[hg].reshape(3, 3)[:, 2]
    s = np.linspace(-hl, hl, n_samples)
    pts = d.geom_xpos[hg] + s[:, None] * u
    local = (pts - c) @ R  # R^T (p - c) per row
    q = np.abs(local) - half
    sdf = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    return max(0.0, r_t - sdf.min())


def test_bundled_handle_is_longer_than_the_palm_face():
    """The premise of the defect: the bundled handle overhangs the face along its axis."""
    s = _system("analytic")
    m = s.model
    assert m.geom_size[m.geom("handle").id, 1] > m.geom_size[m.geom(PALM.geom).id, 2]


@pytest.mark.parametrize("intrusion_mm", [-5.0, 0.5, 2.0, 10.0, 13.3, 30.0, 40.0])
def test_palm_force_from_first_touch_and_linear_beyond_10N(intrusion_mm):
    """Handle parallel to the face, centred on it, at rest: F = k * intrusion from the first
    millimetre (no dead band to 10 mm) and without a 10 N cap (40 mm: 20 N)."""
    s = _system("analytic")
    m, d = s.model, s.data
    k = s.scenario.tsr.contact.k_N_m
    centre, R, _ = _palm_frame(m, d)
    r_t = m.geom_size[m.geom("handle").id, 0]
    delta = intrusion_mm * 1e-3
    _place_handle(m, d, centre + R[:, 1] * (r_t - delta), R[:, 2])
    contact = AnalyticContact(m, d, places=(PALM,), k_g=k, reference_site="capture_center")
    rep = contact.report(m, d)
    expected = max(0.0, delta)
    assert rep.penetration[0] == pytest.approx(expected, abs=1e-12)
    np.testing.assert_allclose(rep.force_O[0], k * expected * R[:, 1], atol=1e-9)
    assert rep.active[0] == (delta > 0)
    if delta > 0:  # loaded at the middle of the line contact, midway between the surfaces
        np.testing.assert_allclose(rep.point_O[0], centre - R[:, 1] * 0.5 * delta, atol=1e-9)


def _random_poses(rng, n):
    """Handle poses near the face: offset across and along the face, tilted toward it."""
    for _ in range(n):
        yield dict(x=rng.uniform(-0.25, 0.25), z=rng.uniform(-0.2, 0.2), depth=rng.uniform(-0.01, 0.04),
                   tilt=rng.uniform(-0.4, 0.4), turn=rng.uniform(-0.6, 0.6))


@pytest.mark.parametrize("seed", range(4))
def test_palm_penetration_matches_box_distance(seed):
    """Any pose near the palm (over the face's interior, its edges, its corners, tilted,
    overhanging): the analytic penetration = r_t - the least signed distance of the handle
    axis to the palm box, from a dense independent sampling (spacing 0.75 um: error < 1 um)."""
    s = _system("analytic")
    m, d = s.model, s.data
    centre, R, size = _palm_frame(m, d)
    r_t = m.geom_size[m.geom("handle").id, 0]
    contact = AnalyticContact(m, d, places=(PALM,), k_g=500.0)
    checked = 0
    for p in _random_poses(np.random.default_rng(seed), 12):
        # axis: z_b tilted about x_b toward the face and turned about y_b
        axis = (R[:, 2] * math.cos(p["tilt"]) - R[:, 1] * math.sin(p["tilt"])) * math.cos(p["turn"]) \
            + R[:, 0] * math.sin(p["turn"])
        where = centre + R[:, 0] * p["x"] + R[:, 2] * p["z"] + R[:, 1] * (r_t - p["depth"])
        _place_handle(m, d, where, axis / np.linalg.norm(axis))
        rep = contact.report(m, d)
        ref = _reference_penetration(m, d)
        assert rep.penetration[0] == pytest.approx(ref, abs=1e-6), p
        assert np.linalg.norm(rep.force_O[0]) == pytest.approx(500.0 * ref, abs=5e-4), p
        checked += ref > 1e-3
    assert checked >= 3  # the sample includes real contacts


# ---------------------------------------------------------------------------------------
# Static stiffness of every place, both contact models, bundled scenario model

_PRESS_N = 1.0


def _press_setup(place):
    """(handle centre, handle axis, press direction on the target, line point) for a place.

    Finger links: the handle horizontal and perpendicular to the link, over the link's middle
    (pressed down, -z_b, onto it); palm: the handle along z_b in front of the face's centre
    (pressed back, -y_b). The handle starts 1 mm short of the equilibrium depth."""
    def setup(m, d, k):
        r_t = m.geom_size[m.geom("handle").id, 0]
        start = _PRESS_N / k - 1e-3
        if place.is_plane:
            centre, R, _ = _palm_frame(m, d)
            return centre + R[:, 1] * (r_t - start), R[:, 2], -R[:, 1], centre
        g = m.geom(place.geom).id
        mid, link = d.geom_xpos[g].copy(), d.geom_xmat[g].reshape(3, 3)[:, 2]
        zb = d.xmat[m.body("gripper").id].reshape(3, 3)[:, 2]
        axis = np.cross(zb, link)
        axis /= np.linalg.norm(axis)
        r_g = m.geom_size[g, 0]
        return mid + zb * (r_g + r_t - start), axis, -zb, mid
    return setup


def _velocity(m, d, body, point):
    """(angular, linear) world velocity of ``body``'s material point at ``point``."""
    v = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, body, v, 0)
    w = v[:3]
    return w, v[3:] + np.cross(w, point - d.xpos[body])


def _static_press(contact: str, place) -> tuple[float, float, int]:
    """Press the handle with 1 N against one place of the bundled scenario's model and let it
    settle; returns (penetration m, normal force N on the target, contact points).

    Only that place is in contact: the analytic model is given that place alone; in MuJoCo the
    other place geoms are moved 100 m off their bodies (collision geometry only). Everything
    starts at rest; the tether's and the gripper's joints are locked at their positions (joint
    limits at the current value), the fingers stay on their servos, and the target is damped
    (critically, on the place's stiffness) and pressed with 1 N along a line through the
    place, the gripper with the opposite 1 N on the same line (the locked tether carries
    nothing), so at rest the contact alone carries the press. Nothing of this touches what sets
    MuJoCo's contact stiffness (``pair_solref``, ``pair_solimp`` and the compile-time
    ``body_invweight0``, checked unchanged)."""
    s = _system(contact)
    m, d = s.model, s.data
    k = s.scenario.tsr.contact.k_N_m
    invweight0 = m.body_invweight0.copy()
    d.qvel[:] = 0.0  # everything at rest (the scenario's initial state has the gripper turning)
    for j in range(m.njnt):
        if int(m.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)) \
                and m.joint(j).name.startswith(("tether_", "gripper_")):
            q = d.qpos[m.jnt_qposadr[j]]
            m.jnt_limited[j], m.jnt_range[j] = 1, [q, q]
    tgt, gb = m.body("target").id, m.body("gripper").id
    dadr = m.jnt_dofadr[m.joint("target_free").id]
    m.dof_damping[dadr:dadr + 3] = 2.0 * math.sqrt(k * m.body_mass[tgt])
    m.dof_damping[dadr + 3:dadr + 6] = 2.0 * math.sqrt(k * m.body_inertia[tgt].max())
    centre, axis, press, line = _press_setup(place)(m, d, k)
    _place_handle(m, d, centre, axis)
    if contact == "analytic":
        model = AnalyticContact(m, d, places=(place,), k_g=k, k_c=0.0)
    else:
        for p in TSR_PLACES:  # the other place geoms 100 m away from their bodies
            if p is not place:
                m.geom_pos[m.geom(p.geom).id, 2] += 100.0
        model = MujocoContact(m, places=(place,))
    F = _PRESS_N * press
    for _ in range(4000):  # 20 s
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[tgt] = [*F, *np.cross(line - d.xipos[tgt], F)]
        d.xfrc_applied[gb] = [*-F, *np.cross(line - d.xipos[gb], -F)]
        if contact == "analytic":  # evaluated at the step's start and held (AnalyticContact.step_held)
            model.evaluate()
            d.xfrc_applied[:] += model.contrib
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    np.testing.assert_array_equal(m.body_invweight0, invweight0)
    # at rest: the target's damper carries less than 0.1 % of the press
    assert np.abs(m.dof_damping[dadr:dadr + 3] * d.qvel[dadr:dadr + 3]).max() < 1e-3 * _PRESS_N
    rep = model.report(m, d)
    return float(rep.penetration[0]), float(rep.force_O[0] @ -press), int(rep.n_contacts[0])


@pytest.mark.parametrize("place", TSR_PLACES, ids=[p.name for p in TSR_PLACES])
def test_static_stiffness_same_in_both_models(place):
    """A 1 N static press on each place of the bundled scenario model: the analytic model
    settles at 1/k (k the scenario's 500 N/m), MuJoCo's contact (solref from its effective
    mass, ``mujoco_contact_params``) at the same depth within 1 %."""
    k = load_scenario("vbar_capture").tsr.contact.k_N_m
    pen_a, f_a, _ = _static_press("analytic", place)
    pen_m, f_m, npts = _static_press("mujoco", place)
    assert f_a == pytest.approx(_PRESS_N, rel=2e-3)  # the contact carries the press
    assert f_m == pytest.approx(_PRESS_N, rel=2e-3)
    assert pen_a == pytest.approx(f_a / k, rel=1e-9)  # the analytic law itself
    assert pen_a == pytest.approx(_PRESS_N / k, rel=2e-3)
    # the same static stiffness: penetration per newton within 1 %
    assert pen_m / f_m == pytest.approx(pen_a / f_a, rel=0.01), (place.name, pen_m, pen_a, npts)
