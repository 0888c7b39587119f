"""tsrsim: a MuJoCo testbed for space-robot capture and detumble control.

Library entry points::

    import tsrsim
    sc = tsrsim.load_scenario("detumble", {"duration_s": 5, "orbit.enabled": True})
    result = tsrsim.Simulation(sc).run("runs/detumble.mcap")
    result.status, result.t_end, result.summary
    log = tsrsim.read_log("runs/detumble.mcap")   # streamed: log.series(topic, field)

Importing the package is cheap: the scenario loader and the simulation (MuJoCo, numba)
are imported on first use of their names.
"""
from __future__ import annotations

__version__ = "0.1.0"

from tsrsim.errors import LogError, ScenarioError, SimulationError, TsrsimError  # noqa: E402

_LAZY = {"Scenario": "tsrsim.scenario", "load_scenario": "tsrsim.scenario",
         "Simulation": "tsrsim.core.loop", "RunResult": "tsrsim.core.loop", "run_scenario": "tsrsim.core.loop",
         "read_log": "tsrsim.io.log"}


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'tsrsim' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = ["LogError", "RunResult", "Scenario", "ScenarioError", "Simulation", "SimulationError",
           "TsrsimError", "__version__", "load_scenario", "read_log", "run_scenario"]
