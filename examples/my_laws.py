"""A user's own detumble law, written outside tsrsim (README "Your own controller").

    tsrsim run detumble --controller examples/my_laws.py:PDDetumble
    tsrsim run detumble --controller examples/my_laws.py:PDDetumble --set controller.params.wn=0.3

PD on every controlled coordinate of the dual-arm robot, about the configuration at t = 0,
scaled by the nominal effective inertia M (7 x 7, kg m^2, from the context):
tau = -M (wn^2 (q - q0) + 2 zeta wn qd), N m (q rad, qd rad/s; the base torque and the 6 joint
torques). Near q0 the closed loop is q'' = -wn^2 (q - q0) - 2 zeta wn q' (Coriolis aside).
With every rate damped to zero the compound system's angular momentum goes to zero: only the
base torque changes it, dL_z/dt = tau_base.
"""
import numpy as np


class PDDetumble:
    """PD detumble: tau = -M (wn^2 (q - q0) + 2 zeta wn qd) on the base and the six joints"""

    systems = ("dual_arm",)

    def __init__(self, context):
        p = dict(context.params)
        self.wn = float(p.pop("wn", 0.5))      # rad/s
        self.zeta = float(p.pop("zeta", 1.0))
        if p:
            raise ValueError(f"PDDetumble takes wn and zeta, got {sorted(p)}")
        self.M = np.asarray(context.extra["effective_inertia_nominal"])
        self.q0 = np.array(context.initial.q, dtype=float)

    def reset(self):
        pass  # no internal state

    def step(self, t, m):
        return -self.M @ (self.wn**2 * (m.q - self.q0) + 2 * self.zeta * self.wn * m.qd)

    def state(self):
        return {}
