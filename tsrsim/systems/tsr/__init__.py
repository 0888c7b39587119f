"""The tethered space robot capturing a spinning target by its handle (docs/model/tsr.md).

The plug-in: the scenario block ``tsr:`` (:mod:`.config`), the MuJoCo model (:mod:`.model`),
the system (:mod:`.system`), the contact models (:mod:`.contact`), the derived reduced model
in xi = (l, alpha, psi) (:mod:`.reduced_model`), its capture laws (``controllers/tsr``),
metrics, figures and the chapter's tables.

Its laws see a :class:`.measurement.TSRMeasurement` and return (T N reel tension >= 0,
F_x_O N, F_y_O N thrust at the gripper in orbital axes, tau_z N m yaw torque);
``ControllerContext.extra`` holds the nominal model and the tension floor.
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
    env="tsrsim.systems.tsr.env:CaptureTask",
    # the actuator limits that bound the action space (docs/decisions/0405-gym-default-actuator-limits.md)
    gym=(("tsrsim/Capture-v0", "vbar_capture", (("tsr.actuators.tension_max_N", 50.0),
                                                 ("tsr.actuators.thrust_max_N", 20.0),
                                                 ("tsr.actuators.torque_max_N_m", 5.0))),),
)
