"""The scenario schema: the keys every scenario has, and the block of its system.

A scenario is the frozen dataclass :class:`Scenario`; every key is documented in its field's
``doc`` (``tsrsim validate --keys`` prints them all). The block named after the scenario's
``system`` (``dual_arm:``, ``tsr:``, or a plug-in's) is that system's own dataclass, found
through the system registry (:mod:`tsrsim.systems`) and held as :attr:`Scenario.config`; it is
also reachable by the system's name (``scenario.tsr.contact``).

Units are SI and radians unless the key says otherwise (``_deg``, ``_deg_s``).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Literal

import yaml

from tsrsim.scenario.typed import excerpt, spec, to_data

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,99}")

W_ORBIT = 0.001033  # rad/s, docs/model/frames-and-orbit.md


@dataclass(frozen=True)
class PhysicsConfig:
    timestep_s: float = spec(0.005, doc="MuJoCo physics step, s", gt=0.0, le=1.0)
    integrator: Literal["RK4", "Euler", "implicitfast", "implicit"] = spec(
        "RK4", doc="MuJoCo integrator (RK4 keeps the orbital callback 4th order)"
    )


@dataclass(frozen=True)
class ControlConfig:
    period_s: float = spec(0.005, doc="control period, s; an integer multiple of physics.timestep_s", gt=0.0)


@dataclass(frozen=True)
class ControllerConfig:
    name: str = spec("none", doc="registered controller name (tsrsim list)")
    params: dict[str, Any] = spec(default_factory=dict, doc="the controller's own parameters")


@dataclass(frozen=True)
class OrbitConfig:
    enabled: bool = spec(False, doc="apply orbital (rotating-frame) forces to the bodies")
    model: Literal["hill", "exact"] = spec(
        "hill", doc="hill: linearised Clohessy-Wiltshire; exact: two-body gravity about a circular reference orbit"
    )
    rate_rad_s: float = spec(W_ORBIT, doc="orbital rate w of the reference orbit, rad/s", gt=0.0)
    gravity_gradient_torque: bool = spec(True, doc="apply the gravity-gradient torque 3 w^2 c x (I c)")
    disabled_bodies: tuple[str, ...] = spec(default_factory=tuple, doc="bodies whose orbital forcing is off")


#: a scalar (every component) or one value per component of the field or command
Components = float | tuple[float, ...]


@dataclass(frozen=True)
class SensorModelConfig:
    """The errors of one measured quantity (docs/model/sensors-and-actuators.md); all off by default."""

    noise_std: Components = spec(0.0, doc="white-noise standard deviation, the field's units (0: none)", ge=0.0)
    bias_sigma: Components = spec(0.0, doc="Gauss-Markov bias: stationary standard deviation, the field's units "
                                           "(0: none)", ge=0.0)
    bias_tau_s: Components | None = spec(None, doc="Gauss-Markov bias correlation time, s (null: a constant "
                                                   "bias drawn once per run)", gt=0.0)
    quantum: Components = spec(0.0, doc="quantisation step, the field's units (0: none)", ge=0.0)
    delay_steps: int = spec(0, doc="delay, control periods (the controller sees the measurement taken this "
                                   "many periods before)", ge=0, le=100000)


@dataclass(frozen=True)
class ActuatorModelConfig:
    """The errors of the actuators, before the system's own limits (docs/model/sensors-and-actuators.md)."""

    noise_std: Components = spec(0.0, doc="white noise on each command, held over a control period, the "
                                          "actuator's units (N, N m; 0: none)", ge=0.0)
    scale_error: Components = spec(0.0, doc="scale-factor error s: (1 + s) times the command (0: none)", gt=-1.0)
    lag_s: Components = spec(0.0, doc="first-order lag time constant, s (0: none)", ge=0.0)
    dead_zone: Components = spec(0.0, doc="dead zone half-width, the actuator's units: |u| <= d gives 0, "
                                          "beyond it u - d sign(u) (0: none)", ge=0.0)


@dataclass(frozen=True)
class LogConfig:
    enabled: bool = spec(True, doc="write an MCAP log")
    path: str | None = spec(None, doc="log file, relative to runs/ (may not leave it); "
                                      "default <scenario>_<controller>.mcap there")
    frame_rate_hz: float = spec(25.0, doc="rate of foxglove.FrameTransforms messages, Hz (0.001 to 10^6)", ge=1e-3,
                                le=1e6, ge_why="at least one frame every 1000 s")
    chunk_size_bytes: int = spec(262144, doc="MCAP chunk size, bytes (1 KiB to 64 MiB)", ge=1024, le=64 * 2**20,
                                 le_why="the largest chunk a reader decompresses (tsrsim.io.log)")


@dataclass(frozen=True)
class Scenario:
    name: str = spec(doc="scenario name")
    system: str = spec(doc="which system to simulate (a registered system: tsrsim list)")
    description: str = spec("", doc="one-line description")
    seed: int = spec(0, doc="seed of the single random generator of the run", ge=0)
    duration_s: float = spec(60.0, doc="simulated duration, s (at most 10^7)", gt=0.0, le=1e7,
                             le_why="116 days; the step count and the log's nanosecond times stay exact")
    physics: PhysicsConfig = spec(default_factory=PhysicsConfig, doc="physics step")
    control: ControlConfig = spec(default_factory=ControlConfig, doc="control period")
    controller: ControllerConfig = spec(default_factory=ControllerConfig, doc="control law")
    orbit: OrbitConfig = spec(default_factory=OrbitConfig, doc="orbital environment (docs/model/frames-and-orbit.md)")
    sensors: dict[str, SensorModelConfig] = spec(
        default_factory=dict, doc="measurement errors by measurement field (sensors.<field>.<key>; "
                                  "docs/model/sensors-and-actuators.md); none by default")
    actuators: ActuatorModelConfig = spec(default_factory=ActuatorModelConfig,
                                          doc="actuator errors before the limits; none by default")
    log: LogConfig = spec(default_factory=LogConfig, doc="MCAP logging")
    #: the system's block (the key named after ``system``), its registered dataclass
    config: Any = spec(None, doc="the system's block", block=True)

    def __post_init__(self):
        if not _NAME.fullmatch(self.name):
            raise ValueError(f"key 'name': expected 1 to 100 letters, digits and . _ + - starting with a letter "
                             f"or digit (it names the log file), got {excerpt(self.name)}")
        ratio = self.control.period_s / self.physics.timestep_s
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ValueError(
                f"key 'control.period_s': expected an integer multiple of physics.timestep_s "
                f"({self.physics.timestep_s:g} s), got {self.control.period_s:g} s"
            )

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return int(round(self.control.period_s / self.physics.timestep_s))

    @property
    def n_control_steps(self) -> int:
        return int(math.floor(self.duration_s / self.control.period_s + 1e-9))

    def __getattr__(self, name: str):
        """``scenario.<system>``: the system's block (only the scenario's own system has one)."""
        d = self.__dict__
        if "system" in d and name == d["system"]:
            return d["config"]
        raise AttributeError(f"scenario {d.get('name', '?')!r} (system {d.get('system', '?')!r}) has no {name!r}")

    def to_data(self) -> dict:
        """Plain data: the common keys, the system's block under the system's name before ``log``.
        The error models' blocks are left out while they are off (a scenario without them
        reads and logs as before: docs/decisions/0362-error-models-off-and-left-out.md)."""
        data = to_data(self)
        block = data.pop("config")
        if not data["sensors"]:
            del data["sensors"]
        if self.actuators == ActuatorModelConfig():
            del data["actuators"]
        out = {}
        for k, v in data.items():
            if k == "log" and block is not None:
                out[self.system] = block
            out[k] = v
        return out

    def to_yaml(self) -> str:
        dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)  # libyaml when present: the same text, 4x faster
        return yaml.dump(self.to_data(), Dumper=dumper, sort_keys=False)


