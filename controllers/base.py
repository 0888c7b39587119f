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

What ``measurement`` is, per system (frames, units):

========  ==================  ===========================================================
system    measurement         command (``actuator_names``, units)
========  ==================  ===========================================================
dual_arm  :class:`JointMeasurement`  (base_torque, tau_a1..a3, tau_b1..b3), N m: the base
                              torque about z (external) and the 6 joint torques
tsr       :class:`TSRMeasurement`    (T N reel tension >= 0, F_x_O N, F_y_O N thrust at the
                              gripper in orbital axes, tau_z N m yaw torque)
========  ==================  ===========================================================

``context`` (:class:`controllers.ControllerContext`) gives the coordinate and actuator
names, the control period (s), the scenario's ``controller.params`` dict, the measurement
at t = 0 and ``extra`` (dual_arm: ``effective_inertia_nominal`` (7, 7) kg m^2 and
``torque_limit`` (7,) N m, inf where unlimited; tsr: the nominal model and the tension floor).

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


@dataclass(frozen=True)
class TSRMeasurement:
    """What a capture controller of the tethered space robot sees each control period.

    Frames: O xyz is the platform orbital frame (x radial, y along-track, z orbit normal).
    Angles: ``psi`` = 0 when the gripper's body axes are aligned with O's (the capture
    attitude for a target at yaw 0; the run starts at psi = 90 deg, docs/model/parameters.md);
    ``R(psi)`` maps body to orbital axes.

    Attributes:
      t: simulation time, s.
      xi: TSR coordinates (l m, alpha rad, psi rad).
      xid: their rates (m/s, rad/s, rad/s).
      r_handle_O: handle axis position in the orbital plane (x, y), m.
      v_handle_O: its velocity, m/s.
      a_handle_O: its acceleration, m/s^2 (from the target's state, exact).
      psi_t: target yaw about z, rad; psid_t, psidd_t its rate and acceleration.
      contact_wrench_O: (7, 3) per contact place, (F_x, F_y, M_z) that the GRIPPER exerts on
        the TARGET, orbital axes, N and N m (moment about the capture-area centre).
      contact_names: the 7 contact-place names (a0a1, a1a2, b0b1, b1b2, c0c1, c1c2, front_plane).
    """

    t: float
    xi: np.ndarray
    xid: np.ndarray
    r_handle_O: np.ndarray
    v_handle_O: np.ndarray
    a_handle_O: np.ndarray
    psi_t: float
    psid_t: float
    psidd_t: float
    contact_wrench_O: np.ndarray
    contact_names: tuple[str, ...] = field(default=())
