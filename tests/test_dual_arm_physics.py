"""Dual-arm physics against independent computations (docs/model/dual-arm.md, docs/model/README.md)."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation
from tsrsim.systems.dual_arm.system import DualArmSystem

# docs/model/dual-arm.md-2.2, written out here independently of the MJCF.
M_BASE, I_BASE, B0 = 40.0, 44.0, 0.3
M_LINK, I_LINK, A, B = 2.49, 0.21, 0.2, 0.2
M_T, I_T, B_T = 200.0, 220.0, 0.3


def _rot(a):
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def planar_mass_matrix(q):
    """Mass matrix of the planar compound system from its geometry alone.

    q = (x, y, theta, a1, a2, a3, b1, b2, b3). For each body, the CoM Jacobian column of a
    revolute coordinate is ez x (p - o_j) with o_j the joint position, of x/y the unit
    vectors; the angular Jacobian is 1 for every revolute coordinate up the chain.
    """
    x, y, th = q[:3]
    base = np.array([x, y])
    bodies = [(M_BASE, I_BASE, base, [(2, base)])]
    for arm, root_y, qi in (("a", B0, 3), ("b", -B0, 6)):
        o = base + _rot(th) @ np.array([0.0, root_y])
        ang = th
        chain = [(2, base)]
        for k in range(3):
            ang += q[qi + k]
            chain = chain + [(qi + k, o.copy())]
            u = np.array([math.cos(ang), math.sin(ang)])
            bodies.append((M_LINK, I_LINK, o + A * u, list(chain)))
            o = o + (A + B) * u
        if arm == "a":
            bodies.append((M_T, I_T, o + B_T * u, list(chain)))
    M = np.zeros((9, 9))
    for m, inertia, p, chain in bodies:
        Jv = np.zeros((2, 9))
        Jw = np.zeros(9)
        Jv[0, 0] = Jv[1, 1] = 1.0
        for j, oj in chain:
            r = p - oj
            Jv[:, j] = (-r[1], r[0])
            Jw[j] = 1.0
        M += m * Jv.T @ Jv + inertia * np.outer(Jw, Jw)
    return M


@pytest.fixture(scope="module")
def nominal():
    return load_scenario("detumble")


def test_initial_target_spin_from_model_kinematics(nominal):
    system = DualArmSystem(nominal)
    system.reset()
    # cvel of the target body: its absolute angular velocity (world z), from MuJoCo's kinematics.
    assert system.data.cvel[system.target_id, 2] == pytest.approx(-0.175234, abs=1e-9)


def test_initial_linear_momentum_is_zero(nominal):
    system = DualArmSystem(nominal)
    system.reset()
    P = system.diagnostics()["P"]
    assert np.linalg.norm(P) < 1e-12


def test_mass_matrix_matches_independent_planar_computation(nominal):
    system = DualArmSystem(nominal)
    m, d = system.model, system.data
    rng = np.random.default_rng(1)
    full = np.zeros((m.nv, m.nv))
    for _ in range(5):
        q = rng.uniform(-math.pi, math.pi, 9)
        q[:2] = rng.normal(size=2)
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        ref = planar_mass_matrix(q)
        np.testing.assert_allclose(full, ref, rtol=0, atol=1e-9)


def test_free_response_conserves_momentum_and_energy(nominal):
    """controller none, no orbit, 60 s at the paper's 5 ms RK4 step.

    Stated bounds: relative drift of |P| (scaled by the largest body momentum) and of L_z
    <= 1e-6; kinetic energy relative drift <= 1e-6 (RK4 at 5 ms on this smooth planar
    system drifts ~1e-10 here: a failure means the integration or the model is wrong).
    """
    sc = load_scenario("detumble", ["duration_s=60", "controller.name=none", "controller.params={}"])
    sim = Simulation(sc)
    system = sim.system
    system.reset()
    d0 = system.diagnostics()
    L0, E0 = d0["L_z"], d0["kinetic_energy"]
    # Momentum scale for P: the target's own momentum magnitude.
    p_scale = M_T * abs(d0["target_rate"]) * 1.0
    maxdP = maxdL = maxdE = 0.0
    m, d = sim.model, sim.data
    with sim.external:
        for _ in range(int(60 / 0.005)):
            mujoco.mj_step(m, d)
            if _ % 50 == 0:
                mujoco.mj_forward(m, d)
                di = system.diagnostics()
                maxdP = max(maxdP, float(np.linalg.norm(di["P"])))
                maxdL = max(maxdL, abs(di["L_z"] - L0))
                maxdE = max(maxdE, abs(di["kinetic_energy"] - E0))
    assert maxdP / p_scale <= 1e-6
    assert maxdL / abs(L0) <= 1e-6
    assert maxdE / E0 <= 1e-6
