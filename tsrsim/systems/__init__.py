"""The system registry: each simulated system is a plug-in, found here by its name.

A system is a folder (``tsrsim/systems/<name>/``, or a module of any installed package) whose
``PLUGIN`` is a :class:`SystemPlugin`: the dataclass of its scenario block, where its
:class:`tsrsim.core.system.System` is built, which modules register its control laws,
figures and reproduction tables. Shared code reaches a system only through this registry.

Systems come from three places, in this order: the bundled ones (:data:`BUILTIN`), the
entry-point group ``tsrsim.systems`` of installed packages (``name = "pkg.mod:PLUGIN"``), and
:func:`register` (a test or a notebook). Everything but the block's dataclass is named by
``"module:attribute"`` strings and imported on first use, so listing the systems is cheap.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

__all__ = ["BUILTIN", "SystemPlugin", "UnknownSystemError", "available", "get", "load", "make_system", "register"]

#: the bundled systems: name -> the module holding its PLUGIN
BUILTIN = {"dual_arm": "tsrsim.systems.dual_arm", "tsr": "tsrsim.systems.tsr"}
ENTRY_POINT_GROUP = "tsrsim.systems"


@dataclass(frozen=True)
class SystemPlugin:
    """What the shared code knows of a system.

    Attributes:
      name: the scenario's ``system`` value and the name of its block.
      summary: one line for ``tsrsim list``.
      config: the frozen dataclass of the block (typed keys with ``spec``).
      system: ``"module:callable"``; ``callable(scenario, model=None)`` builds the System.
      controllers: modules whose import registers the system's control laws.
      metrics: ``"module:class"``; ``class(metadata)`` a
        :class:`tsrsim.analysis.summary.Metrics` subclass computing the summary from the
        per-step records in batches, live during a run and from a streamed log alike (None:
        the common metrics only: duration, status, command maxima).
      figures: modules whose import registers the system's figures (``tsrsim plot``,
        :func:`tsrsim.analysis.plotting.register_figure`).
      results: ``"module:attribute"`` of a sequence of
        :class:`tsrsim.analysis.results.ResultSet`, each a ``tsrsim results <name>`` matrix, or None.
      compare: ``tsrsim compare`` options of the system, ``(option, key, help)``: ``--option a,b``
        compares the variants ``key=a`` and ``key=b`` (a shorthand of ``--vary key=a,b``).
      render: ``"module:callable"``; ``callable(system) -> tsrsim.render.RenderSpec``, the
        cameras, markers and overlays of its videos (None: a free camera and the time only).
      env: ``"module:Class"`` of its environment task (:mod:`tsrsim.envs.tasks`: rewards,
        termination, action bounds, camera), or None (no environment).
      gym: the Gymnasium ids it declares, ``(id, scenario, default overrides)``; registered by
        :mod:`tsrsim.envs` (the overrides are a tuple of ``(key, value)``).
    """

    name: str
    summary: str
    config: type
    system: str
    controllers: tuple[str, ...] = ()
    metrics: str | None = None
    figures: tuple[str, ...] = ()
    results: str | None = None
    compare: tuple[tuple[str, str, str], ...] = ()
    render: str | None = None
    env: str | None = None
    gym: tuple[tuple[str, str, tuple[tuple[str, Any], ...]], ...] = ()


class UnknownSystemError(KeyError):
    """A system name that is not registered."""


_REGISTRY: dict[str, SystemPlugin] = {}
_discovered = False


def register(plugin: SystemPlugin) -> SystemPlugin:
    """Add (or replace) ``plugin`` under its name; returns it."""
    _REGISTRY[plugin.name] = plugin
    return plugin


def _discover() -> None:
    global _discovered
    if _discovered:
        return
    _discovered = True
    for name, module in BUILTIN.items():
        _REGISTRY.setdefault(name, importlib.import_module(module).PLUGIN)
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in _REGISTRY:
            _REGISTRY[ep.name] = ep.load()


def available() -> dict[str, str]:
    """Registered system names with their one-line summaries."""
    _discover()
    return {n: p.summary for n, p in _REGISTRY.items()}


def get(name: str) -> SystemPlugin:
    """The plug-in of system ``name``."""
    _discover()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise UnknownSystemError(f"unknown system {name!r}; expected one of: {', '.join(_REGISTRY)}") from None


def load(ref: str) -> Any:
    """The object a ``"module:attribute"`` reference names."""
    module, _, attr = ref.partition(":")
    obj = importlib.import_module(module)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj


def make_system(scenario, model=None):
    """The system of ``scenario`` (optionally on an already compiled ``model``)."""
    return load(get(scenario.system).system)(scenario, model=model)
