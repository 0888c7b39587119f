"""Initial-state (and model) randomisation of an environment from scenario dispersions.

``dispersions={key: {dist: ..., ...}}`` takes the campaign files' syntax (:mod:`tsrsim.campaign.
spec`: ``uniform``, ``normal``, ``truncated_normal``, ``lognormal``, ``choice``, with
``relative``), parsed and sampled by the campaign's own code (:func:`tsrsim.campaign.spec.
parse_dispersion`, the inverse CDFs of :func:`tsrsim.campaign.sampling.ppf`). At every reset each key
draws one uniform number from the episode's generator (the environment's ``random``; Gymnasium:
``reset(seed=s)``'s ``np_random``), in the order given, before the initial-velocity noise; the
values are applied as scenario overrides and the episode runs that scenario (its log embeds it).

A key that changes the model (a mass, a geometry: found at construction by compiling the model
at trial values of the key and comparing every MjModel array) has the episode's model compiled
again; a key that does not (an initial angle or rate) reuses the compiled model, and the rest of
the simulation is built again (the system, its forces, the bundled law), which is cheap. A draw
that gives the scenario of the episode before reuses everything.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from tsrsim.errors import ScenarioError

SOURCE = "environment option 'dispersions'"

#: uniform numbers the model probe tries for a continuous dispersion (every value of a choice)
_PROBE_U = (0.1, 0.5, 0.9)


class Dispersions:
    """The dispersions of an environment over the base scenario ``base``.

    Raises ScenarioError naming the key for a malformed distribution (the campaign files'
    checks), a grid (a campaign's sweep, not a draw), the keys ``seed`` and ``scenario``, a key
    the scenario schema rejects at a value of its distribution, and a key that changes the
    action bounds (the environment's action space is fixed)."""

    def __init__(self, base, spec: dict[str, Any]):
        from tsrsim.campaign.spec import Grid, key_value, parse_dispersion

        if not isinstance(spec, dict):
            raise ScenarioError(SOURCE, "dispersions", f"expected a mapping of scenario keys to distributions, "
                                                       f"got {spec!r:.80}")
        self.base = base
        self.data = base.to_data()
        self.dists = {}
        self.base_values: dict[str, float] = {}
        for key, d in spec.items():
            key = str(key)
            if key in ("seed", "scenario"):
                raise ScenarioError(SOURCE, f"dispersions.{key}", "an environment has one base scenario and its "
                                                                  "seed; disperse the scenario's keys")
            dist = parse_dispersion(SOURCE, key, d)
            if isinstance(dist, Grid):
                raise ScenarioError(SOURCE, f"dispersions.{key}", "a grid is a campaign's sweep, not a draw at "
                                                                  "each reset; use {dist: choice, values: [...]}")
            if getattr(dist, "relative", False):
                b = key_value(self.data, key)
                if not isinstance(b, (int, float)) or isinstance(b, bool):
                    raise ScenarioError(SOURCE, f"dispersions.{key}", f"relative: expected a number in the base "
                                                                      f"scenario {base.name}, got {b!r}")
                self.base_values[key] = float(b)
            self.dists[key] = dist
        self.model_keys = self._probe()

    # ------------------------------------------------------------------ draws
    def _value(self, key: str, u: float):
        from tsrsim.campaign.sampling import plain, ppf

        v = ppf(self.dists[key], np.array([u]))
        v = plain(v[0])
        if key in self.base_values:
            v = float(v) * self.base_values[key]
        return v

    def draw(self, rng: np.random.Generator) -> dict[str, Any]:
        """One value per key (the keys' order), each the inverse CDF of one ``rng.random()``."""
        if not self.dists:
            return {}
        u = rng.random(len(self.dists))
        return {key: self._value(key, float(u[j])) for j, key in enumerate(self.dists)}

    def scenario(self, values: dict[str, Any]):
        """The base scenario with ``values`` as overrides (validated: ScenarioError names the key)."""
        from tsrsim.scenario.loader import apply_overrides, scenario_from_data

        if not values:
            return self.base
        try:
            return scenario_from_data(apply_overrides(self.data, values), self.base.name)
        except ScenarioError as exc:
            key = exc.key if exc.key in values else next(iter(values))
            raise ScenarioError(SOURCE, f"dispersions.{key}", f"value {values.get(key)!r}: {exc.expected}") from None

    # ------------------------------------------------------------------ probe
    def _trials(self, key: str) -> list:
        from tsrsim.campaign.spec import Choice

        d = self.dists[key]
        if isinstance(d, Choice):
            return list(d.values)
        return [self._value(key, u) for u in _PROBE_U]

    def _probe(self) -> tuple[str, ...]:
        """The keys whose trial values change the compiled model (each key alone over the
        base); each trial scenario validated, and its action bounds checked."""
        import types

        from tsrsim.analysis.replay import model_differences
        from tsrsim.envs.tasks import task_for
        from tsrsim.systems import make_system

        base_system = make_system(self.base)
        task = task_for(self.base.system, {})
        bounds = [np.asarray(b, dtype=float) for b in task.action_bounds(types.SimpleNamespace(system=base_system))]
        changing = []
        for key in self.dists:
            for v in self._trials(key):
                sc = self.scenario({key: v})
                system = make_system(sc)
                got = task.action_bounds(types.SimpleNamespace(system=system))
                if not all(np.array_equal(np.asarray(g, dtype=float), b) for g, b in zip(got, bounds)):
                    raise ScenarioError(SOURCE, f"dispersions.{key}", f"value {v!r} changes the action bounds; "
                                                                      "an environment's action space is fixed")
                if key not in changing and model_differences(system.model, base_system.model):
                    changing.append(key)
        return tuple(changing)


__all__ = ["Dispersions", "SOURCE"]


def dispersed_environment(runner, seed, dispersions: Dispersions, *, residual: bool, qvel_noise: float,
                          log_path):
    """The dm_env of ``runner`` (built on the base scenario) whose every reset draws its scenario."""
    from tsrsim.envs.core import Environment

    class DispersedEnvironment(Environment):
        """dm_control's Environment whose reset first draws the episode's scenario from the
        dispersions (``sampled``: the values) and, when it differs from the last one, swaps in
        the simulation of that scenario (Runner and Physics; the task, the episode count and
        the log path carried over)."""

        def __init__(self):
            super().__init__(runner, seed)
            self.dispersions = dispersions
            self.sampled: dict[str, Any] = {}
            self._scenario = dispersions.base
            self._bounds = [np.asarray(b, dtype=float).copy() for b in runner.task.action_bounds(runner)]

        def reset(self):
            values = self.dispersions.draw(self.task.random)
            sc = self.dispersions.scenario(values)
            if sc != self._scenario:
                self._swap(sc)
            self.sampled = values
            return super().reset()

        def _swap(self, sc) -> None:
            from tsrsim.core.loop import Simulation
            from tsrsim.envs.core import Physics, Runner

            old = self.runner
            reuse = not self.dispersions.model_keys
            sim = Simulation(sc, model=old.sim.model if reuse else None,
                             model_xml=old.system.model_xml if reuse else None)
            new = Runner(sim, old.task, residual=residual, qvel_noise=qvel_noise, log_path=log_path)
            got = [np.asarray(b, dtype=float) for b in new.task.action_bounds(new)]
            if not all(np.array_equal(g, b) for g, b in zip(got, self._bounds)):
                keys = ", ".join(self.dispersions.dists)
                raise ScenarioError(SOURCE, "dispersions", f"the drawn scenario ({keys}) changes the action "
                                                           "bounds; an environment's action space is fixed")
            old.close()  # (an episode left before its end: its log ends 'interrupted')
            new.episode = old.episode
            legacy = self._physics.legacy_step
            self.runner = new
            self._task.runner = new
            self._physics = Physics.of(new)
            self._physics.legacy_step = legacy
            self._n_sub_steps = new.substeps
            self._scenario = sc

    return DispersedEnvironment()
