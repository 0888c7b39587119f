"""The interface a simulated system offers the loop (:meth:`tsrsim.core.loop.Simulation.run`).

A system builds its MuJoCo model from a scenario, measures it for its controllers, applies
their commands and steps the physics. The loop calls exactly these members, once per control
period, in this order::

    system.before_control(t)          # the system's own actuators (e.g. a finger schedule)
    u = system.apply(controller.step(t, measurement))
    system.step(substeps)             # the physics of one control period
    measurement = system.measure(t + period)

with ``t = k * dt_ns * 1e-9`` (an integer-nanosecond clock). ``state_vector`` and
``state_names`` serve the divergence checks, replay and recorded states. The log hooks
(``log_channels``, ``log_step`` and the writer process's optional ones) belong to the log
writer (:mod:`tsrsim.io.log`), not to the loop.

:class:`SystemBase` gives the defaults (no own actuators, plain ``mj_step``, no forward pass
needed for the measurement, the external forces as given); a system subclasses it, or
provides every member of :class:`System` itself.
"""
from __future__ import annotations

from typing import Any, ClassVar, Protocol, runtime_checkable

import mujoco
import numpy as np


@runtime_checkable
class System(Protocol):
    """What the loop needs of a simulated system."""

    #: the scenario's ``system`` name
    name: ClassVar[str]
    model: mujoco.MjModel
    data: mujoco.MjData
    #: the MJCF of ``model`` (embedded in the log), or None when the model was given
    model_xml: str | None
    #: names of the controlled coordinates, in measurement order
    coord_names: tuple[str, ...]
    #: names of the actuators, in command order
    actuator_names: tuple[str, ...]
    #: their units ("N", "N m"), in command order (messages; empty: not stated)
    actuator_units: tuple[str, ...]
    #: names of the components of :meth:`state_vector`
    state_names: tuple[str, ...]
    #: bodies the orbital forces leave alone (beside the scenario's ``orbit.disabled_bodies``)
    orbit_disabled_bodies: tuple[str, ...]

    def reset(self) -> None:
        """The scenario's initial state in ``data`` (with a forward pass)."""

    def controller_extra(self) -> dict[str, Any]:
        """What a controller may know beyond its measurements (ControllerContext.extra)."""

    def external_context(self, external):
        """The context manager that installs the external forces for a run (``external``,
        a :class:`tsrsim.core.external_forces.ExternalForces`, possibly with the system's own loads added)."""

    def needs_forward(self, controller) -> bool:
        """Whether :meth:`measure` needs a forward pass after the physics steps (e.g. for
        the simulator's accelerations); without it the loop skips that pass. Called once at
        the start of each run (and of each environment episode), before the first step; a
        system may keep the answer for its own use (the dual arm's :meth:`log_step` then runs
        the coming step's forward pass itself)."""

    #: Whether :meth:`log_step` reads quantities of a forward pass at the logged state (False:
    #: it computes what it logs itself).
    log_needs_forward: bool

    def before_control(self, t: float) -> None:
        """The system's own actuator commands at time ``t`` (s), before the controller's."""

    def measure(self, t: float) -> Any:
        """The controller's measurement at time ``t`` (s), from the current state."""

    def apply(self, command: np.ndarray) -> np.ndarray:
        """Write ``command`` to the actuators (limits applied); return what acts."""

    def step(self, n: int) -> None:
        """``n`` physics steps of the scenario's ``physics.timestep_s``."""

    def state_vector(self) -> np.ndarray:
        """The state (a new array), named by :attr:`state_names`."""

    def log_channels(self, log) -> None:
        """Register the system's log channels (the log writer's)."""

    def log_step(self, log, t_ns: int, command: np.ndarray) -> None:
        """Write the system's messages of one control step (the log writer's)."""


class SystemBase:
    """Defaults of the optional members of :class:`System`."""

    model_xml: str | None = None
    actuator_units: tuple[str, ...] = ()
    orbit_disabled_bodies: tuple[str, ...] = ()
    log_needs_forward: bool = True
    model: mujoco.MjModel
    data: mujoco.MjData

    def controller_extra(self) -> dict[str, Any]:
        return {}

    def external_context(self, external):
        return external

    def needs_forward(self, controller) -> bool:
        return True

    def before_control(self, t: float) -> None:
        pass

    def step(self, n: int) -> None:
        mujoco.mj_step(self.model, self.data, n)
