"""Environments for learning agents, from the same scenario files and keys as ``tsrsim run``.

* :func:`make_dm_env` -- a ``dm_env.Environment`` on dm_control's RL API
  (:class:`dm_control.rl.control.Environment` with a :class:`tsrsim.envs.core.Physics` over
  the system's MjData, named access ``env.physics.named.data.qpos["a1"]``, and a
  :class:`tsrsim.envs.core.Task`);
* Gymnasium environments ``tsrsim/Detumble-v0`` (scenario ``detumble``) and
  ``tsrsim/Capture-v0`` (``vbar_capture``), registered at ``import tsrsim.envs`` when
  Gymnasium is installed (``pip install tsrsim[gym]``): ``gymnasium.make("tsrsim/Detumble-v0")``.

Observations are the system's measurement, what the controllers see (:mod:`controllers.base`;
sensor models do not exist yet: the measurement is the exact state), as a named dict of float64
arrays (dm_env; Gymnasium: a ``Dict`` space, or a flat ``Box`` with ``flatten=True``):

* dual_arm (:class:`controllers.base.JointMeasurement`): ``q`` (7,) rad of (base_theta, a1,
  a2, a3, b1, b2, b3); ``qd`` (7,) rad/s; ``qdd`` (7,) rad/s^2 only for a residual law with exact
  accelerations;
* tsr (:class:`controllers.base.TSRMeasurement`): ``xi`` (l m, alpha rad, psi rad), ``xid``
  (m/s, rad/s, rad/s), ``r_handle_O`` / ``v_handle_O`` / ``a_handle_O`` (2,) m, m/s, m/s^2 in
  orbital axes, ``psi_t`` rad, ``psid_t`` rad/s, ``psidd_t`` rad/s^2 (1,), ``contact_wrench_O``
  (7, 3) N, N, N m.

Actions: the actuator command in physical units, ``actuator_names`` order (dual_arm: 7 torques
N m; tsr: T N, F_x_O N, F_y_O N, tau_z N m), bounded by the scenario's actuator limits (inf
where unlimited). ``residual=True``: the action is added to the scenario's bundled controller's
command (learning on top of TDE-ASMC or ARTC). Rewards and termination: :mod:`tsrsim.envs.tasks`
and docs/model/envs.md. ``log_path="runs/ep{episode}.mcap"`` logs each episode as ``tsrsim run``
logs a run.

Options of :func:`make_dm_env` and of the Gymnasium environments (``gymnasium.make(id, **options)``):
``overrides`` (a dict or ``KEY=VALUE`` list, as ``--set``), ``controller`` (the bundled law of
residual mode), ``duration`` (s: the time limit), ``residual``, ``qvel_noise`` (std of a Gaussian
added to every initial velocity at reset, rad/s or m/s; 0: the scenario's state), ``log_path``,
``reward`` (the task's weights), ``seed`` (dm_env: the generator of the randomisation).
"""
from __future__ import annotations

import os
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; dm_control would try GLFW without it

__all__ = ["GYM_IDS", "make_dm_env", "load"]

#: the Gymnasium ids and their scenarios and default overrides (the actuator limits that bound
#: the action space; docs/decisions/0405-gym-default-actuator-limits.md)
GYM_IDS = {
    "tsrsim/Detumble-v0": ("detumble", {"dual_arm.torque_limits.base_N_m": 50.0,
                                        "dual_arm.torque_limits.joint_N_m": 50.0}),
    "tsrsim/Capture-v0": ("vbar_capture", {"tsr.actuators.tension_max_N": 50.0,
                                           "tsr.actuators.thrust_max_N": 20.0,
                                           "tsr.actuators.torque_max_N_m": 5.0}),
}


def load(scenario, overrides=None, *, controller: str | None = None, duration: float | None = None):
    """The scenario of an environment: a :class:`tsrsim.scenario.Scenario`, or a bundled name
    or a file with ``overrides``, ``controller`` and ``duration`` as :func:`tsrsim.load_scenario`."""
    from tsrsim.scenario import Scenario, load_scenario

    if isinstance(scenario, Scenario):
        if overrides or controller or duration is not None:
            raise TypeError("overrides/controller/duration apply to a scenario name or path, not a Scenario")
        return scenario
    return load_scenario(scenario, overrides, controller=controller, duration=duration)


def make_dm_env(scenario, overrides=None, *, controller: str | None = None, duration: float | None = None,
                residual: bool = False, qvel_noise: float = 0.0, log_path=None,
                reward: dict[str, Any] | None = None, seed=None):
    """A ``dm_env.Environment`` (dm_control's ``control.Environment``) of ``scenario``; see the
    module docstring for the options. One step is one control period."""
    from tsrsim.envs.core import Environment, build

    sc = load(scenario, overrides, controller=controller, duration=duration)
    runner = build(sc, residual=residual, qvel_noise=qvel_noise, log_path=log_path, reward=reward)
    return Environment(runner, seed)


def _register_gym() -> None:
    try:
        import gymnasium
    except ImportError:  # the gym extra is not installed: dm_env only
        return
    for env_id, (scenario, overrides) in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="tsrsim.envs.gym:TsrsimEnv",
                               kwargs={"scenario": scenario, "overrides": overrides})


_register_gym()
