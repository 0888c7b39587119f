"""Scenario files: a typed, validated description of one run.

A scenario is YAML. Its schema is the frozen dataclass :class:`Scenario` below; every
key is documented in its field's ``doc`` (``tsrsim validate --keys`` prints them all).
A file may start from another with ``extends: other.yaml`` (path relative to the file);
the mappings are merged key by key, the extending file winning.

Units are SI and radians unless the key says otherwise (``_deg``, ``_deg_s``).
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import yaml

from tsrsim.config import from_data, spec, to_data
from tsrsim.errors import ScenarioError
from tsrsim.paths import resolve_scenario

W_ORBIT = 0.001033  # rad/s, SPEC 0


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


@dataclass(frozen=True)
class DualArmTarget:
    mass_kg: float = spec(200.0, doc="grasped target mass, kg", gt=0.0)
    inertia_kg_m2: float = spec(220.0, doc="target yaw inertia about its centroid, kg m^2", gt=0.0)
    b_t_m: float = spec(0.3, doc="distance from arm a's tip to the target centroid along link 3, m", gt=0.0)


@dataclass(frozen=True)
class DualArmInitial:
    base_theta_rad: float = spec(0.1752, doc="base attitude, rad (Table 3)")
    base_rate_rad_s: float = spec(0.000566, doc="base angular rate, rad/s (Table 3)")
    arm_a_deg: tuple[float, ...] = spec((144.0, -102.0, -34.0), doc="arm a joint angles, deg", len=3)
    arm_a_rate_rad_s: tuple[float, ...] = spec((-0.19894, 0.40194, -0.3788), doc="arm a joint rates, rad/s", len=3)
    arm_b_deg: tuple[float, ...] = spec((-137.0, 92.0, 43.0), doc="arm b joint angles, deg", len=3)
    arm_b_rate_rad_s: tuple[float, ...] = spec((0.00934, -0.0108, 0.0107), doc="arm b joint rates, rad/s", len=3)
    zero_linear_momentum: bool = spec(True, doc="choose the base linear velocity so the system's linear momentum is zero")


@dataclass(frozen=True)
class TorqueLimits:
    base_N_m: float | None = spec(None, doc="limit on |base torque|, N m (null: unlimited)", gt=0.0)
    joint_N_m: float | None = spec(None, doc="limit on |joint torque| for every joint, N m (null: unlimited)", gt=0.0)


@dataclass(frozen=True)
class DualArmConfig:
    target: DualArmTarget = spec(default_factory=DualArmTarget, doc="grasped target")
    initial: DualArmInitial = spec(default_factory=DualArmInitial, doc="state just after the grasp (Table 3)")
    torque_limits: TorqueLimits = spec(default_factory=TorqueLimits, doc="actuator saturation (beyond the seed)")


@dataclass(frozen=True)
class TetherConfig:
    n_segments: int = spec(20, doc="capsule segments in the chain (1: the seed's rigid rod)", ge=1, le=200)
    joint: Literal["hinge", "ball"] = spec("hinge", doc="hinge: planar chain; ball: 3-D chain")
    rho_kg_m: float = spec(0.01, doc="tether line density, kg/m (not given by the seed)", ge=0.0)
    radius_m: float = spec(0.003, doc="capsule radius, m (visual; no tether contact)", gt=0.0)


@dataclass(frozen=True)
class GripperBody:
    mass_kg: float = spec(20.0, doc="gripper mass, kg", gt=0.0)
    I_z_kg_m2: float = spec(0.30, doc="gripper yaw inertia about its centroid, kg m^2", gt=0.0)
    d_b_m: tuple[float, ...] = spec((0.0, 0.25), doc="attachment A to centroid, body axes, m", len=2)


def _nominal_gripper() -> GripperBody:
    return GripperBody(25.0, 0.36, (0.0, 0.30))


@dataclass(frozen=True)
class TSRTarget:
    mass_kg: float = spec(500.0, doc="target mass, kg", gt=0.0)
    inertia_kg_m2: tuple[float, ...] = spec((40.0, 40.0, 40.0), doc="principal inertias, kg m^2", len=3, gt=0.0)
    position_m: tuple[float, ...] = spec((0.0, 200.0, 0.0), doc="initial centroid, orbital frame, m", len=3)
    velocity_m_s: tuple[float, ...] = spec((0.0, 0.01, 0.0), doc="initial velocity, m/s", len=3)
    yaw_deg: float = spec(0.0, doc="initial yaw about z, deg")
    spin_deg_s: float = spec(1.15, doc="initial spin about z, deg/s")
    orbital_forcing: bool = spec(False, doc="apply orbital forces to the target (the seed does not)")


@dataclass(frozen=True)
class TSRInitial:
    l_m: float = spec(198.25, doc="deployed tether length |OA|, m", gt=0.0)
    alpha_deg: float = spec(90.0, doc="tether angle from +x, deg")
    l_dot_m_s: float = spec(0.0, doc="reel rate, m/s")
    alpha_dot_deg_s: float = spec(0.0, doc="tether angular rate, deg/s")
    psi_deg: float = spec(90.0, doc="gripper yaw, deg; 0 = body axes along the orbital axes (SPEC 1.2: 90)")
    psi_dot_deg_s: float = spec(5.0, doc="gripper yaw rate, deg/s")


@dataclass(frozen=True)
class FingerSchedule:
    gamma1_start_deg: float = spec(120.0, doc="gamma1 = gamma3 at t = 0, deg")
    gamma1_rate_deg_s: float = spec(-2.0, doc="closing rate of gamma1 = gamma3, deg/s")
    gamma1_closed_deg: float | None = spec(None, doc="closed limit of gamma1, deg (null: the model's caging angle)")
    gamma2_deg: float = spec(120.0, doc="gamma2 = gamma4, deg")
    start_s: float = spec(0.0, doc="time the closing starts, s", ge=0.0)


@dataclass(frozen=True)
class ContactConfig:
    model: Literal["analytic", "mujoco"] = spec("analytic", doc="analytic penalty (seed eq. 9.23-9.26) or MuJoCo's contact")
    k_N_m: float = spec(500.0, doc="contact stiffness k_g, N/m", gt=0.0)
    c_N_s_m: float = spec(0.0, doc="contact damping k_c, N s/m", ge=0.0)
    friction: float = spec(0.0, doc="friction coefficient (mujoco model only; analytic is frictionless)", ge=0.0)


@dataclass(frozen=True)
class TSRActuators:
    tension_min_N: float = spec(1.0, doc="smallest reel tension the allocator commands, N", ge=0.0)
    tension_max_N: float | None = spec(None, doc="reel tension limit, N (null: unlimited)", gt=0.0)
    thrust_max_N: float | None = spec(None, doc="thrust magnitude limit, N (null: unlimited)", gt=0.0)
    torque_max_N_m: float | None = spec(None, doc="yaw torque limit, N m (null: unlimited)", gt=0.0)


@dataclass(frozen=True)
class TSRConfig:
    tether: TetherConfig = spec(default_factory=TetherConfig, doc="tether chain")
    gripper: GripperBody = spec(default_factory=GripperBody, doc="gripper, actual plant (Table 9.1)")
    nominal: GripperBody = spec(default_factory=_nominal_gripper, doc="gripper, the controller's model (Table 9.1)")
    target: TSRTarget = spec(default_factory=TSRTarget, doc="spinning target with its handle")
    initial: TSRInitial = spec(default_factory=TSRInitial, doc="initial TSR state (SPEC 1.2)")
    fingers: FingerSchedule = spec(default_factory=FingerSchedule, doc="finger closing schedule (SPEC 1.4)")
    contact: ContactConfig = spec(default_factory=ContactConfig, doc="contact model (SPEC 3)")
    actuators: TSRActuators = spec(default_factory=TSRActuators, doc="reel, thrust and torque limits")


@dataclass(frozen=True)
class LogConfig:
    enabled: bool = spec(True, doc="write an MCAP log")
    path: str | None = spec(None, doc="log file; default runs/<scenario>_<controller>.mcap")
    frame_rate_hz: float = spec(25.0, doc="rate of foxglove.FrameTransforms messages, Hz", gt=0.0)
    chunk_size_bytes: int = spec(262144, doc="MCAP chunk size, bytes", ge=1024)


@dataclass(frozen=True)
class Scenario:
    name: str = spec(doc="scenario name")
    system: Literal["dual_arm", "tsr"] = spec(doc="which system to simulate")
    description: str = spec("", doc="one-line description")
    seed: int = spec(0, doc="seed of the single random generator of the run", ge=0)
    duration_s: float = spec(60.0, doc="simulated duration, s", gt=0.0)
    physics: PhysicsConfig = spec(default_factory=PhysicsConfig, doc="physics step")
    control: ControlConfig = spec(default_factory=ControlConfig, doc="control period")
    controller: ControllerConfig = spec(default_factory=ControllerConfig, doc="control law")
    orbit: OrbitConfig = spec(default_factory=OrbitConfig, doc="orbital environment (SPEC 0)")
    dual_arm: DualArmConfig = spec(default_factory=DualArmConfig, doc="dual-arm robot (system dual_arm)")
    tsr: TSRConfig = spec(default_factory=TSRConfig, doc="tethered space robot (system tsr)")
    log: LogConfig = spec(default_factory=LogConfig, doc="MCAP logging")

    def __post_init__(self):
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

    def to_data(self) -> dict:
        return to_data(self)

    def to_yaml(self) -> str:
        dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)  # libyaml when present: the same text, 4x faster
        return yaml.dump(self.to_data(), Dumper=dumper, sort_keys=False)


def _deep_merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _read_yaml(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    src = str(path)
    if not path.exists():
        raise ScenarioError(src, "", "file not found (give a path or a bundled scenario name, see 'tsrsim list')")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError(src, "", f"malformed YAML{at}: {problem}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(src, "", f"cannot read file: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(src, "(top level)", f"expected a mapping of keys, got {type(data).__name__}")
    parent = data.pop("extends", None)
    if parent is not None:
        if not isinstance(parent, str):
            raise ScenarioError(src, "extends", f"expected a file name, got {parent!r}")
        ppath = (path.parent / parent).resolve()
        if ppath in chain or ppath == path.resolve():
            raise ScenarioError(src, "extends", f"circular 'extends' through {parent}")
        data = _deep_merge(_read_yaml(ppath, chain + (path.resolve(),)), data)
    return data


def parse_override(text: str) -> tuple[list[str], Any]:
    """'a.b.c=value' -> (['a','b','c'], YAML-parsed value)."""
    if "=" not in text:
        raise ScenarioError("--set", text, "expected key.path=value")
    key, raw = text.split("=", 1)
    parts = key.strip().split(".")
    if not all(parts):
        raise ScenarioError("--set", key, "expected a dotted key path like orbit.enabled")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        raise ScenarioError("--set", key, f"value {raw!r} is not valid YAML") from None
    return parts, value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    out = copy.deepcopy(data)
    for text in overrides:
        parts, value = parse_override(text)
        node = out
        for p in parts[:-1]:
            nxt = node.get(p)
            if nxt is None:
                nxt = node[p] = {}
            if not isinstance(nxt, dict):
                raise ScenarioError("--set", ".".join(parts), f"'{p}' is not a mapping")
            node = nxt
        node[parts[-1]] = value
    return out


def scenario_from_data(data: dict, source: str = "") -> Scenario:
    return from_data(Scenario, data, source)


def load_scenario(name_or_path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Load, merge (``extends``), override (``key.path=value``) and validate a scenario."""
    path = resolve_scenario(name_or_path)
    data = _read_yaml(Path(path))
    src = str(path)
    if overrides:
        data = apply_overrides(data, overrides)
        src = f"{path} (with --set {', '.join(overrides)})"
    return scenario_from_data(data, src)


def with_changes(sc: Scenario, **changes) -> Scenario:
    """A copy of ``sc`` with top-level fields replaced (validated again)."""
    return scenario_from_data(to_data(replace(sc, **changes)), sc.name)
