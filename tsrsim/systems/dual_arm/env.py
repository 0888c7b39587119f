"""The dual-arm robot's environment task (``tsrsim/Detumble-v0``; :mod:`tsrsim.envs`).

Observations: its :class:`controllers.base.JointMeasurement`: ``q`` (7,) rad of (base_theta,
a1, a2, a3, b1, b2, b3); ``qd`` (7,) rad/s; ``qdd`` (7,) rad/s^2 only for a residual law with
exact accelerations. Actions: the 7 torques, N m. The equations are in docs/model/envs.md.
"""
from __future__ import annotations

import dataclasses

import mujoco

__all__ = ["DetumbleTask"]


class DetumbleTask:
    """Detumble of the dual-arm robot (docs/model/envs.md, "Detumble").

    Reward of control step k (from t_k to t_{k+1} = t_k + dt)::

        r_k = (|L_k| - |L_{k+1}|) / |L_0|  -  c_tau dt sum_i u_{k,i}^2  -  c_theta dt e_{k+1}^2

    L: the compound system's angular momentum about its centre of mass, z component (N m s);
    u_k: the applied command (N m, after the limits); e: the base attitude error theta - theta_0
    (rad). The first term sums over an episode to the fraction of the initial momentum removed.
    Termination: divergence (terminal); the time limit ``duration_s`` (truncation).
    """

    @dataclasses.dataclass(frozen=True)
    class Weights:
        c_tau: float = 1e-4      # 1 / (N^2 m^2 s)
        c_theta: float = 1.0     # 1 / (rad^2 s)

    camera = ("base", 4.0, -90.0, 90.0)  # from +z, looking down on the plane

    def __init__(self, weights: Weights):
        self.w = weights

    def _momentum(self) -> tuple[float, float]:
        m, d, angmom, qpos, adr, theta0 = self._views
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_subtreeVel(m, d)
        return float(angmom[2]), float(qpos[adr] - theta0)

    def reset(self, runner) -> None:
        s = runner.system
        d = s.data  # (views of its arrays, bound once: MjData's attributes make a new view each time)
        self._views = (s.model, d, d.subtree_angmom[s.base_id], d.qpos, s._theta_adr, s.theta0)
        self._c = (runner.period, self.w.c_tau, self.w.c_theta)
        self.L, self.e = self._momentum()
        self.L0 = max(abs(self.L), 1e-12)
        self.r = 0.0

    def after_step(self, runner) -> None:
        L, e = self._momentum()
        u = runner.u
        dt, c_tau, c_theta = self._c
        self.r = (abs(self.L) - abs(L)) / self.L0 - dt * (c_tau * float(u @ u) + c_theta * e * e)
        self.L, self.e = L, e

    def reward(self, runner) -> float:
        return self.r

    def terminal(self, runner) -> bool:
        return False

    def action_bounds(self, runner):
        lim = runner.system.torque_limit
        return -lim, lim.copy()
