"""What the tethered space robot's capture laws see each control period.

The system defines its measurement (:meth:`tsrsim.systems.tsr.system.TSRSystem.measure`
builds it); the laws in ``controllers/tsr`` consume it. The dependency runs one way: system
-> measurement <- laws; nothing shared imports this module.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["TSRMeasurement"]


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

    The command its laws return: (T N reel tension >= 0, F_x_O N, F_y_O N thrust at the
    gripper in orbital axes, tau_z N m yaw torque).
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
