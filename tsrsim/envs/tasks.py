"""Rewards, termination, action bounds and camera of each system's environment task.

The registry :data:`TASKS` maps a system name to its task class (``"module:Class"``, imported
on use), as :data:`tsrsim.systems.BUILTIN` maps it to its plug-in; :func:`register_task` adds
one for another system. The equations are in docs/model/envs.md.

A task is built with the reward options (``reward={...}`` of the environment; unknown keys
are an error) and offers ``reset(runner)``, ``after_step(runner)``, ``reward(runner) -> float``,
``terminal(runner) -> bool``, ``action_bounds(runner) -> (lo, hi)`` and ``camera`` (body
tracked, distance m, elevation deg, azimuth deg).
"""
from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from tsrsim.errors import ScenarioError

TASKS = {"dual_arm": "tsrsim.envs.tasks:DetumbleTask", "tsr": "tsrsim.envs.tasks:CaptureTask"}


def register_task(system: str, ref: str) -> None:
    """The environment task of ``system``: ``"module:Class"``."""
    TASKS[system] = ref


def task_for(system: str, reward: dict):
    from tsrsim.systems import load

    if system not in TASKS:
        raise ScenarioError("", "system", f"no environment task for system {system!r}; tasks: {', '.join(TASKS)}")
    cls = load(TASKS[system])
    names = {f.name for f in dataclasses.fields(cls.Weights)}
    bad = sorted(set(reward) - names)
    if bad:
        raise ScenarioError("", "reward", f"unknown reward option(s) {bad}; expected: {', '.join(sorted(names))}")
    return cls(cls.Weights(**reward))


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

    def _momentum(self, runner) -> tuple[float, float]:
        s = runner.system
        m, d = s.model, s.data
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_subtreeVel(m, d)
        return float(d.subtree_angmom[s.base_id, 2]), float(d.qpos[s._theta_adr] - s.theta0)

    def reset(self, runner) -> None:
        self.L, self.e = self._momentum(runner)
        self.L0 = max(abs(self.L), 1e-12)
        self.r = 0.0

    def after_step(self, runner) -> None:
        L, e = self._momentum(runner)
        u = runner.u
        self.r = (abs(self.L) - abs(L)) / self.L0 - runner.period * (self.w.c_tau * float(u @ u) + self.w.c_theta * e * e)
        self.L, self.e = L, e

    def reward(self, runner) -> float:
        return self.r

    def terminal(self, runner) -> bool:
        return False

    def action_bounds(self, runner):
        lim = runner.system.torque_limit
        return -lim, lim.copy()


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
