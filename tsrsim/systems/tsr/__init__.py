"""The tethered space robot capturing a spinning target by its handle (docs/model/tsr.md).

The plug-in: the scenario block ``tsr:`` (:mod:`.config`), the MuJoCo model (:mod:`.model`),
the system (:mod:`.system`), the contact models (:mod:`.contact`), the derived reduced model
in xi = (l, alpha, psi) (:mod:`.reduced_model`), its capture laws (``controllers/tsr``),
metrics, figures and the chapter's tables.
"""
from tsrsim.systems import SystemPlugin
from tsrsim.systems.tsr.config import TSRConfig

PLUGIN = SystemPlugin(
    name="tsr",
    summary="tethered space robot capturing a spinning target by its handle (the chapter)",
    config=TSRConfig,
    system="tsrsim.systems.tsr.system:TSRSystem",
    controllers=("controllers.tsr.tc", "controllers.tsr.artc"),
    metrics="tsrsim.systems.tsr.metrics:TSRMetrics",
    figures=("tsrsim.systems.tsr.figures",),
    results="tsrsim.systems.tsr.results:RESULT_SETS",
    compare=(("contact", "tsr.contact.model", "comma-separated contact models (analytic,mujoco)"),),
    render="tsrsim.systems.tsr.render:render_spec",
)
