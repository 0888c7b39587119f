"""The environments' engine: one tsrsim simulation driven one control period at a time, as
dm_control's RL API (:class:`dm_control.rl.control.Environment` with a :class:`Physics` and a
:class:`Task`).

Nothing here simulates on its own: the pieces are the loop's (:class:`tsrsim.core.loop.
Simulation` builds the system, the external forces and the bundled controller; its checks stop
a diverging episode; its log writer logs an episode as ``tsrsim run`` logs a run), and each
control period calls the system exactly as the loop does (:mod:`tsrsim.core.system`)::

    system.before_control(t)
    u = system.apply(action [+ bundled_controller.step(t, measurement)])
    system.step(substeps)                  # Physics.step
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
from dm_env import specs

import controllers
from tsrsim.core.loop import ABSURD, _FLAG_FINAL, _FLAG_FRAMES, _FLAG_NO_CONTROLLER, Simulation, _StepLog, _within
from tsrsim.errors import ControllerError, SimulationError

#: the controller name an episode's log carries when the agent's action is the command
AGENT = "agent"


_OBS_FIELDS: dict[type, tuple[tuple[str, bool], ...]] = {}


def _obs_fields(measurement) -> tuple[tuple[str, bool], ...]:
    """(name, is_scalar) of the numeric fields of a measurement of this type (cached per type)."""
    fields = []
    for f in dataclasses.fields(measurement):
        v = getattr(measurement, f.name)
        if f.name == "t" or v is None or isinstance(v, (tuple, str)) and (not v or isinstance(v[0], str)):
            continue
        fields.append((f.name, np.ndim(v) == 0))
    return tuple(fields)


def observation_of(measurement) -> dict[str, np.ndarray]:
    """The measurement (a dataclass, :mod:`controllers.base`) as a named dict of float64 arrays
    (copies): every numeric field but ``t``, scalars as shape (1,); names and absent fields
    (None) left out. The fields are those of the first measurement of its type."""
    fields = _OBS_FIELDS.get(type(measurement))
    if fields is None:
        fields = _OBS_FIELDS[type(measurement)] = _obs_fields(measurement)
    get = measurement.__dict__
    return {k: np.array((get[k],) if scalar else get[k], dtype=np.float64) for k, scalar in fields}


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
    """One simulation stepped by an environment (shared by the dm_env and Gymnasium ones).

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
        self.forward = sys_.needs_forward(self.controller) or (log_path is not None and sys_.log_needs_forward)
        self.frame_every = max(1, int(round(1.0 / (sc.log.frame_rate_hz * sc.control.period_s))))
        self.rng = np.random.default_rng()
        self.episode = -1
        self._ext = None
        self._log = None
        self.k = 0
        self.error: SimulationError | None = None
        self.u = np.zeros(self.n_u)
        self.meas = sys_.measure(0.0)  # (the Simulation reset the system: the specs need one)
        self.last_log_path: Path | None = None
        simulation._warning_messages = []
        self._warned = sys_.data.warning.number  # (a view of MjData's counters)

    # ------------------------------------------------------------- episodes
    def reset(self) -> None:
        self._end_log("interrupted")  # (an episode left before its end)
        sim, system = self.sim, self.system
        if self._ext is None:  # the external forces stay installed for this data until close()
            self._ext = system.external_context(sim.external)
            self._ext.__enter__()
        system.reset()
        if self.qvel_noise > 0.0:
            d = system.data
            d.qvel[:] += self.rng.normal(0.0, self.qvel_noise, size=d.qvel.shape)
        self.controller.reset()
        mujoco.mj_forward(system.model, system.data)
        self.k, self.error = 0, None
        self.u = np.zeros(self.n_u)
        self.episode += 1
        if self.log_path is not None:
            path = Path(str(self.log_path).format(episode=self.episode))
            path.parent.mkdir(parents=True, exist_ok=True)
            self._log = _StepLog(sim, sim._open_log(path))
            self.last_log_path = path
            # (package "agent": the command of every step for `tsrsim replay`; tsrsim.analysis.replay)
            from tsrsim.analysis.replay import CommandLog
            self._commands = CommandLog(self._log.log, self.system.actuator_names,
                                        mode="residual" if self.residual else AGENT, episode=self.episode)
        self.error = sim._warning_error(0.0, "before the first step") or sim._bad_state(0.0)
        self._measure, self._apply = system.measure, system.apply
        if sim.errors is not None:  # the scenario's sensor and actuator models (tsrsim.core.sensors)
            self._measure, self._apply = sim.errors.wrap(
                system.measure, system.apply, self._log.log if self._log is not None else None, self.dt_ns,
                stream=self.episode)
        self.meas = self._measure(0.0)
        self.task.reset(self)

    @property
    def t(self) -> float:
        return self.k * self.dt_ns / 1e9

    def before_step(self, action) -> None:
        """The command of control step k (the action, plus the bundled law's in residual mode),
        checked as the loop checks it, applied and logged."""
        if self.error is not None:
            return
        t_ns = self.k * self.dt_ns
        t = t_ns / 1e9
        self.system.before_control(t)
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.n_u,):
            raise ValueError(f"action: expected shape ({self.n_u},) ({', '.join(self.system.actuator_names)}), "
                             f"got {a.shape}")
        cmd = self.controller.step(t, self.meas) + a if self.residual else a
        if not _within(cmd, ABSURD):
            self.error = self.sim._command_error(t, cmd)
            if self.error is not None:
                self._stop()
                return
        self.command = cmd
        if self._log is not None:  # (package "agent": the command as it enters the actuators, for replay)
            self._commands.write(t_ns, cmd)
        self.u = self._apply(cmd)
        rec = getattr(self.controller, "record_applied", None)
        if rec is not None:
            rec(self.u)
        if self._log is not None:
            self._log.step(t_ns, self.u, _FLAG_FRAMES if self.k % self.frame_every == 0 else 0)

    def physics_step(self) -> None:
        """The physics of one control period, the forward pass, MuJoCo's warnings checked."""
        if self.error is not None:
            return
        system, d = self.system, self.system.data
        system.step(self.substeps)
        if self.forward:
            mujoco.mj_forward(system.model, d)
        if self._warned.any():  # MuJoCo's warning counters (zeroed at reset)
            self.error = self.sim._warning_error(self.t, f"in the control step from t = {self.t:.9g} s")
            if self.error is not None:
                self._stop()
                return

    def after_step(self) -> None:
        if self.error is not None:
            return
        self.k += 1
        self.meas = self._measure(self.k * self.dt_ns / 1e9)
        self.task.after_step(self)
        if self.done():
            self._end_log()

    def done(self) -> bool:
        return self.error is not None or self.k >= self.n_steps or self.task.terminal(self)

    def _stop(self) -> None:
        """End the episode's log at step k (the state there, the last command held), as the loop does."""
        if self._log is not None and np.all(np.isfinite(self.system.state_vector())):
            self._log.step(self.k * self.dt_ns, self.u, _FLAG_FRAMES | _FLAG_NO_CONTROLLER)
        self._close_log("failed" if isinstance(self.error, ControllerError) else "diverged")

    def _end_log(self, status: str = "completed") -> None:
        if self._log is not None:
            self._log.step(self.k * self.dt_ns, self.u, _FLAG_FRAMES | _FLAG_NO_CONTROLLER | _FLAG_FINAL)
            self._close_log(status)

    def _close_log(self, status: str) -> None:
        """Close the episode's log with the run's end record (its status), as the loop does."""
        if self._log is not None:
            self.sim._close_log(self._log, status)
            self._log = None

    def close(self) -> None:
        self._end_log("interrupted")  # (an episode left before its end)
        if self._ext is not None:
            self._ext.__exit__(None, None, None)
            self._ext = None


class Physics(engine.Physics):
    """dm_control's Physics over the system's own MjData (named access: ``physics.named.data.qpos
    ["a1"]``); ``step(n)`` is ``n`` of the scenario's physics steps, by the system."""

    @classmethod
    def of(cls, runner: Runner) -> "Physics":
        phys = cls(wrapper.MjData(runner.system.data))
        phys._runner = runner
        return phys

    def step(self, nstep: int = 1) -> None:
        self._runner.physics_step()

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
        self.runner.before_step(action)

    def after_step(self, physics) -> None:
        self.runner.after_step()

    def action_spec(self, physics):
        lo, hi = self.runner.task.action_bounds(self.runner)
        return specs.BoundedArray((self.runner.n_u,), np.float64, lo, hi,
                                  name=",".join(self.runner.system.actuator_names))

    def get_observation(self, physics) -> dict[str, np.ndarray]:
        return observation_of(self.runner.meas)

    def observation_spec(self, physics):
        return {k: specs.Array(v.shape, v.dtype, name=k) for k, v in observation_of(self.runner.meas).items()}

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


__all__ = ["AGENT", "Environment", "Physics", "Runner", "Task", "build", "observation_of", "render"]
