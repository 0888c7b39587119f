"""Controller interface shared by every control law in tsrsim.

A controller is a small class with explicit, resettable state:

* ``reset()`` puts every internal state (integrators, filters, adaptive gains, held
  commands) back to its initial value;
* ``step(t, measurement) -> command`` is called once per control period with the
  simulation time ``t`` (s) and a measurement of the plant, and returns the actuator
  command as a 1-D float array in the order of ``actuator_names`` of the system.

Gains live in a frozen dataclass built from the scenario (``Gains.from_params(dict)``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class JointMeasurement:
    """What a joint-space controller of the dual-arm robot sees each control period.

    Attributes:
      t: simulation time, s.
      q: generalized coordinates (rad), ordered as ``names``.
      qd: their rates (rad/s).
      qdd: the simulator's exact accelerations (rad/s^2), or None when not provided.
      names: coordinate names, e.g. ("base_theta", "a1", ..., "b3").
    """

    t: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray | None = None
    names: tuple[str, ...] = field(default=())


class Controller(Protocol):
    """Protocol every tsrsim controller satisfies."""

    #: registry name, e.g. "none", "tde", "tde_asmc"
    name: str

    def reset(self) -> None:
        ...

    def step(self, t: float, measurement) -> np.ndarray:
        ...

    def state(self) -> dict[str, np.ndarray | float]:
        """Internal state worth logging (adaptive gains, sliding variables...)."""
        ...
