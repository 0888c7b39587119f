"""The planar dual-arm free-floating robot holding a large tumbling target (docs/model/dual-arm.md).

The plug-in: the scenario block ``dual_arm:`` (:mod:`.config`), the system (:mod:`.system`),
its detumble laws (``controllers/dual_arm``), metrics, figures and the paper's tables.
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
)
