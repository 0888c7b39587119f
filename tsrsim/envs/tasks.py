"""The environment task of a system: rewards, termination, action bounds and camera.

A system's task is named by its plug-in (:attr:`tsrsim.systems.SystemPlugin.env`,
``"module:Class"``, imported on use; the bundled ones in ``tsrsim/systems/<name>/env.py``). The
equations are in docs/model/envs.md.

A task is built with the reward options (``reward={...}`` of the environment; unknown keys
are an error: its ``Weights`` dataclass) and offers ``reset(runner)``, ``after_step(runner)``,
``reward(runner) -> float``, ``terminal(runner) -> bool``, ``action_bounds(runner) -> (lo,
hi)`` and ``camera`` (body tracked, distance m, elevation deg, azimuth deg).
"""
from __future__ import annotations

import dataclasses

from tsrsim.errors import ScenarioError

__all__ = ["task_for"]


def task_for(system: str, reward: dict):
    """The task of ``system`` built with the reward options ``reward``."""
    from tsrsim.systems import available, get, load

    ref = get(system).env
    if ref is None:
        with_task = [n for n in available() if get(n).env is not None]
        raise ScenarioError("", "system", f"no environment task for system {system!r}; "
                                          f"systems with one: {', '.join(with_task)}")
    cls = load(ref)
    names = {f.name for f in dataclasses.fields(cls.Weights)}
    bad = sorted(set(reward) - names)
    if bad:
        raise ScenarioError("", "reward", f"unknown reward option(s) {bad}; expected: {', '.join(sorted(names))}")
    return cls(cls.Weights(**reward))
