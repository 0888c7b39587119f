"""The ``none`` controller: zero commands on every actuator (free response)."""
from __future__ import annotations

import numpy as np

from controllers import ControllerContext, register


class ZeroController:
    """tau = 0 for every actuator; no internal state."""

    name = "none"

    def __init__(self, n_actuators: int):
        self._u = np.zeros(n_actuators)

    def reset(self) -> None:
        pass

    def step(self, t: float, measurement) -> np.ndarray:
        return self._u

    def state(self) -> dict:
        return {}


@register("none", systems=("*",), summary="zero commands (free response)")
def _make(context: ControllerContext) -> ZeroController:
    if context.params:
        raise ValueError(f"controller 'none' takes no params, got {sorted(context.params)}")
    return ZeroController(len(context.actuator_names))
