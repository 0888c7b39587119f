"""The scenario block ``dual_arm:`` of the planar dual-arm robot (docs/model/dual-arm.md)."""
from __future__ import annotations

from dataclasses import dataclass

from tsrsim.scenario.typed import spec


@dataclass(frozen=True)
class DualArmTarget:
    mass_kg: float = spec(200.0, doc="grasped target mass, kg (at most 10^7)", gt=0.0, le=1e7,
                          le_why="heavier targets make MuJoCo's mass matrix singular (docs/decisions/0303)")
    inertia_kg_m2: float = spec(220.0, doc="target yaw inertia about its centroid, kg m^2 (at most 10^9)", gt=0.0,
                                le=1e9, le_why="beyond it the mass matrix is singular in double precision")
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
    torque_limits: TorqueLimits = spec(default_factory=TorqueLimits, doc="actuator saturation (beyond the paper)")
