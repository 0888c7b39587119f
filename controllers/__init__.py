"""Control laws of tsrsim, one law per module, found by name through a registry.

Each module registers a factory with :func:`register`. The simulation core builds a
controller with :func:`make` from a :class:`ControllerContext`.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from controllers.base import Controller, JointMeasurement

__all__ = [
    "Controller",
    "ControllerContext",
    "JointMeasurement",
    "UnknownControllerError",
    "available",
    "make",
    "register",
]


@dataclass(frozen=True)
class ControllerContext:
    """Everything a controller factory may use to build itself.

    Attributes:
      system: the scenario's system name (tsrsim.systems).
      coord_names: names of the controlled coordinates, in measurement order.
      actuator_names: names of the actuators, in command order.
      control_dt: control period, s.
      params: the scenario's ``controller.params`` block (already YAML-parsed).
      initial: the measurement at t = 0 (for reference generators).
      extra: system-specific data (e.g. nominal model parameters).
    """

    system: str
    coord_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    control_dt: float
    params: dict[str, Any] = field(default_factory=dict)
    initial: Any = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class _Entry:
    factory: Callable[[ControllerContext], Controller]
    systems: tuple[str, ...]
    summary: str


_REGISTRY: dict[str, _Entry] = {}

#: Laws for every system; each system's plug-in names the modules of its own laws
#: (tsrsim.systems.SystemPlugin.controllers). Imported lazily by available()/make(); each
#: module calls register() at import.
_COMMON_MODULES = ("controllers.zero",)
ANY_SYSTEM = "*"


class UnknownControllerError(KeyError):
    """Raised for a controller name that is not registered (or not for this system)."""


def register(name: str, systems: tuple[str, ...], summary: str):
    """Decorator registering ``factory(context) -> Controller`` under ``name`` for the named
    ``systems`` (``("*",)``: every system)."""

    def deco(factory):
        _REGISTRY[name] = _Entry(factory, tuple(systems), summary)
        return factory

    return deco


def _load_builtins(system: str | None = None) -> None:
    """Import the common laws and those of ``system`` (every registered system if None)."""
    from tsrsim import systems

    names = systems.available() if system is None else ([system] if system in systems.available() else [])
    for mod in _COMMON_MODULES + tuple(m for n in names for m in systems.get(n).controllers):
        importlib.import_module(mod)


def _for(entry: _Entry, system: str | None) -> bool:
    return system is None or system in entry.systems or ANY_SYSTEM in entry.systems


def available(system: str | None = None) -> dict[str, str]:
    """Registered controller names (for ``system`` if given) with one-line summaries."""
    _load_builtins(system)
    return {n: e.summary for n, e in sorted(_REGISTRY.items()) if _for(e, system)}


def make(name: str, context: ControllerContext) -> Controller:
    """Build the controller ``name`` for ``context``."""
    _load_builtins(context.system)
    entry = _REGISTRY.get(name)
    if entry is None or not _for(entry, context.system):
        choices = ", ".join(available(context.system)) or "none"
        raise UnknownControllerError(
            f"unknown controller {name!r} for system {context.system!r}; expected one of: {choices}"
        )
    return entry.factory(context)
