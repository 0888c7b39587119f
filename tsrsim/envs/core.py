"""The environments' engine: one tsrsim simulation driven one control period at a time, as
dm_control's RL API (:class:`dm_control.rl.control.Environment` with a :class:`Physics` and a
:class:`Task`).

Nothing here simulates on its own: each episode is a run of the loop
(:meth:`tsrsim.core.loop.Simulation.start`), and each environment step is that run's one
control step (:meth:`tsrsim.core.loop.Run.step`) with the agent's action, the same code as
``tsrsim run``'s (its checks stop a diverging episode; its log writer logs an episode as
``tsrsim run`` logs a run)::

    system.before_control(t)
    u = system.apply(action [+ bundled_controller.step(t, measurement)])
    system.step(substeps)
    measurement = system.measure(t + period)

with the loop's integer-nanosecond clock. Several environments coexist in one process (the
external forces dispatch per MjData; docs/decisions/0221-per-data-passive-dispatch.md).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from dm_control.mujoco import engine
from dm_control.mujoco.wrapper import core as wrapper
from dm_control.rl import control
import dm_env
from dm_env import specs

from tsrsim.core.loop import CONTROLLER_TIMEOUT_S, Run, Simulation
from tsrsim.errors import SimulationError

#: the controller name an episode's log carries when the agent's action is the command
AGENT = "agent"


def observation_fields(measurement) -> tuple[tuple[str, bool], ...]:
    """(name, is_scalar) of the numeric fields of ``measurement`` (a dataclass,
    :mod:`controllers.base`): every one but ``t``; names and absent fields (None) left out."""
    fields = []
    for f in dataclasses.fields(measurement):
        v = getattr(measurement, f.name)
        if f.name == "t" or v is None or isinstance(v, (tuple, str)) and (not v or isinstance(v[0], str)):
            continue
        fields.append((f.name, np.ndim(v) == 0))
    return tuple(fields)


def observation_of(measurement, fields=None) -> dict[str, np.ndarray]:
    """The measurement as a named dict of float64 arrays (copies): the ``fields``
    (:func:`observation_fields`, by default those of this measurement), scalars as shape (1,)."""
    if fields is None:
        fields = observation_fields(measurement)
    get, array, f64 = measurement.__dict__, np.array, np.float64
    return {k: array((get[k],), f64) if scalar else array(get[k], f64) for k, scalar in fields}


class _Agent:
    """The 'controller' of an episode without a bundled law: the command is the action."""

    name = AGENT

    def __init__(self, n):
        self._u = np.zeros(n)

    def reset(self):
        pass

    def step(self, t, m):
        return self._u

    def state(self):
        return {}


class Runner:
    """One simulation stepped by an environment (shared by the dm_env and Gymnasium ones):
    each episode is a :class:`tsrsim.core.loop.Run` of the simulation, the loop's own control
    step driven one period at a time with the agent's action.

    Args:
      simulation: the built :class:`Simulation` of the scenario.
      task: the system's task (:mod:`tsrsim.envs.tasks`): rewards, termination, bounds, camera.
      residual: the action is added to the scenario's bundled controller's command (else the
        action is the command and the log names the controller ``agent``).
      qvel_noise: standard deviation of a Gaussian added to every velocity of the initial state
        at reset (rad/s or m/s; 0: the scenario's initial state).
      log_path: an MCAP file per episode (``{episode}`` formatted with its number), or None.
    """

    def __init__(self, simulation: Simulation, task, *, residual: bool = False, qvel_noise: float = 0.0,
                 log_path: str | None = None):
        self.sim, self.task, self.residual = simulation, task, residual
        sys_ = self.system = simulation.system
        sc = simulation.scenario
        self.n_u = len(sys_.actuator_names)
        if not residual:
            simulation.controller = _Agent(self.n_u)
            simulation.scenario = dataclasses.replace(sc, controller=dataclasses.replace(
                sc.controller, name=AGENT, params={}))
        self.controller = simulation.controller
        self.dt_ns = int(round(sc.control.period_s * 1e9))
        self.period = self.dt_ns / 1e9
        self.n_steps = int(np.floor(sc.duration_s / sc.control.period_s + 1e-9))
        self.substeps = sc.substeps
        self.qvel_noise = float(qvel_noise)
        self.log_path = log_path
        self.rng = np.random.default_rng()
        self.episode = -1
        self.run: Run | None = None
        sys_.needs_forward(self.controller)  # (what the system measures for this controller, as a run's start)
        self._meas0 = sys_.measure(0.0)  # (the Simulation reset the system: the specs need one)
        self.obs_fields = observation_fields(self._meas0)  # (one layout for every step's observation)
        self._u0 = np.zeros(self.n_u)
        self.last_log_path: Path | None = None
        self._shape = (self.n_u,)

    # The episode's run: its step count, measurement, commands and stop.
    @property
    def k(self) -> int:
        return 0 if self.run is None else self.run.k

    @property
    def meas(self):
        return self._meas0 if self.run is None else self.run.meas

    @property
    def u(self) -> np.ndarray:
        return self._u0 if self.run is None else self.run.u

    @property
    def command(self) -> np.ndarray:
        return self._u0 if self.run is None else self.run.command

    @property
    def error(self) -> SimulationError | None:
        return None if self.run is None else self.run.error

    @property
    def t(self) -> float:
        return self.k * self.dt_ns / 1e9

    # ------------------------------------------------------------- episodes
    def _perturb(self, system) -> None:
        if self.qvel_noise > 0.0:
            d = system.data
            d.qvel[:] += self.rng.normal(0.0, self.qvel_noise, size=d.qvel.shape)

    def _command_log(self, log):
        """The episode's commands in its log, for ``tsrsim replay`` (tsrsim.analysis.replay)."""
        from tsrsim.analysis.replay import CommandLog

        return CommandLog(log, self.system.actuator_names, mode="residual" if self.residual else AGENT,
                          episode=self.episode).write

    def reset(self) -> None:
        if self.run is not None:
            self.run.finish("interrupted")  # (an episode left before its end; nothing if it ended)
        self.episode += 1
        path = None
        if self.log_path is not None:
            path = Path(str(self.log_path).format(episode=self.episode))
            self.last_log_path = path
        # (agent-only: the controller is the agent's stand-in, no law to watch: no watchdog thread)
        timeout = CONTROLLER_TIMEOUT_S if self.residual else None
        self.run = self.sim.start(path, None, residual=self.residual, initialize=self._perturb, stream=self.episode,
                                  commands=self._command_log, controller_timeout_s=timeout)
        if self.run.error is not None:  # a bad initial state: the episode is over
            self.run.finish()
        self.task.reset(self)

    def step(self, action) -> None:
        """One control period with ``action`` (the loop's step: :meth:`tsrsim.core.loop.Run.step`),
        then the task's update; the episode's log ends with the episode. Nothing once it has ended."""
        run = self.run
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self._shape:
            raise ValueError(f"action: expected shape ({self.n_u},) ({', '.join(self.system.actuator_names)}), "
                             f"got {a.shape}")
        if run.closed:
            return
        if not run.step(a):
            run.finish()
            return
        self.task.after_step(self)
        if run.k >= self.n_steps or self.task.terminal(self):
            run.finish()

    def done(self) -> bool:
        return self.error is not None or self.k >= self.n_steps or self.task.terminal(self)

    def close(self) -> None:
        if self.run is not None:
            self.run.finish("interrupted")  # (an episode left before its end; nothing if it ended)


class Physics(engine.Physics):
    """dm_control's Physics over the system's own MjData (named access: ``physics.named.data.qpos
    ["a1"]``); ``step(n)`` is ``n`` of the scenario's physics steps, by the system."""

    @classmethod
    def of(cls, runner: Runner) -> "Physics":
        phys = cls(wrapper.MjData(runner.system.data))
        phys._runner = runner
        return phys

    def step(self, nstep: int = 1) -> None:
        self._runner.system.step(nstep)

    def timestep(self) -> float:
        return self._runner.sim.scenario.physics.timestep_s

    def reset(self, keyframe_id=None) -> None:
        pass  # the task's initialize_episode resets the system (the scenario's initial state)

    def after_reset(self) -> None:
        pass  # (the system's reset ran its forward pass)


class Task(control.Task):
    """The system's task on dm_control's API: observation = the measurement, action = the
    command (physical units, the actuator limits as bounds), reward and termination of
    :mod:`tsrsim.envs.tasks`."""

    def __init__(self, runner: Runner, random=None):
        super().__init__()
        self.runner = runner
        self.random = random

    @property
    def random(self):
        return self._random

    @random.setter
    def random(self, value):
        self._random = value if isinstance(value, np.random.Generator) else np.random.default_rng(value)

    def initialize_episode(self, physics) -> None:
        self.runner.rng = self._random
        self.runner.reset()

    def before_step(self, action, physics) -> None:
        self.runner.step(action)  # the whole control period (Environment.step: no physics.step after it)

    def action_spec(self, physics):
        lo, hi = self.runner.task.action_bounds(self.runner)
        return specs.BoundedArray((self.runner.n_u,), np.float64, lo, hi,
                                  name=",".join(self.runner.system.actuator_names))

    def get_observation(self, physics) -> dict[str, np.ndarray]:
        r = self.runner
        return observation_of(r.meas, r.obs_fields)

    def observation_spec(self, physics):
        r = self.runner
        return {k: specs.Array(v.shape, v.dtype, name=k) for k, v in observation_of(r.meas, r.obs_fields).items()}

    def get_reward(self, physics) -> float:
        r = self.runner
        return 0.0 if r.error is not None else float(r.task.reward(r))

    def get_termination(self, physics):
        """0 (terminal: divergence, the task's end such as a capture), 1 (time limit: a
        truncation, the episode could go on), None (going on)."""
        r = self.runner
        if r.error is not None or r.task.terminal(r):
            return 0.0
        if r.k >= r.n_steps:
            return 1.0
        return None


class Environment(control.Environment):
    """dm_control's :class:`control.Environment` of a tsrsim scenario (:func:`tsrsim.envs.make_dm_env`)."""

    def __init__(self, runner: Runner, seed=None):
        self.runner = runner
        super().__init__(Physics.of(runner), Task(runner, seed), n_sub_steps=runner.substeps)

    def step(self, action) -> dm_env.TimeStep:
        """dm_control's step, with the control period made by the loop's step (the task's
        ``before_step``) instead of a separate ``physics.step``."""
        if self._reset_next_step:
            return self.reset()
        task, physics = self._task, self._physics
        task.before_step(action, physics)
        reward = task.get_reward(physics)
        observation = task.get_observation(physics)
        if self._flat_observation:
            observation = control.flatten_observation(observation)
        self._step_count += 1
        discount = 1.0 if self._step_count >= self._step_limit else task.get_termination(physics)
        if discount is not None:
            self._reset_next_step = True
            return dm_env.TimeStep(dm_env.StepType.LAST, reward, discount, observation)
        return dm_env.TimeStep(dm_env.StepType.MID, reward, 1.0, observation)

    def close(self) -> None:
        self.runner.close()

    def __del__(self):
        try:
            self.runner.close()
        except Exception:
            pass


def render(runner: Runner, renderer: "mujoco.Renderer") -> np.ndarray:
    """An RGB frame (H, W, 3, uint8) of the current state from the task's camera."""
    cam = mujoco.MjvCamera()
    body, distance, elevation, azimuth = runner.task.camera
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = runner.system.model.body(body).id
    cam.distance, cam.elevation, cam.azimuth = distance, elevation, azimuth
    renderer.update_scene(runner.system.data, camera=cam)
    return renderer.render()


def build(scenario, *, residual: bool = False, qvel_noise: float = 0.0, log_path=None,
          reward: dict[str, Any] | None = None) -> Runner:
    """A Runner for ``scenario`` (a :class:`tsrsim.scenario.Scenario`)."""
    from tsrsim.envs.tasks import task_for

    sim = Simulation(scenario)
    return Runner(sim, task_for(scenario.system, reward or {}), residual=residual, qvel_noise=qvel_noise,
                  log_path=log_path)


__all__ = ["AGENT", "Environment", "Physics", "Runner", "Task", "build", "observation_fields", "observation_of", "render"]
