"""The scenario block ``tsr:`` of the tethered space robot (docs/model/tsr.md, docs/model/parameters.md)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from tsrsim.scenario.typed import excerpt, spec

# Physical ranges (docs/decisions/0303-physical-validation.md): what the model can build and
# integrate; outside them MuJoCo or the model rejects the value at run time.
_MASS_WHY = "1 kg to 10 t: the 6 finger links alone weigh 0.06 kg (models/tsr/README.md)"
_TARGET_MASS_WHY = "1 kg to 10^7 kg; heavier targets make MuJoCo's mass matrix singular"
_INERTIA_WHY = "beyond 10^9 kg m^2 the mass matrix is singular in double precision"
_GAMMA1_WHY = "the travel of servo_a0/b0 ends at 135 deg (models/tsr/README.md)"
_GAMMA2_WHY = "the travel of servo_a1/b1 ends at 150 deg (models/tsr/README.md)"


@dataclass(frozen=True)
class TetherConfig:
    n_segments: int = spec(20, doc="capsule segments in the chain (1: the chapter's rigid rod)", ge=1, le=120,
                           le_why="the largest chain tested; the cost of a step grows as N^3 and the steps a "
                                  "stable RK4 needs as N^3 (docs/decisions/0107-tether-segment-limit.md)")
    joint: Literal["hinge", "ball"] = spec("hinge", doc="hinge: planar chain; ball: 3-D chain")
    rho_kg_m: float = spec(0.01, doc="tether line density, kg/m (not given by the chapter)", ge=0.0)
    radius_m: float = spec(0.003, doc="capsule radius, m (visual; no tether contact)", gt=0.0)


@dataclass(frozen=True)
class GripperBody:
    mass_kg: float = spec(20.0, doc="gripper mass, kg (1 to 10^4)", ge=1.0, le=1e4, le_why=_MASS_WHY, ge_why=_MASS_WHY)
    I_z_kg_m2: float = spec(0.30, doc="gripper yaw inertia about its centroid, kg m^2 (0.05 to 10^6)", ge=0.05,
                            ge_why="the finger links alone contribute about 0.02 kg m^2", le=1e6)
    d_b_m: tuple[float, ...] = spec((0.0, 0.25), doc="attachment A to centroid, body axes, m", len=2)


def _nominal_gripper() -> GripperBody:
    return GripperBody(25.0, 0.36, (0.0, 0.30))


@dataclass(frozen=True)
class TSRTarget:
    mass_kg: float = spec(500.0, doc="target mass, kg (1 to 10^7)", ge=1.0, le=1e7, le_why=_TARGET_MASS_WHY,
                          ge_why=_TARGET_MASS_WHY)
    inertia_kg_m2: tuple[float, ...] = spec((40.0, 40.0, 40.0), doc="principal inertias, kg m^2 (each > 0, at most "
                                            "10^9, and each at most the sum of the other two)", len=3, gt=0.0,
                                            le=1e9, le_why=_INERTIA_WHY)
    position_m: tuple[float, ...] = spec((0.0, 200.0, 0.0), doc="initial centroid, orbital frame, m", len=3)
    velocity_m_s: tuple[float, ...] = spec((0.0, 0.01, 0.0), doc="initial velocity, m/s", len=3)
    yaw_deg: float = spec(0.0, doc="initial yaw about z, deg")
    spin_deg_s: float = spec(1.15, doc="initial spin about z, deg/s")
    orbital_forcing: bool = spec(False, doc="apply orbital forces to the target (the chapter does not)")

    def __post_init__(self):
        a, b, c = self.inertia_kg_m2
        for i, (x, y, z) in enumerate(((a, b, c), (b, c, a), (c, a, b))):
            if x > y + z:
                raise ValueError(
                    f"inertia_kg_m2: expected principal inertias of a rigid body (each at most "
                    f"the sum of the other two: the triangle inequality, which MuJoCo checks), got "
                    f"{excerpt(list(self.inertia_kg_m2))}: {x:g} > {y:g} + {z:g}")


@dataclass(frozen=True)
class TSRInitial:
    l_m: float = spec(198.25, doc="deployed tether length |OA|, m", gt=0.0)
    alpha_deg: float = spec(90.0, doc="tether angle from +x, deg")
    l_dot_m_s: float = spec(0.0, doc="reel rate, m/s")
    alpha_dot_deg_s: float = spec(0.0, doc="tether angular rate, deg/s")
    psi_deg: float = spec(90.0, doc="gripper yaw, deg; 0 = body axes along the orbital axes (docs/model/parameters.md: 90)")
    psi_dot_deg_s: float = spec(5.0, doc="gripper yaw rate, deg/s")


@dataclass(frozen=True)
class FingerSchedule:
    gamma1_start_deg: float = spec(120.0, doc="gamma1 = gamma3 at t = 0, deg (0 to 135)", ge=0.0, le=135.0,
                                   le_why=_GAMMA1_WHY)
    gamma1_rate_deg_s: float = spec(-2.0, doc="closing rate of gamma1 = gamma3, deg/s (|rate| at most 10^4)",
                                    ge=-1e4, le=1e4)
    gamma1_closed_deg: float | None = spec(None, doc="closed limit of gamma1, deg, 0 to below 135 (null: the model's "
                                                     "caging angle)", ge=0.0, lt=135.0, lt_why=_GAMMA1_WHY)
    gamma2_deg: float = spec(120.0, doc="gamma2 = gamma4, deg (0 to 150)", ge=0.0, le=150.0, le_why=_GAMMA2_WHY)
    start_s: float = spec(0.0, doc="time the closing starts, s", ge=0.0)


@dataclass(frozen=True)
class ContactConfig:
    model: Literal["analytic", "mujoco"] = spec("analytic", doc="analytic penalty (the chapter, eq. 9.23-9.26) or MuJoCo's contact")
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
    initial: TSRInitial = spec(default_factory=TSRInitial, doc="initial TSR state (docs/model/parameters.md)")
    fingers: FingerSchedule = spec(default_factory=FingerSchedule, doc="finger closing schedule (docs/model/tsr.md)")
    contact: ContactConfig = spec(default_factory=ContactConfig, doc="contact model (docs/model/contact.md)")
    actuators: TSRActuators = spec(default_factory=TSRActuators, doc="reel, thrust and torque limits")
