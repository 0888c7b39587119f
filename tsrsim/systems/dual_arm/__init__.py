"""The planar dual-arm free-floating robot holding a large tumbling target (docs/model/dual-arm.md).

The plug-in: the scenario block ``dual_arm:`` (:mod:`.config`), the system (:mod:`.system`),
its detumble laws (``controllers/dual_arm``), metrics, figures and the paper's tables.

Its laws see a :class:`controllers.base.JointMeasurement` of q = (base_theta, a1..a3, b1..b3)
and return (base_torque, tau_a1..a3, tau_b1..b3), N m: the base torque about z (external)
and the 6 joint torques. ``ControllerContext.extra``: ``effective_inertia_nominal`` (7, 7)
kg m^2 and ``torque_limit`` (7,) N m, inf where unlimited.
"""
from tsrsim.systems import SystemPlugin
from tsrsim.systems.dual_arm.config import DualArmConfig

PLUGIN = SystemPlugin(
    name="dual_arm",
    summary="planar dual-arm free-floating robot detumbling a grasped target (the paper)",
    config=DualArmConfig,
    system="tsrsim.systems.dual_arm.system:DualArmSystem",
    controllers=("controllers.dual_arm.tde", "controllers.dual_arm.tde_asmc"),
    metrics="tsrsim.systems.dual_arm.metrics:DualArmMetrics",
    figures=("tsrsim.systems.dual_arm.figures",),
    results="tsrsim.systems.dual_arm.results:RESULT_SETS",
    render="tsrsim.systems.dual_arm.render:render_spec",
    env="tsrsim.systems.dual_arm.env:DetumbleTask",
    # the actuator limits that bound the action space (docs/decisions/0405-gym-default-actuator-limits.md)
    gym=(("tsrsim/Detumble-v0", "detumble", (("dual_arm.torque_limits.base_N_m", 50.0),
                                              ("dual_arm.torque_limits.joint_N_m", 50.0))),),
)
