"""The paper's detumble claims, checked on our simulation (docs/model/dual-arm.md, issue 3).

Each scenario runs 30 s at the paper's 5 ms step with the tuned gain set. Tolerances:
target spin below 1 % of its initial value; momentum reduction >= 95 %; every |s_i|
inside eps_i after a finite time and until the end; base attitude drift bounded by 0.01 rad
(the desired base motion alone drifts 0.000566 * 15 / 2 = 0.0042 rad).
"""
from __future__ import annotations

import numpy as np
import pytest

from tsrsim.io.log import read_log
from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation
from tsrsim.analysis.summary import summarize


@pytest.fixture(scope="module", params=["detumble", "detumble_case_e"])
def run(request, tmp_path_factory):
    path = tmp_path_factory.mktemp("detumble") / f"{request.param}.mcap"
    res = Simulation(load_scenario(request.param)).run(path)
    assert res.status == "completed", res.error
    return path, summarize(path)


def test_target_spin_removed(run):
    _, m = run
    assert abs(m["target_rate_final"]) < 0.01 * abs(m["target_rate_initial"])


def test_momentum_reduced(run):
    _, m = run
    assert m["momentum_reduction"] >= 0.95


def test_sliding_variables_settle_inside_eps(run):
    path, m = run
    assert m["sliding_settle_time_s"] is not None
    log = read_log(path)
    _, s = log.series("/controller/state", "s")
    eps = np.array([0.12] + [0.08] * 6)
    assert np.all(np.abs(s[-200:]) < eps)  # the last second stays inside


def test_base_attitude_bounded(run):
    _, m = run
    assert m["base_attitude_error_max"] < 0.01


def test_linear_momentum_conserved_under_control(run):
    """Joint torques and the base torque are internal/pure torques: P stays 0."""
    _, m = run
    assert m["linear_momentum_drift"] < 1e-6


def test_seed_gains_diverge_and_are_reported():
    """The paper's printed gains are unstable in our geometry (docs/decisions/): the run
    must stop with a divergence report, not silently continue."""
    sc = load_scenario("detumble", ["controller.params.gain_set=paper", "duration_s=2"])
    res = Simulation(sc).run(None)
    assert res.status == "diverged" and res.t_end < 1.0
    # At the step where it appears: an absurd state (beyond MuJoCo's bound, inside one RK4
    # step), command or MuJoCo warning, named (tests/test_divergence.py).
    assert res.error.t == res.t_end
    assert res.error.quantity.startswith(("state ", "command u.", "MuJoCo warning mjWARN_"))


def test_torque_limits_respected(tmp_path):
    sc = load_scenario("detumble", ["duration_s=3", "dual_arm.torque_limits.base_N_m=1.0",
                                    "dual_arm.torque_limits.joint_N_m=0.5"])
    res = Simulation(sc).run(tmp_path / "lim.mcap")
    assert res.status == "completed"
    m = summarize(tmp_path / "lim.mcap")
    peaks = m["torque_peak"]  # the logged command is the saturated one that acted
    assert peaks["base_torque"] == pytest.approx(1.0) and max(v for k, v in peaks.items() if k != "base_torque") == pytest.approx(0.5)


# ------------------------------------------------------------------ the loop itself
def test_repeated_runs_are_reproducible(tmp_path):
    """One Simulation run twice: the same log bytes and the same final state."""
    sim = Simulation(load_scenario("detumble", ["duration_s=0.5", "orbit.enabled=true"]))
    sim.run(tmp_path / "1.mcap")
    a = sim.system.state_vector()
    sim.run(tmp_path / "2.mcap")
    assert (tmp_path / "1.mcap").read_bytes() == (tmp_path / "2.mcap").read_bytes()
    np.testing.assert_array_equal(sim.system.state_vector(), a)


def test_progress_and_the_nanosecond_clock():
    """progress is called about 100 times at the ends of steps, increasing, last at t_end;
    the controller sees t = k dt_ns / 1e9 exactly (the integer-nanosecond clock)."""
    sim = Simulation(load_scenario("detumble", ["duration_s=1.0"]))
    seen, times = [], []
    step = sim.controller.step
    sim.controller.step = lambda t, m: (times.append(t), step(t, m))[1]
    res = sim.run(None, progress=lambda t, duration: seen.append((t, duration)))
    t = np.array([s[0] for s in seen])
    assert 90 <= len(seen) <= 110 and np.all(np.diff(t) >= 0) and t[-1] == res.t_end == 1.0
    assert all(d == 1.0 for _, d in seen)
    assert times == [k * 5_000_000 / 1e9 for k in range(200)]


def test_zero_steps(tmp_path):
    res = Simulation(load_scenario("detumble", ["duration_s=1"])).run(tmp_path / "z.mcap", duration=0.0)
    assert res.status == "completed" and res.n_control_steps == 0 and res.t_end == 0.0
