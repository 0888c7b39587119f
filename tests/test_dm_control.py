"""dm_control interoperability: the bundled models load as dm_control Physics, and its named
indexing (how dm_control users reach elements) sees the state tsrsim sets."""
from __future__ import annotations

import math

import numpy as np
import pytest

dm_mujoco = pytest.importorskip("dm_control.mujoco")

from tsrsim.paths import models_dir  # noqa: E402
from tsrsim.scenario import load_scenario  # noqa: E402
from tsrsim.systems.dual_arm.system import ALL_JOINTS, DualArmSystem  # noqa: E402


def test_dual_arm_named_state_matches_tsrsim():
    sc = load_scenario("detumble")
    system = DualArmSystem(sc)
    system.reset()
    physics = dm_mujoco.Physics.from_xml_string(system.model_xml)
    physics.data.qpos[:] = system.data.qpos
    physics.data.qvel[:] = system.data.qvel
    physics.forward()
    ini = sc.dual_arm.initial
    assert physics.named.data.qpos["a1"] == pytest.approx(math.radians(ini.arm_a_deg[0]))
    assert physics.named.data.qvel["b3"] == pytest.approx(ini.arm_b_rate_rad_s[2])
    assert physics.named.data.qpos["base_theta"] == pytest.approx(ini.base_theta_rad)
    # the compiled model tsrsim logs is the one dm_control sees: same target mass
    assert physics.named.model.body_mass["target"] == pytest.approx(sc.dual_arm.target.mass_kg)
    np.testing.assert_allclose(physics.named.data.xipos["target"], system.data.xipos[system.target_id])
    assert tuple(physics.named.data.qpos.axes.row.names) == ALL_JOINTS


@pytest.mark.parametrize("scene", sorted(models_dir().glob("*/scene.xml")), ids=lambda p: p.parent.name)
def test_every_scene_loads_in_dm_control(scene):
    physics = dm_mujoco.Physics.from_xml_path(str(scene))
    physics.step()
    assert np.isfinite(physics.data.qpos).all()
