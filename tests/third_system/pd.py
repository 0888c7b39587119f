"""``box_pd``: thrust = kp (x_ref - x) - kd x' (saturated by the system), for the box only."""
import numpy as np

from controllers import register


class BoxPD:
    name = "box_pd"

    def __init__(self, kp: float, kd: float, x_ref: float):
        self.kp, self.kd, self.x_ref, self.e = kp, kd, x_ref, 0.0

    def reset(self) -> None:
        self.e = 0.0

    def step(self, t, m) -> np.ndarray:
        self.e = self.x_ref - float(m.q[0])
        return np.array([self.kp * self.e - self.kd * float(m.qd[0])])

    def state(self) -> dict:
        return {"e": self.e}


@register("box_pd", systems=("box",), summary="PD on the box's x (test system)")
def _make(context) -> BoxPD:
    p = {"kp": 1.0, "kd": 1.0, "x_ref": 1.0, **context.params}
    return BoxPD(float(p["kp"]), float(p["kd"]), float(p["x_ref"]))
