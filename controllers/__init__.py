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
      system: system name ("dual_arm", "tsr").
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

# Modules imported lazily by available()/make(); each calls register() at import.
_BUILTIN_MODULES = ("controllers.zero", "controllers.tde", "controllers.tde_asmc", "controllers.tc", "controllers.artc")


class UnknownControllerError(KeyError):
    """Raised for a controller name that is not registered (or not for this system)."""


def register(name: str, systems: tuple[str, ...], summary: str):
    """Decorator registering ``factory(context) -> Controller`` under ``name``."""

    def deco(factory):
        _REGISTRY[name] = _Entry(factory, tuple(systems), summary)
        return factory

    return deco


def _load_builtins() -> None:
    for mod in _BUILTIN_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:  # a law not written yet
            if exc.name != mod:
                raise


def available(system: str | None = None) -> dict[str, str]:
    """Registered controller names (for ``system`` if given) with one-line summaries."""
    _load_builtins()
    return {
        n: e.summary
        for n, e in sorted(_REGISTRY.items())
        if system is None or system in e.systems
    }


def make(name: str, context: ControllerContext) -> Controller:
    """Build the controller ``name`` for ``context``."""
    _load_builtins()
    entry = _REGISTRY.get(name)
    if entry is None or context.system not in entry.systems:
        choices = ", ".join(available(context.system)) or "none"
        raise UnknownControllerError(
            f"unknown controller {name!r} for system {context.system!r}; expected one of: {choices}"
        )
    return entry.factory(context)
