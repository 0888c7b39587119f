"""DualArmSystem.step after log_step (which ran the step's forward pass) is mj_step, bit for
bit, also where MuJoCo's checks reset a bad state and count it in the warning counters
that step reads. (The reset state of this model is at rest and unforced, so its repeated
forward pass cannot be told apart here.)"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tsrsim.scenario import load_scenario
from tsrsim.systems.dual_arm.system import DualArmSystem


class _Log:
    """The writer calls log_channels / log_step make: rows kept."""

    def __init__(self):
        self.rows = []

    def channel(self, *args, **kwargs):
        return len(args[0])

    def group(self, ids):
        return 0

    def write_group(self, group, t_ns, row):
        self.rows.append(row.copy())


@pytest.fixture()
def system():
    sys_ = DualArmSystem(load_scenario("detumble", {"duration_s": 1.0}))
    sys_.reset()
    sys_.needs_forward(None)  # (no exact accelerations: log_step runs the forward pass)
    return sys_


@pytest.mark.parametrize("bad", ["none", "qpos", "qvel"])
def test_step_after_log_step_is_mj_step(system, bad):
    m, d = system.model, system.data
    log = _Log()
    system.log_channels(log)
    system.apply(np.linspace(-1.0, 1.0, 7))
    if bad != "none":
        getattr(d, bad)[3] = math.nan  # MuJoCo's check resets the data
    ref = mujoco.MjData(m)
    ref.qpos[:], ref.qvel[:], ref.ctrl[:], ref.time = d.qpos, d.qvel, d.ctrl, d.time
    system.log_step(log, 0, d.ctrl.copy())
    system.step(2)
    mujoco.mj_step(m, ref, 2)
    for name in ("qpos", "qvel", "qacc", "time"):
        assert np.array_equal(getattr(d, name), getattr(ref, name)), name
    assert d.warning[3].number + d.warning[4].number == (0 if bad == "none" else 1)
