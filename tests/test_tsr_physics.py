"""The tethered space robot in MuJoCo against the derived reduced model and closed forms (docs/model/tsr.md, 4).

The target is moved out of reach (x = 50 m) so that no contact happens; the fingers stay at
their servo set-points. Tolerances are stated per test.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation
from tsrsim.systems.tsr import model as tm
from tsrsim.systems.tsr import reduced_model as rm

W = 0.001033
FAR = ["tsr.target.position_m=[50.0, 200.0, 0.0]", "tsr.fingers.gamma1_rate_deg_s=0.0",
       "controller.name=none", "controller.params={}"]


def _sim(*overrides):
    return Simulation(load_scenario("vbar_capture", FAR + list(overrides)))


def _xi(sim):
    c = tm.tether_coordinates(sim.model, sim.data)
    return np.array([c.l, c.alpha, c.psi]), np.array([c.ldot, c.alphadot, c.psidot])


def test_n1_matches_the_reduced_model_under_prescribed_forces():
    """N = 1, a (nearly) massless tether, constant physical forces: MuJoCo's (l, alpha, psi)
    follow the derived model integrated by scipy (rtol 1e-10) over 60 s.

    Tolerance: 1e-3 m in l, 1e-5 rad in alpha and psi after 60 s; the finger links (six 0.01 kg
    bodies on servos) make MuJoCo's gripper a slightly non-rigid 20 kg body, which is the
    residual (measured ~1e-6 relative)."""
    sim = _sim("tsr.tether.n_segments=1", "tsr.tether.rho_kg_m=1e-9", "physics.timestep_s=0.002")
    s, m, d = sim.system, sim.model, sim.data
    s.reset()
    u = np.array([0.5, 0.02, -0.01, 0.002])  # T (N), F_x_O, F_y_O (N), tau_z (N m)
    p = rm.TSRParams(m=20.0, I_z=0.30, d_b=(0.0, 0.25), w=W, rho=1e-9)
    xi0, xid0 = _xi(sim)

    def rhs(t, y):
        xi, xid = y[:3], y[3:]
        tau = rm.generalized_force(xi, p, u[1:3], u[3], u[0])
        return np.concatenate([xid, rm.forward_dynamics(xi, xid, tau, p)])

    t_end = 60.0
    n = int(round(t_end / m.opt.timestep))
    with sim.external:
        for _ in range(n):
            s.apply(u)  # thrust re-rotated into body axes every step: a force fixed in O
            mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)
    xi_mj, _ = _xi(sim)
    ref = solve_ivp(rhs, (0.0, t_end), np.concatenate([xi0, xid0]), rtol=1e-10, atol=1e-12).y[:, -1]
    assert abs(xi_mj[0] - ref[0]) < 1e-3
    assert abs(xi_mj[1] - ref[1]) < 1e-5
    assert abs((xi_mj[2] - ref[2] + math.pi) % (2 * math.pi) - math.pi) < 1e-5  # psi is wrapped in MuJoCo
    # the forces did something measurable (not a trivially passing comparison)
    assert abs(ref[0] - xi0[0]) > 1.0 and abs(ref[1] - xi0[1]) > 1e-3 and abs(ref[2] - xi0[2]) > 0.1


def _libration_frequency(n_segments: int, dt: float) -> float:
    """Radial tether (alpha = 0) released 0.01 rad off; l held by a stiff reel loop; the
    frequency from a least-squares fit of A cos(W t) + B sin(W t) over a third of a period."""
    sim = _sim(f"tsr.tether.n_segments={n_segments}", "tsr.initial.alpha_deg=0.5729577951308232",
               "tsr.initial.psi_deg=-90.0", "tsr.initial.psi_dot_deg_s=0.0",
               f"physics.timestep_s={dt}", f"control.period_s={dt}", "tsr.tether.rho_kg_m=0.01",
               "tsr.target.position_m=[0.0, 300.0, 0.0]", "tsr.target.velocity_m_s=[0.0, 0.0, 0.0]")
    s, m, d = sim.system, sim.model, sim.data
    s.reset()
    l0 = tm.tether_coordinates(m, d).l
    m_tot = 20.0 + 0.01 * 198.25
    T0 = 3 * W**2 * m_tot * l0  # tension that balances the tidal pull at the radial equilibrium
    period = 2 * math.pi / (math.sqrt(3) * W)
    n = int(round(period / 3 / dt))
    every = max(1, n // 400)
    ts, al = [], []
    with sim.external:
        for k in range(n):
            c = tm.tether_coordinates(m, d)  # kinematics of the last step's evaluation
            if k % every == 0:
                ts.append(k * dt)
                al.append(c.alpha)
            # l held every step: tension T0 plus a spring-damper on the deployed length
            s.apply(np.array([max(0.0, T0 + 5.0 * (c.l - l0) + 50.0 * c.ldot), 0.0, 0.0, 0.0]))
            mujoco.mj_step(m, d)
    ts, al = np.array(ts), np.array(al)

    def residual(wf):
        A = np.column_stack([np.cos(wf * ts), np.sin(wf * ts)])
        coef, *_ = np.linalg.lstsq(A, al, rcond=None)
        return float(np.sum((A @ coef - al) ** 2))

    grid = np.linspace(0.8, 1.2, 401) * math.sqrt(3) * W
    best = grid[np.argmin([residual(g) for g in grid])]
    fine = np.linspace(best - 0.001 * W, best + 0.001 * W, 201)
    return float(fine[np.argmin([residual(g) for g in fine])])


@pytest.mark.parametrize("n_segments, dt", [(1, 0.005), (10, 0.005)])
def test_radial_tether_librates_at_sqrt3_w(n_segments, dt):
    """Small in-plane libration of a radial tether: sqrt(3) w (gravity gradient), within 1 %.

    (The gripper's yaw is free on its hinge and the tether has mass, so this is not a point
    pendulum: sqrt(3) w holds for any rigid radial body in Hill; 1 % covers the chain's
    flexibility and the finite fit window.)"""
    got = _libration_frequency(n_segments, dt)
    assert got == pytest.approx(math.sqrt(3) * W, rel=0.01)


def _jacobi(sim) -> float:
    """Kinetic energy in the rotating frame + Hill potential + gravity-gradient potential +
    finger-servo springs, for every body but the (unforced) target; J."""
    m, d = sim.model, sim.data
    mujoco.mj_forward(m, d)
    Mq = np.zeros(m.nv)
    mujoco.mj_mulM(m, d, Mq, d.qvel)
    ke = 0.5 * float(d.qvel @ Mq)
    tid = m.body("target").id
    U = 0.0
    for b in range(1, m.nbody):
        mass = m.body_mass[b]
        if b == tid:
            continue
        x, _, z = d.xipos[b]
        U += mass * (-1.5 * W**2 * x * x + 0.5 * W**2 * z * z)
        R = d.ximat[b].reshape(3, 3)
        c = R.T @ np.array([1.0, 0.0, 0.0])
        U += 1.5 * W**2 * float(c @ (m.body_inertia[b] * c))
    for name in tm.SERVO_NAMES:
        a = m.actuator(name)
        q = d.qpos[m.jnt_qposadr[a.trnid[0]]]
        U += 0.5 * a.gainprm[0] * (q - d.ctrl[a.id]) ** 2
    return ke + U


def test_jacobi_integral_conserved_uncontrolled():
    """N = 1, no commands, 60 s: the Jacobi-type integral (target excluded: it is unforced)
    changes by less than 1e-6 of the kinetic energy (RK4 at 2 ms; the finger servos' damping
    is the only dissipation and the fingers barely move)."""
    sim = _sim("tsr.tether.n_segments=1", "physics.timestep_s=0.002")
    s, m, d = sim.system, sim.model, sim.data
    s.reset()
    mujoco.mj_forward(m, d)
    Mq = np.zeros(m.nv)
    mujoco.mj_mulM(m, d, Mq, d.qvel)
    ke0 = 0.5 * float(d.qvel @ Mq)
    J0 = _jacobi(sim)
    with sim.external:
        mujoco.mj_step(m, d, int(60 / 0.002))
    assert abs(_jacobi(sim) - J0) < 1e-6 * ke0 + 1e-12
