"""The box as a simulated system (tsrsim.core.system.System): q = qpos of its free joint."""
from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from controllers.base import JointMeasurement
from tsrsim.core.system import SystemBase

MODEL = Path(__file__).with_name("box.xml")
Q = ("x", "y", "z", "qw", "qx", "qy", "qz")
QD = ("vx", "vy", "vz", "wx", "wy", "wz")


class BoxSystem(SystemBase):
    name = "box"
    state_topic = "/box/state"
    coord_names = ("x",)
    actuator_names = ("thrust_x",)
    actuator_units = ("N",)
    state_names = tuple(f"q.{n}" for n in Q) + tuple(f"qd.{n}" for n in QD)
    log_needs_forward = False

    def __init__(self, scenario, model: mujoco.MjModel | None = None):
        self.scenario, cfg = scenario, scenario.box
        self.limit = cfg.thrust_limit_N
        if model is None:
            spec = mujoco.MjSpec.from_file(str(MODEL))
            spec.geom("box").mass = cfg.mass_kg
            spec.actuator("thrust_x").ctrlrange = [-cfg.thrust_limit_N, cfg.thrust_limit_N]
            spec.option.timestep = scenario.physics.timestep_s
            spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{scenario.physics.integrator.upper()}")
            model = spec.compile()
            self.model_xml = spec.to_xml()
        self.model, self.data = model, mujoco.MjData(model)

    def reset(self) -> None:
        cfg = self.scenario.box
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[0], self.data.qvel[0] = cfg.x0_m, cfg.v0_m_s
        mujoco.mj_forward(self.model, self.data)

    def measure(self, t: float) -> JointMeasurement:
        d = self.data
        return JointMeasurement(t, d.qpos[:1].copy(), d.qvel[:1].copy(), None, self.coord_names)

    def apply(self, command) -> np.ndarray:
        u = np.clip(np.asarray(command, dtype=float), -self.limit, self.limit)
        self.data.ctrl[:] = u
        return u

    def state_vector(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel])

    def log_channels(self, log) -> None:
        from tsrsim.io import schemas

        self._state = log.channel("/box/state", "box.State", schemas.named_state_schema(Q + QD),
                                  fields={"t": 0.0, "q": dict.fromkeys(Q, 0.0), "qd": dict.fromkeys(QD, 0.0)})
        self._cmd = log.channel("/box/command", "box.Command", schemas.named_command_schema(self.actuator_names),
                                fields={"t": 0.0, "u": {"thrust_x": 0.0}})

    def log_step(self, log, t_ns: int, command: np.ndarray) -> None:
        t, d = t_ns * 1e-9, self.data
        log.write(self._state, t_ns, {"t": t, "q": dict(zip(Q, d.qpos.tolist())), "qd": dict(zip(QD, d.qvel.tolist()))})
        log.write(self._cmd, t_ns, {"t": t, "u": {"thrust_x": float(command[0])}})
