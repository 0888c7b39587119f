"""Model layer: every bundled model compiles, every element is named, no warnings under noise."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from tsrsim.paths import models_dir

SCENES = sorted(models_dir().glob("*/scene.xml"))
_NAMED = [
    (mujoco.mjtObj.mjOBJ_BODY, "nbody", 1),  # body 0 is the world
    (mujoco.mjtObj.mjOBJ_JOINT, "njnt", 0),
    (mujoco.mjtObj.mjOBJ_GEOM, "ngeom", 0),
    (mujoco.mjtObj.mjOBJ_ACTUATOR, "nu", 0),
    (mujoco.mjtObj.mjOBJ_SITE, "nsite", 0),
]


def test_there_are_models():
    assert {p.parent.name for p in SCENES} >= {"dual_arm"}


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.parent.name)
def test_compiles_and_every_element_is_named(scene):
    model = mujoco.MjModel.from_xml_path(str(scene))
    for obj, count, start in _NAMED:
        for i in range(start, getattr(model, count)):
            assert mujoco.mj_id2name(model, obj, i), f"{scene.parent.name}: unnamed {obj.name} #{i}"


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.parent.name)
def test_steps_under_noise_without_warnings(scene):
    model = mujoco.MjModel.from_xml_path(str(scene))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for _ in range(200):
        data.ctrl[:] = rng.normal(scale=0.1, size=model.nu)
        mujoco.mj_step(model, data)
    assert all(w.number == 0 for w in data.warning), [w.number for w in data.warning]
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()
