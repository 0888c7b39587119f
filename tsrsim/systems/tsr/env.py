"""The tethered space robot's environment task (``tsrsim/Capture-v0``; :mod:`tsrsim.envs`).

Observations: its :class:`tsrsim.systems.tsr.measurement.TSRMeasurement`: ``xi`` (l m,
alpha rad, psi rad), ``xid`` (m/s, rad/s, rad/s), ``r_handle_O`` / ``v_handle_O`` /
``a_handle_O`` (2,) m, m/s, m/s^2 in orbital axes, ``psi_t`` rad, ``psid_t`` rad/s,
``psidd_t`` rad/s^2 (1,), ``contact_wrench_O`` (7, 3) N, N, N m. Actions: T N, F_x_O N,
F_y_O N, tau_z N m. The equations are in docs/model/envs.md.
"""
from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

__all__ = ["CaptureTask"]


class CaptureTask:
    """Capture of the spinning target by the tethered gripper (docs/model/envs.md, "Capture").

    Reward of control step k::

        r_k = - c_d dt d_{k+1}  -  c_J J_k  +  B [captured_{k+1}]  -  c_T dt v_k

    d: distance (m) of the handle axis from the capture-area centre in the gripper plane;
    J_k = dt sum_p |F_p| (N s): the contact impulse of the 7 contact places over the step
    (forces measured at t_{k+1}); captured: the fingers at their closed limit, the handle
    within the cage (2 handle radii) and the relative motion below 0.05 m/s and 2 deg/s at
    t_{k+1}; v_k = max(0, T_min - T_k) + max(0, T_k - T_max) (N): the commanded reel tension
    beyond [tension_min_N, tension_max_N] (the reel can only pull). Termination: capture and
    divergence (terminal); the time limit (truncation).
    """

    @dataclasses.dataclass(frozen=True)
    class Weights:
        c_d: float = 1.0         # 1 / (m s)
        c_J: float = 0.1         # 1 / (N s)
        bonus: float = 100.0
        c_T: float = 0.01        # 1 / (N s)

    camera = ("gripper", 3.0, -90.0, 90.0)

    def __init__(self, weights: Weights):
        self.w = weights

    def reset(self, runner) -> None:
        self.captured = False
        self.r = 0.0

    def _captured(self, runner) -> tuple[bool, float]:
        s = runner.system
        closed, rel, inside = s._cage_geometry()
        if not (closed and inside):
            return False, math.hypot(rel[0], rel[1])
        dv, dw = s._relative_motion()
        return dv < 0.05 and dw < math.radians(2.0), math.hypot(rel[0], rel[1])

    def after_step(self, runner) -> None:
        s, w, dt = runner.system, self.w, runner.period
        mujoco.mj_kinematics(s.model, s.data)
        mujoco.mj_comPos(s.model, s.data)
        mujoco.mj_comVel(s.model, s.data)
        self.captured, dist = self._captured(runner)
        F = np.asarray(runner.meas.contact_wrench_O)[:, :2]
        J = dt * float(np.sum(np.hypot(F[:, 0], F[:, 1])))
        act = s.scenario.tsr.actuators
        T = float(runner.command[0])
        t_max = act.tension_max_N if act.tension_max_N is not None else math.inf
        v = max(0.0, act.tension_min_N - T) + max(0.0, T - t_max)
        self.r = -w.c_d * dt * dist - w.c_J * J + (w.bonus if self.captured else 0.0) - w.c_T * dt * v

    def reward(self, runner) -> float:
        return self.r

    def terminal(self, runner) -> bool:
        return self.captured

    def action_bounds(self, runner):
        act = runner.system.scenario.tsr.actuators
        inf = math.inf
        T = act.tension_max_N if act.tension_max_N is not None else inf
        F = act.thrust_max_N if act.thrust_max_N is not None else inf
        tz = act.torque_max_N_m if act.torque_max_N_m is not None else inf
        return np.array([0.0, -F, -F, -tz]), np.array([T, F, F, tz])
