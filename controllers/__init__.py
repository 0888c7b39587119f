"""Control laws of tsrsim, one law per module, found by name through a registry.

Each module registers a factory with :func:`register`. The simulation core builds a
controller with :func:`make` from a :class:`ControllerContext`.

Controllers come from four places (``tsrsim list`` says which for each):

* the bundled laws (``controllers/``, ``controllers/<system>/``), registered at import;
* the entry-point group ``tsrsim.controllers`` of installed packages: ``name =
  "pkg.module:Factory"`` (the entry point's name is the controller's name);
* :func:`register`, from any code (a notebook, a test);
* a reference given as the controller's name: ``"path/to/file.py:Class"`` (a file, relative
  to the working directory) or ``"pkg.module:Class"`` (an importable module), loaded on use.

``Factory``/``Class`` is any callable ``f(context) -> controller`` (the protocol of
:mod:`controllers.base`); it may carry ``systems`` (a tuple of system names, default every
system) and ``summary`` (one line; default the first line of its docstring).
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from dataclasses import dataclass, field
from typing import Any, Callable

from controllers.base import Controller, JointMeasurement

__all__ = [
    "Controller",
    "ControllerContext",
    "JointMeasurement",
    "ENTRY_POINT_GROUP",
    "UnknownControllerError",
    "available",
    "describe",
    "load_reference",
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
    #: where it comes from (``tsrsim list``): "tsrsim", "entry point NAME = VALUE (DIST)",
    #: "registered by MODULE", "file PATH", "module MODULE"
    origin: str = "tsrsim"


_REGISTRY: dict[str, _Entry] = {}

#: Laws for every system; each system's plug-in names the modules of its own laws
#: (tsrsim.systems.SystemPlugin.controllers). Imported lazily by available()/make(); each
#: module calls register() at import.
_COMMON_MODULES = ("controllers.zero",)
ANY_SYSTEM = "*"
ENTRY_POINT_GROUP = "tsrsim.controllers"
_entry_points_loaded = False
#: user references already loaded ("file.py:Class" / "pkg.mod:Class" -> entry)
_REFERENCES: dict[str, _Entry] = {}


class UnknownControllerError(KeyError):
    """Raised for a controller name that is not registered (or not for this system), or a
    reference that cannot be loaded."""


class BadControllerError(UnknownControllerError):
    """A user's controller built, but without the protocol's methods (reported as the
    scenario's ``controller.name``)."""


#: the methods every controller has (controllers/base.py)
_PROTOCOL = ("reset", "step", "state")


def register(name: str, systems: tuple[str, ...], summary: str):
    """Decorator registering ``factory(context) -> Controller`` under ``name`` for the named
    ``systems`` (``("*",)``: every system)."""

    def deco(factory):
        module = getattr(factory, "__module__", "") or ""
        origin = "tsrsim" if module == "controllers" or module.startswith("controllers.") else f"registered by {module}"
        _REGISTRY[name] = _Entry(factory, tuple(systems), summary, origin)
        return factory

    return deco


def _entry_of(obj, origin: str) -> _Entry:
    """The registry entry of a user factory (``systems`` and ``summary`` from its attributes)."""
    if not callable(obj):
        raise TypeError(f"{obj!r} is not callable (expected a class or a function taking a ControllerContext)")
    systems = getattr(obj, "systems", (ANY_SYSTEM,))
    if isinstance(systems, str):
        systems = (systems,)
    summary = getattr(obj, "summary", None)
    if not isinstance(summary, str):
        summary = ((getattr(obj, "__doc__", None) or "").strip().splitlines() or ["(no docstring)"])[0]
    return _Entry(obj, tuple(systems), summary, origin)


def _load_entry_points() -> None:
    """Register the entry points of group ``tsrsim.controllers`` (once; a name already
    registered wins). One that fails to load is listed with its error."""
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in _REGISTRY:
            continue
        dist = getattr(getattr(ep, "dist", None), "name", None)
        origin = f"entry point {ep.name} = {ep.value}" + (f" ({dist})" if dist else "")
        try:
            _REGISTRY[ep.name] = _entry_of(ep.load(), origin)
        except Exception as exc:  # a broken package must not hide the others
            _REGISTRY[ep.name] = _Entry(_broken(ep.name, exc), (ANY_SYSTEM,), f"(cannot be loaded: {exc})", origin)


def _broken(name: str, exc: Exception):
    def factory(context):
        raise UnknownControllerError(f"controller {name!r} cannot be loaded: {type(exc).__name__}: {exc}")
    return factory


def is_reference(name: str) -> bool:
    """Whether ``name`` is a ``"file.py:Class"`` or ``"pkg.module:Class"`` reference."""
    return ":" in name


def load_reference(ref: str) -> Callable[[ControllerContext], Controller]:
    """The factory a reference names: ``"path/to/file.py:Attr"`` (a Python file, relative to
    the working directory) or ``"pkg.module:Attr"`` (an importable module). Raises
    :class:`UnknownControllerError` with one line saying what is missing."""
    return _reference_entry(ref).factory


def _reference_entry(ref: str) -> _Entry:
    entry = _REFERENCES.get(ref)
    if entry is not None:
        return entry
    where, _, attr = ref.rpartition(":")
    if not where or not attr:
        raise UnknownControllerError(f"controller {ref!r}: expected 'file.py:Class' or 'package.module:Class'")
    if where.endswith(".py") or "/" in where or "\\" in where:
        from pathlib import Path

        path = Path(where).expanduser().resolve()
        if not path.is_file():
            raise UnknownControllerError(f"controller {ref!r}: no file {where} (from {Path.cwd()})")
        modname = "tsrsim_user_" + hashlib.sha1(str(path).encode()).hexdigest()[:12] + "_" + path.stem
        module = sys.modules.get(modname)
        if module is None:
            spec = importlib.util.spec_from_file_location(modname, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[modname] = module  # (pickling a class of the file needs it)
            try:
                spec.loader.exec_module(module)
            except Exception as exc:
                del sys.modules[modname]
                raise UnknownControllerError(
                    f"controller {ref!r}: importing {where} failed: {type(exc).__name__}: {exc}") from None
        origin = f"file {path}"
    else:
        try:
            module = importlib.import_module(where)
        except Exception as exc:
            raise UnknownControllerError(
                f"controller {ref!r}: cannot import module {where!r}: {type(exc).__name__}: {exc}") from None
        origin = f"module {where}"
    obj = module
    try:
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise UnknownControllerError(f"controller {ref!r}: {where} has no attribute {attr!r}") from None
    try:
        entry = _REFERENCES[ref] = _entry_of(obj, origin)
    except TypeError as exc:
        raise UnknownControllerError(f"controller {ref!r}: {exc}") from None
    return entry


def _load_builtins(system: str | None = None) -> None:
    """Import the common laws and those of ``system`` (every registered system if None)."""
    from tsrsim import systems

    names = systems.available() if system is None else ([system] if system in systems.available() else [])
    for mod in _COMMON_MODULES + tuple(m for n in names for m in systems.get(n).controllers):
        importlib.import_module(mod)


def _for(entry: _Entry, system: str | None) -> bool:
    return system is None or system in entry.systems or ANY_SYSTEM in entry.systems


def available(system: str | None = None) -> dict[str, str]:
    """Registered controller names (for ``system`` if given) with one-line summaries (the
    bundled laws, the entry points and :func:`register`'s; not file/module references)."""
    _load_builtins(system)
    _load_entry_points()
    return {n: e.summary for n, e in sorted(_REGISTRY.items()) if _for(e, system)}


def describe(system: str | None = None) -> list[dict[str, Any]]:
    """Every registered controller (for ``system`` if given): name, systems, summary and
    origin (where it comes from), sorted by name."""
    _load_builtins(system)
    _load_entry_points()
    return [{"name": n, "systems": e.systems, "summary": e.summary, "origin": e.origin}
            for n, e in sorted(_REGISTRY.items()) if _for(e, system)]


def make(name: str, context: ControllerContext) -> Controller:
    """Build the controller ``name`` (a registered name or a reference, :func:`load_reference`)
    for ``context``."""
    _load_builtins(context.system)
    _load_entry_points()
    entry = _REGISTRY.get(name)
    if entry is None and is_reference(name):
        entry = _reference_entry(name)
        if not _for(entry, context.system):
            raise UnknownControllerError(
                f"controller {name!r} is for system(s) {', '.join(entry.systems)}, not {context.system!r}")
    if entry is None or not _for(entry, context.system):
        choices = ", ".join(available(context.system)) or "none"
        raise UnknownControllerError(
            f"unknown controller {name!r} for system {context.system!r}; expected one of: {choices} "
            f"(or 'file.py:Class' / 'package.module:Class')"
        )
    if entry.origin == "tsrsim":
        return entry.factory(context)
    try:  # user code: whatever it raises while building is a bad controller/params, one line
        controller = entry.factory(context)
    except UnknownControllerError:
        raise
    except Exception as exc:
        raise ValueError(f"controller {name!r} could not be built: {type(exc).__name__}: {exc}") from None
    missing = [m for m in _PROTOCOL if not callable(getattr(controller, m, None))]
    if missing:
        raise BadControllerError(
            f"controller {name!r} ({type(controller).__name__}) has no {', '.join(m + '()' for m in missing)}: "
            f"a controller has reset(), step(t, measurement) and state() (controllers/base.py)")
    return controller
