"""Controller interface shared by every control law in tsrsim (bundled or a user's own).

A controller is a small class with explicit, resettable state. The loop
(:class:`tsrsim.core.loop.Simulation`) builds it once per simulation from a
:class:`controllers.ControllerContext` (``Factory(context)``), then, for every run:

* ``reset()`` -> None: puts every internal state (integrators, filters, adaptive gains, held
  commands) back to its initial value; called at the start of each run (and of each
  environment episode, :mod:`tsrsim.envs`);
* ``step(t, measurement) -> command``: called once per control period, ``t = k * period``
  (s, exact: an integer-nanosecond clock) with the measurement of the plant at ``t``;
  returns the actuator command: a 1-D float array of shape ``(len(context.actuator_names),)``
  in the order and the units of ``context.actuator_names`` (the system's actuators; limits are
  applied after it, by the system). The array may be reused from step to step: the loop
  copies what it keeps. Return a new value each step, never ``measurement``'s arrays;
* ``state() -> dict``: internal state worth logging, ``{name: float or 1-D array}`` (the
  same keys, shapes and types every step; empty: nothing logged), written each control step to
  ``/controller/state``; optional ``log_keys`` (a tuple) selects the keys logged.

Optional members: ``name`` (a string, for messages), ``gains`` (a dataclass, logged as the
``controller_gains`` metadata), ``record_applied(u)`` (told the command after the limits).

What ``measurement`` is belongs to the system (its ``measure(t)``; frames and units in its
documentation): :class:`JointMeasurement` for a joint-space plant, or a class the system
defines in its own folder (e.g. ``tsrsim/systems/<name>/measurement.py``), which its laws
import. The command's entries and units are the system's ``actuator_names``.

``context`` (:class:`controllers.ControllerContext`) gives the coordinate and actuator
names, the control period (s), the scenario's ``controller.params`` dict, the measurement
at t = 0 and ``extra`` (what the system hands its laws: nominal models, limits; see the
system's documentation).

Faults of a controller stop the run at the control step where they appear, with the
controller's name, the time and the problem (exit 1 on the command line; the log complete
up to that step): an exception raised by ``step``, a command of another shape or not numbers,
a command not finite (a divergence, reported as such), a ``step`` that takes longer than the
run's ``controller_timeout_s`` of wall time (checked when it returns).

A user's controller lives outside the package (``examples/my_laws.py``) and is named by
``file.py:Class`` or ``package.module:Class`` or published through the entry-point group
``tsrsim.controllers`` (:mod:`controllers`). Bundled gains live in a frozen dataclass built
from the scenario (``Gains.from_params(dict)``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class JointMeasurement:
    """A generic joint-space measurement: coordinates, rates and (optionally) accelerations.

    Attributes:
      t: simulation time, s.
      q: generalized coordinates (rad or m per coordinate), ordered as ``names``.
      qd: their rates (per s).
      qdd: the simulator's exact accelerations (per s^2), or None when not provided.
      names: coordinate names, in the order of ``q``.
    """

    t: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray | None = None
    names: tuple[str, ...] = field(default=())


class Controller(Protocol):
    """Protocol every tsrsim controller satisfies."""

    #: registry name, e.g. "none"
    name: str

    def reset(self) -> None:
        ...

    def step(self, t: float, measurement) -> np.ndarray:
        ...

    def state(self) -> dict[str, np.ndarray | float]:
        """Internal state worth logging (adaptive gains, sliding variables...)."""
        ...
