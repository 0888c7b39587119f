"""Environments for learning agents, from the same scenario files and keys as ``tsrsim run``.

* :func:`make_dm_env` -- a ``dm_env.Environment`` on dm_control's RL API
  (:class:`dm_control.rl.control.Environment` with a :class:`tsrsim.envs.core.Physics` over
  the system's MjData, named access ``env.physics.named.data.qpos["a1"]``, and a
  :class:`tsrsim.envs.core.Task`);
* Gymnasium environments, the ids the systems' plug-ins declare (:attr:`SystemPlugin.gym
  <tsrsim.systems.SystemPlugin>`; the bundled ``tsrsim/Detumble-v0``, scenario ``detumble``,
  and ``tsrsim/Capture-v0``, ``vbar_capture``), registered at ``import tsrsim.envs`` when
  Gymnasium is installed (``pip install tsrsim[gym]``): ``gymnasium.make("tsrsim/Detumble-v0")``;
  :func:`register_gym` registers those of a system registered later.

Observations are the system's measurement, what the controllers see (:mod:`controllers.base`;
sensor models do not exist yet: the measurement is the exact state), as a named dict of float64
arrays (dm_env; Gymnasium: a ``Dict`` space, or a flat ``Box`` with ``flatten=True``); each
system's task documents its own (``tsrsim/systems/<name>/env.py``).

Actions: the actuator command in physical units, ``actuator_names`` order, bounded by the
scenario's actuator limits (inf where unlimited). ``residual=True``: the action is added to the
scenario's bundled controller's command (learning on top of its law). Rewards and termination:
the system's task (:mod:`tsrsim.envs.tasks`) and docs/model/envs.md.
``log_path="runs/ep{episode}.mcap"`` logs each episode as ``tsrsim run`` logs a run.

Options of :func:`make_dm_env` and of the Gymnasium environments (``gymnasium.make(id, **options)``):
``overrides`` (a dict or ``KEY=VALUE`` list, as ``--set``), ``controller`` (the bundled law of
residual mode), ``duration`` (s: the time limit), ``residual``, ``qvel_noise`` (std of a Gaussian
added to every initial velocity at reset, rad/s or m/s; 0: the scenario's state), ``log_path``,
``reward`` (the task's weights), ``seed`` (dm_env: the generator of the randomisation),
``dispersions`` (initial-state and model randomisation: scenario keys to distributions in the
campaign files' syntax, ``{"dual_arm.initial.base_rate_rad_s": {"dist": "uniform", "low": 0.0,
"high": 0.01}}``, drawn at every reset from the episode's generator and applied as overrides:
:mod:`tsrsim.envs.dispersions`; the values drawn: ``env.sampled``, Gymnasium's
``info["dispersions"]``).
"""
from __future__ import annotations

import os
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; dm_control would try GLFW without it

__all__ = ["GYM_IDS", "make_dm_env", "load", "register_gym"]

#: the Gymnasium ids: id -> (scenario, default overrides), as the systems' plug-ins declare them
GYM_IDS: dict[str, tuple[str, dict[str, Any]]] = {}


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
                residual: bool = False, qvel_noise: float = 0.0, dispersions: dict[str, Any] | None = None,
                log_path=None, reward: dict[str, Any] | None = None, seed=None):
    """A ``dm_env.Environment`` (dm_control's ``control.Environment``) of ``scenario``; see the
    module docstring for the options. One step is one control period."""
    from tsrsim.envs.core import Environment, build

    sc = load(scenario, overrides, controller=controller, duration=duration)
    disp = None
    if dispersions is not None and dispersions != {}:  # (checked first: ScenarioError names the key)
        from tsrsim.envs.dispersions import Dispersions

        disp = Dispersions(sc, dispersions)
    runner = build(sc, residual=residual, qvel_noise=qvel_noise, log_path=log_path, reward=reward)
    if disp is None:
        return Environment(runner, seed)
    from tsrsim.envs.dispersions import dispersed_environment

    return dispersed_environment(runner, seed, disp, residual=residual, qvel_noise=qvel_noise, log_path=log_path)


def register_gym() -> dict[str, tuple[str, dict[str, Any]]]:
    """Collect the Gymnasium ids of every registered system into :data:`GYM_IDS` and register
    them with Gymnasium when it is installed; returns :data:`GYM_IDS`."""
    from tsrsim.systems import available, get

    for name in available():
        for env_id, scenario, overrides in get(name).gym:
            GYM_IDS.setdefault(env_id, (scenario, dict(overrides)))
    try:
        import gymnasium
    except ImportError:  # the gym extra is not installed: dm_env only
        return GYM_IDS
    for env_id, (scenario, overrides) in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="tsrsim.envs.gym:TsrsimEnv",
                               kwargs={"scenario": scenario, "overrides": overrides})
    return GYM_IDS


register_gym()
