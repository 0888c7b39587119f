"""The TSR measurement against MuJoCo's own definitions (not a copy of the code).

``tsr_model.tether_coordinates`` (one compiled pass over MuJoCo's arrays) must be the
attachment point A in spherical-polar form: ``l = |A|``, ``alpha = atan2(A_y, A_x)``,
``l' = A . v_A / l``, ``alpha' = (A_x v_y - A_y v_x) / (A_x^2 + A_y^2)``, with ``v_A`` from
``mj_objectVelocity`` of the site, ``psi`` the gripper's yaw from ``data.xmat`` and ``psi'``
the gripper body's angular rate about z.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tsrsim.systems.tsr import model as tm


def _polar(model, data):
    site = model.site("attach").id
    A = data.site_xpos[site]
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, site, vel, 0)  # [w; v], world axes
    v = vel[3:]
    rho2 = A[0] ** 2 + A[1] ** 2
    l = float(np.linalg.norm(A))
    R = data.xmat[model.body("gripper").id].reshape(3, 3)
    w = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, model.body("gripper").id, w, 0)
    return np.array((l, math.atan2(A[1], A[0]), math.atan2(R[1, 0], R[0, 0]),
                     float(A @ v) / l, (A[0] * v[1] - A[1] * v[0]) / rho2, w[2]))


@pytest.mark.parametrize("joint", ["hinge", "ball", None])
def test_tether_coordinates_are_the_attachment_point_in_polar_form(joint):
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
        got = tm.tether_coordinates(m, d)
        assert type(got) is tm.TetherCoordinates and all(type(v) is float for v in got)
        assert np.allclose(np.array(got), _polar(m, d), rtol=1e-10, atol=1e-12), f"{joint} state {k}"
