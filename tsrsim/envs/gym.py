"""The Gymnasium environment of a tsrsim scenario (the ids in :data:`tsrsim.envs.GYM_IDS`).

A thin adapter over the dm_env one (:func:`tsrsim.envs.make_dm_env`): the same task, the same
steps. ``terminated``: divergence or the task's end (its ``terminal``); ``truncated``: the time limit.
``info``: ``t`` (s), ``error`` (the divergence message, if any), ``log_path`` (the episode's log).
"""
from __future__ import annotations

import dm_env
import gymnasium
import numpy as np
from gymnasium import spaces

from tsrsim.envs import make_dm_env

_FIRST, _LAST = dm_env.StepType.FIRST, dm_env.StepType.LAST


class TsrsimEnv(gymnasium.Env):
    """A scenario as a Gymnasium environment; options as :func:`tsrsim.envs.make_dm_env`, and
    ``flatten`` (the observation as one Box, the dict's arrays in its key order, flattened) and
    ``render_mode`` ("rgb_array": ``render()`` returns (height, width, 3) uint8 frames from
    MuJoCo's offscreen renderer, headless through ``MUJOCO_GL=egl`` or ``osmesa``)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, scenario, overrides=None, *, flatten: bool = False, render_mode=None,
                 width: int = 320, height: int = 240, **options):
        self._env = make_dm_env(scenario, overrides, **options)
        self.flatten = flatten
        self.render_mode = render_mode
        self._size = (height, width)
        self._renderer = self._renderer_model = None
        self._log_path = self._sampled = None
        lo, hi = self.runner.task.action_bounds(self.runner)
        self.action_space = spaces.Box(np.asarray(lo, np.float64), np.asarray(hi, np.float64), dtype=np.float64)
        obs = self._env.observation_spec()
        self._keys = tuple(obs)
        if flatten:
            n = sum(int(np.prod(s.shape)) for s in obs.values())
            self.observation_space = spaces.Box(-np.inf, np.inf, (n,), np.float64)
        else:
            self.observation_space = spaces.Dict(
                {k: spaces.Box(-np.inf, np.inf, s.shape, np.float64) for k, s in obs.items()})
        self.metadata = {**self.metadata, "render_fps": self.runner.sim.scenario.log.frame_rate_hz}

    @property
    def runner(self):
        """The simulation of the current episode (with dispersions, one per drawn scenario)."""
        return self._env.runner

    def _obs(self, ts):
        o = ts.observation
        if self.flatten:
            return np.concatenate([o[k].ravel() for k in self._keys])
        return {k: o[k] for k in self._keys}

    def _info(self):
        r = self.runner
        info = {"t": r.t, "error": None if r.error is None else str(r.error), "log_path": self._log_path}
        if self._sampled is not None:  # (with dispersions: this episode's drawn values)
            info["dispersions"] = dict(self._sampled)
        return info

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._env.task.random = self.np_random
        obs = self._obs(self._env.reset())
        self._episode_info()
        return obs, self._info()

    def _episode_info(self) -> None:
        """What ``info`` says of the episode, once per episode (not per step): its log, its draws."""
        path = self.runner.last_log_path
        self._log_path = None if path is None else str(path)
        self._sampled = getattr(self._env, "sampled", None)

    def step(self, action):
        ts = self._env.step(np.asarray(action, dtype=np.float64))
        if ts.step_type == _FIRST:  # stepped past the end: dm_control started a new episode
            self._episode_info()
            return self._obs(ts), 0.0, False, False, self._info()
        if ts.step_type != _LAST:
            return self._obs(ts), float(ts.reward), False, False, self._info()
        terminated = ts.discount == 0.0
        return self._obs(ts), float(ts.reward), terminated, not terminated, self._info()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        import mujoco

        from tsrsim.envs.core import render

        model = self.runner.system.model
        if self._renderer is not None and self._renderer_model is not model:  # (a dispersed model)
            self._renderer.close()
            self._renderer = None
        if self._renderer is None:
            h, w = self._size
            self._renderer = mujoco.Renderer(model, height=h, width=w)
            self._renderer_model = model
        return render(self.runner, self._renderer)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._env.close()
