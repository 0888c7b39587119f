"""A divergence stops the run at the control step where it appears (docs/decisions/0105).

A non-finite or absurd command (beyond MuJoCo's own bound ``mujoco.mjMAXVAL`` = 1e10, SI
units) stops the run before it is applied; so does an absurd initial state; a MuJoCo warning
raised by the physics of a control step stops the run after that step. The reported time is
the control step's (``result.t_end == result.error.t``), the log ends there, and the command
line prints the same time on stdout and stderr. The dual arm and the TSR, through the one loop.
"""
from __future__ import annotations

import math
import re

import mujoco
import numpy as np
import pytest

from tsrsim.cli import main
from tsrsim.errors import SimulationError
from tsrsim.io.log import read_log
from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation

BOUND = mujoco.mjMAXVAL  # 1e10: what MuJoCo itself calls a huge value (ctrl, qpos, qvel, qacc)
HUGE_K = "controller.params.K_lambda=[" + ",".join(["1e300"] * 7) + "]"
HUGE_ANGLE = "dual_arm.initial.arm_a_deg=[1e300,-102,-34]"
# 1e9 rad/s: below the state bound, but the centripetal accelerations it gives are not
# (the first physics step's qacc is ~1e18): a MuJoCo warning, not a bad command.
HUGE_RATE = "dual_arm.initial.arm_a_rate_rad_s=[1e9,0,0]"
NONE = ["controller.name=none", "controller.params={}"]


def _run(tmp_path, name, overrides, tag=""):
    sc = load_scenario(name, ["duration_s=1.0", *overrides])
    sim = Simulation(sc)
    out = tmp_path / f"{name}{tag}.mcap"
    res = sim.run(out)
    return sim, res, out


def _log_end(path, topic):
    log = read_log(path)
    assert not log.truncated
    msgs = log.messages[topic]
    assert msgs, f"{topic}: no message"
    return msgs[-1][0] * 1e-9, log


def _assert_stopped_at(res, path, topic, t_expected, period, quantity):
    assert res.status == "diverged", (res.status, res.error)
    err = res.error
    assert isinstance(err, SimulationError)
    assert err.t == res.t_end
    assert res.n_control_steps == round(res.t_end / period)
    assert abs(res.t_end - t_expected) <= period + 1e-12, (res.t_end, t_expected, str(err))
    assert quantity in str(err), str(err)
    t_last, _ = _log_end(path, topic)
    assert t_last == pytest.approx(res.t_end, abs=1e-9)  # the log ends at the step of divergence


def _first_absurd_command_time(overrides, period):
    """An independent look at where the command becomes absurd: the Python loop's own
    controller, fed the measurements of a plant run without control (the same state at
    t = 0; the first command that is not finite or beyond BOUND is at the first step whose
    state differs from the desired one, which is the plant's free response there)."""
    sc = load_scenario("detumble", ["duration_s=0.05", *overrides])
    sim = Simulation(sc)
    sim.system.reset()
    sim.controller.reset()
    m, d = sim.model, sim.data
    mujoco.mj_forward(m, d)
    for k in range(10):
        t = k * period
        u = np.asarray(sim.controller.step(t, sim.system.measure(t)), dtype=float)
        if not np.all(np.abs(u) <= BOUND):
            return t
        mujoco.mj_step(m, d, sc.substeps)
    raise AssertionError("the command never became absurd")


# ------------------------------------------------------------------------------ dual arm
def test_absurd_command_stops_the_dual_arm_at_its_step(tmp_path):
    sim, res, out = _run(tmp_path, "detumble", [HUGE_K])
    period = sim.scenario.control.period_s
    t0 = _first_absurd_command_time([HUGE_K], period)
    _assert_stopped_at(res, out, "/dual_arm/state", t0, period, "command u.")
    assert res.t_end == pytest.approx(t0, abs=1e-12)  # the step itself, not one later
    m = re.search(r"command u\.(\w+) = (\S+) N m", str(res.error))
    assert m and m.group(1) in sim.system.actuator_names
    assert not abs(float(m.group(2))) <= BOUND
    # Nothing absurd was applied: every logged command is finite and small.
    log = read_log(out)
    u = np.array([list(msg["u"].values()) for _, msg in log.messages["/dual_arm/command"]])
    assert np.all(np.abs(u) <= BOUND)


def test_absurd_command_stops_even_under_torque_limits(tmp_path):
    """The bound applies to what the controller asks for; the limits clip the finite ones."""
    lim = ["dual_arm.torque_limits.base_N_m=2", "dual_arm.torque_limits.joint_N_m=2"]
    sim, res, out = _run(tmp_path, "detumble", [HUGE_K, *lim])
    period = sim.scenario.control.period_s
    _assert_stopped_at(res, out, "/dual_arm/state", _first_absurd_command_time([HUGE_K], period), period,
                       "command u.")


@pytest.mark.parametrize("controller", ["tde_asmc", "none"])
def test_absurd_initial_angle_stops_the_dual_arm_at_t0(tmp_path, controller):
    ctrl = NONE if controller == "none" else []
    sim, res, out = _run(tmp_path, "detumble", [HUGE_ANGLE, *ctrl], tag=controller)
    period = sim.scenario.control.period_s
    _assert_stopped_at(res, out, "/dual_arm/state", 0.0, period, "state q.")
    assert res.t_end == 0.0
    assert f"{math.radians(1e300):.3g}" in str(res.error)


def test_mujoco_warning_stops_the_dual_arm_at_its_step(tmp_path):
    """A finite, moderate state and zero commands, but the first physics step's
    accelerations are beyond MuJoCo's bound: MuJoCo warns and resets the data in the first
    substep (its time ends at one control period again: nothing went backwards)."""
    sim, res, out = _run(tmp_path, "detumble", [HUGE_RATE, *NONE])
    period = sim.scenario.control.period_s
    _assert_stopped_at(res, out, "/dual_arm/state", 0.0, period, "MuJoCo warning mjWARN_BAD")
    assert res.t_end == 0.0


def test_mid_run_divergence_is_reported_at_the_step_it_happens(tmp_path):
    """The paper's gains diverge after ~0.1 s (MuJoCo resets the data: bad qacc); the time
    on the error, the result and the end of the log are the same control step."""
    sim, res, out = _run(tmp_path, "detumble", ["controller.params.gain_set=paper"])
    period = sim.scenario.control.period_s
    assert res.status == "diverged" and 0.05 < res.t_end < 0.5
    _assert_stopped_at(res, out, "/dual_arm/state", res.t_end, period, "")
    t_last, log = _log_end(out, "/dual_arm/command")
    assert t_last == pytest.approx(res.t_end, abs=1e-9)


# ---------------------------------------------------------------------------------- TSR
def test_absurd_command_stops_the_tsr_at_its_step(tmp_path):
    sim, res, out = _run(tmp_path, "vbar_capture", ["controller.params.K=[1e300,1e300,1e300]"])
    period = sim.scenario.control.period_s
    _assert_stopped_at(res, out, "/tsr/state", 0.0, period, "command u.")
    assert re.search(r"command u\.(T|F_x_O|F_y_O|tau_z) = ", str(res.error))


@pytest.mark.parametrize("key", ["tsr.initial.psi_deg=1e300", "tsr.initial.alpha_dot_deg_s=1e300"])
def test_absurd_initial_state_stops_the_tsr_at_t0(tmp_path, key):
    sim, res, out = _run(tmp_path, "vbar_capture", [key])
    period = sim.scenario.control.period_s
    _assert_stopped_at(res, out, "/tsr/state", 0.0, period, "state q")
    assert res.t_end == 0.0


# ---------------------------------------------------------------------------------- CLI
@pytest.mark.parametrize("overrides, onset", [([HUGE_K], "command"), ([HUGE_ANGLE], 0.0),
                                              (["controller.params.gain_set=paper"], None)],
                         ids=["command", "angle", "paper"])
def test_cli_stdout_and_stderr_agree_on_the_time(tmp_path, capsys, overrides, onset):
    out = tmp_path / "div.mcap"
    args = ["run", "detumble", "--duration", "1", "--out", str(out), "--quiet"]
    for o in overrides:
        args += ["--set", o]
    assert main(args) == 1
    cap = capsys.readouterr()
    t_out = float(re.search(r"diverged at t = (\S+) s", cap.out).group(1))
    t_err = float(re.search(r"at t = (\S+) s", cap.err).group(1))
    assert abs(t_out - t_err) < 5e-4  # stdout prints 3 decimals
    if onset == "command":
        onset = _first_absurd_command_time(overrides, load_scenario("detumble").control.period_s)
    if onset is not None:
        assert abs(t_err - onset) < 1e-9, cap.err
    t_last, _ = _log_end(out, "/dual_arm/state")
    assert abs(t_last - t_err) < 1e-9
    assert "Traceback" not in cap.err and cap.err.count("\n") == 1
