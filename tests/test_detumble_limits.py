"""The detumble within actuator torque limits (issue 10, item 1; docs/decisions/0101).

Targets, from runs of 300 s at the paper's 5 ms step (tuned gains): every actuator limited to
2 N m, every actuator to 1 N m, the joints to 2 N m with the base unlimited (both ``tde`` and
``tde_asmc``), and targets A-E at 1 N m (``tde_asmc``): no divergence, momentum reduction
>= 0.99 at the end, |L(t)| never above 1.02 |L0|, the base attitude bounded.

Each configuration runs once (a module fixture), without a log, through the simulation's
loop; every 10th control step (0.05 s) the state, the applied command and the switching
gains are sampled, and the compound system's angular momentum L_z (MuJoCo's subtree
momentum of the base, about the compound CoM) is computed from the state afterwards
(between two samples L changes by at most |tau_b| x 0.05 s: 0.1 N m s at 2 N m).

Closed forms used: theta_b is a cyclic coordinate and the base torque the only external
torque, so dL/dt = tau_b and |L0| / tau_b,max is the shortest detumble of any profile; the
quintic rate decay's peak |qdd_d| is 1.875 |qd0| / T_d, so its peak momentum rate is
1.875 |L0| / T_d and the planned T_d is 1.875 |L0| / (0.8 tau_b,max) (torque budget 0.8).
"""
from __future__ import annotations

import math
import warnings

import mujoco
import numpy as np
import pytest

from controllers import ControllerContext, JointMeasurement
from controllers.dual_arm.desired_motion import BudgetedRateDecay, QuinticRateDecay
from controllers.dual_arm.tde import COORD_NAMES, TDEGains, TorqueBudgetWarning
from tsrsim.io.log import read_log
from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation

DURATION = 300.0
EVERY = 10  # control steps per block (0.05 s)
BASE_RATE0 = 0.000566  # rad/s, Table 3: the desired base motion drifts BASE_RATE0 T_d / 2
TRACKING_BOUND = 0.05  # rad: |theta_b - theta_0| beyond the desired drift (the unlimited run: 1.4e-4)

#: (case, controller, (base limit, joint limit)) of the targets
CONFIGS = [("detumble", c, lim) for c in ("tde", "tde_asmc") for lim in ((2.0, 2.0), (1.0, 1.0), (None, 2.0))]
CONFIGS += [(f"detumble_case_{x}", "tde_asmc", (1.0, 1.0)) for x in "abcde"]


def _ids(cfg):
    case, ctrl, (b, j) = cfg
    return f"{case}-{ctrl}-base{b}-joint{j}"


# One xdist group a configuration: its run (the module's cache) is computed by one worker only.
PARAMS = [pytest.param(c, id=_ids(c), marks=pytest.mark.xdist_group(f"limits-{_ids(c)}")) for c in CONFIGS]


def overrides(ctrl, limits, duration, extra=()):
    base, joint = limits
    return [f"controller.name={ctrl}", "controller.params.gain_set=tuned", f"duration_s={duration}",
            f"dual_arm.torque_limits.base_N_m={'null' if base is None else base}",
            f"dual_arm.torque_limits.joint_N_m={'null' if joint is None else joint}", *extra]


def run_sampled(case, ctrl, limits, duration=DURATION, extra=()):
    """Run without a log; sample the state, k and the applied command u every EVERY steps
    (as the loop applies it, before the physics of that step) and the final state; L_z and
    theta_b from the sampled states."""
    sc = load_scenario(case, overrides(ctrl, limits, duration, extra))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sim = Simulation(sc)
    system, ctl, m = sim.system, sim.controller, sim.model
    assert not system.needs_forward(ctl)
    states, ks, us = [], [], []
    apply, count = system.apply, [0]

    def sampled_apply(command):
        u = apply(command)
        if count[0] % EVERY == 0:
            states.append(system.state_vector())
            ks.append(np.array(ctl.state().get("k", np.zeros(7))))
            us.append(u.copy())
        count[0] += 1
        return u

    system.apply = sampled_apply
    res = sim.run(None)
    states.append(system.state_vector())
    ks.append(np.array(ctl.state().get("k", np.zeros(7))))
    us.append(us[-1])
    n = len(system.state_names) // 2
    theta = system.state_names.index("q.base_theta")
    d = mujoco.MjData(m)
    L = []
    for x in states:
        d.qpos[system._qadr], d.qvel[system._dadr] = x[:n], x[n:]
        mujoco.mj_forward(m, d)
        mujoco.mj_subtreeVel(m, d)
        L.append(float(d.subtree_angmom[system.base_id][2]))
    t = np.arange(len(states)) * EVERY * sc.control.period_s
    t[-1] = res.t_end
    return {"t": t, "L": np.array(L), "theta": np.array(states)[:, theta] - system.theta0, "k": np.array(ks),
            "u": np.array(us), "status": res.status, "t_end": res.t_end, "gains": ctl.gains,
            "limit": system.torque_limit.copy(),
            "warnings": [w for w in caught if issubclass(w.category, TorqueBudgetWarning)]}


@pytest.fixture(scope="module")
def runs():
    return {}


@pytest.fixture
def run(runs, request):
    cfg = request.param
    if cfg not in runs:
        runs[cfg] = run_sampled(*cfg)
    return runs[cfg]


@pytest.mark.parametrize("run", PARAMS, indirect=True)
def test_no_divergence_and_momentum_removed(run):
    assert run["status"] == "completed" and run["t_end"] == pytest.approx(DURATION)
    L = run["L"]
    assert np.isfinite(L).all()
    assert 1.0 - abs(L[-1]) / abs(L[0]) >= 0.99


@pytest.mark.parametrize("run", PARAMS, indirect=True)
def test_momentum_never_above_initial(run):
    L = run["L"]
    assert np.max(np.abs(L)) <= 1.02 * abs(L[0])


@pytest.mark.parametrize("run", PARAMS, indirect=True)
def test_base_attitude_bounded(run):
    theta = run["theta"]
    bound = BASE_RATE0 * run["gains"].T_d / 2 + TRACKING_BOUND
    assert np.max(np.abs(theta)) <= bound


@pytest.mark.parametrize("run", PARAMS, indirect=True)
def test_limits_respected_and_switching_gains_bounded(run):
    u, lim = run["u"], run["limit"]
    assert np.all(np.abs(u) <= lim)
    k = run["k"]
    assert np.isfinite(k).all() and np.all(k >= 0.0)
    k_max = getattr(run["gains"], "k_max", None)
    if k_max is not None:
        assert np.all(k <= k_max)


@pytest.mark.parametrize("run", [p for p in PARAMS if p.values[0][0] == "detumble" and p.values[0][2][0] is not None],
                         indirect=True)
def test_planned_detumble_time_and_warning(run):
    """The slowest T_d = 1.875 |L0| / (0.8 tau_b) with L0 from MuJoCo at t = 0 (for the nominal
    target the base axis binds: its p0 = L0 is the largest), named in the warning at
    construction; the reference re-planned within it finishes faster."""
    tau_b = run["limit"][0]
    expected = 1.875 * abs(run["L"][0]) / (0.8 * tau_b)
    assert run["gains"].T_d_max == pytest.approx(expected, rel=1e-9) and run["gains"].T_d == 15.0
    assert len(run["warnings"]) == 1
    text = str(run["warnings"][0].message)
    assert f"feasible T_d within the torque limits is {expected:.4g} s" in text and "base_torque" in text
    assert expected >= abs(run["L"][0]) / tau_b  # never below the minimum of any profile
    L, t = run["L"], run["t"]
    t99 = t[np.nonzero(np.abs(L) > 0.01 * abs(L[0]))[0][-1] + 1]
    assert abs(L[0]) / tau_b < t99 < 0.9 * expected  # between the bound and the static plan's 99 % point


def test_unlimited_run_unchanged_by_the_new_machinery():
    """Without limits: no warning, T_d as requested, k_max unbounded, and anti-windup on or off
    gives the same floats (the machinery is inactive when no limit binds)."""
    states = []
    for aw in ("true", "false"):
        sc = load_scenario("detumble", overrides("tde_asmc", (None, None), 5.0,
                                                 (f"controller.params.anti_windup={aw}",)))
        with warnings.catch_warnings():
            warnings.simplefilter("error", TorqueBudgetWarning)
            sim = Simulation(sc)
        g = sim.controller.gains
        assert g.T_d == g.T_d_max == 15.0 and np.all(np.isinf(g.k_max))
        assert type(sim.controller.desired) is QuinticRateDecay
        res = sim.run(None)
        assert res.status == "completed"
        states.append(sim.system.state_vector())
    np.testing.assert_array_equal(states[0], states[1])


def test_requested_T_d_kept_when_told_and_warned():
    sc = load_scenario("detumble", overrides("tde", (2.0, 2.0), 1.0, ("controller.params.fit_T_d=false",)))
    with pytest.warns(TorqueBudgetWarning, match=r"feasible T_d within the torque limits is 45\.77 s; keeping the "
                                                  r"requested T_d"):
        sim = Simulation(sc)
    assert sim.controller.gains.T_d == sim.controller.gains.T_d_max == 15.0
    assert type(sim.controller.desired) is QuinticRateDecay


# ------------------------------------------------------------------ the adaptive law, alone
def _asmc(anti_windup, k_max=None):
    from controllers.dual_arm.tde_asmc import TDEASMCController, TDEASMCGains

    params = {"gain_set": "paper", "anti_windup": anti_windup}
    if k_max is not None:
        params["k_max"] = k_max
    gains = TDEASMCGains.from_params(params)
    q0, qd0 = np.zeros(7), np.zeros(7)
    return TDEASMCController(gains, QuinticRateDecay(q0, qd0, 10.0), 0.005)


def _drive(ctrl, limit, steps=200):
    """|s| = 0.5 rad/s >= eps on every axis (k grows); the plant 'applies' clip(tau, +-limit)."""
    L = ctrl.control_dt
    ks = []
    for j in range(steps):
        t = j * L
        m = JointMeasurement(t, np.full(7, -0.5 * t), np.full(7, -0.5), names=COORD_NAMES)
        tau = ctrl.step(t, m)
        ctrl.record_applied(np.clip(tau, -limit, limit))
        ks.append(ctrl.state()["k"])
    return np.array(ks)


def test_switching_gains_do_not_grow_while_saturated():
    free = _drive(_asmc(True), np.inf)
    assert free[-1].min() > free[1].max()  # unsaturated: every gain grows (rule 12, |s| >= eps)
    held = _drive(_asmc(True), 1e-9)  # every command saturates from the first step on
    np.testing.assert_array_equal(held, np.broadcast_to(held[0], held.shape))  # k stays at k0 = 0 (no growth, nothing to lose)
    wound = _drive(_asmc(False), 1e-9)  # the paper's law, without anti-windup: winds up
    np.testing.assert_array_equal(wound, free)


def test_switching_gains_projected_onto_k_max():
    k_max = [0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07]
    ks = _drive(_asmc(True, k_max), np.inf)
    assert np.all(ks <= np.array(k_max))
    np.testing.assert_array_equal(ks[-1], k_max)  # every gain reached its bound and stayed


def test_k_max_defaults_from_the_torque_limits():
    """k_max_i = tau_max_i / H_bar_ii of the acting (full) estimate; inf where unlimited."""
    sc = load_scenario("detumble", overrides("tde_asmc", (2.0, None), 0.1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorqueBudgetWarning)
        sim = Simulation(sc)
    g = sim.controller.gains
    H = 0.05 * sim.system.controller_extra()["effective_inertia_nominal"]
    assert g.k_max[0] == pytest.approx(2.0 / H[0, 0], rel=1e-12) and np.all(np.isinf(g.k_max[1:]))


@pytest.mark.parametrize("params, key", [({"k_max": [-1.0] * 7}, "k_max"), ({"k_max": [1.0] * 6}, "k_max"),
                                         ({"k_max": "big"}, "k_max"), ({"anti_windup": "yes"}, "anti_windup")])
def test_bad_new_gains_are_rejected(params, key):
    from controllers.dual_arm.tde_asmc import TDEASMCGains

    with pytest.raises(ValueError, match=f"'{key}'"):
        TDEASMCGains.from_params(params)


@pytest.mark.parametrize("params, key", [({"torque_budget": 1.5}, "torque_budget"),
                                         ({"torque_budget": 0.0}, "torque_budget"),
                                         ({"fit_T_d": "yes"}, "fit_T_d")])
def test_bad_desired_params_are_rejected(params, key):
    import controllers

    ctx = ControllerContext(system="dual_arm", coord_names=COORD_NAMES,
                            actuator_names=("base_torque", "tau_a1", "tau_a2", "tau_a3", "tau_b1", "tau_b2", "tau_b3"),
                            control_dt=0.005, params={"gain_set": "paper", **params},
                            initial=JointMeasurement(0.0, np.zeros(7), np.zeros(7), names=COORD_NAMES))
    for name in ("tde", "tde_asmc"):
        with pytest.raises(ValueError, match=f"'{key}'"):
            controllers.make(name, ctx)


# ------------------------------------------------------------------ the gains that acted, logged
@pytest.mark.parametrize("gain_set", ["tuned", "paper"])
def test_logged_gains_are_the_ones_that_acted(tmp_path, gain_set):
    """tuned: H_bar in the log is the full matrix 0.05 x the nominal effective inertia (not the
    paper's diagonal), with the T_d that acted; paper: the diagonal."""
    import json

    sc = load_scenario("detumble", ["controller.name=tde_asmc", f"controller.params.gain_set={gain_set}",
                                    "duration_s=0.05", "dual_arm.torque_limits.base_N_m=2"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorqueBudgetWarning)
        sim = Simulation(sc)
    sim.run(tmp_path / "g.mcap")
    meta = read_log(tmp_path / "g.mcap").metadata["controller_gains"]
    H = np.array(json.loads(meta["H_bar"]))
    if gain_set == "tuned":
        M = sim.system.controller_extra()["effective_inertia_nominal"]
        np.testing.assert_allclose(H, 0.05 * M, rtol=1e-15)
        np.testing.assert_array_equal(H, sim.controller.H_bar)
    else:
        np.testing.assert_array_equal(H, TDEGains().H_bar)
    assert json.loads(meta["T_d"]) == 15.0
    assert json.loads(meta["T_d_max"]) == pytest.approx(1.875 * 39.061 / 1.6, rel=1e-4)
    assert json.loads(meta["k_max"])[0] == pytest.approx(2.0 / (H[0, 0] if H.ndim == 2 else H[0]))


# ------------------------------------------------------------------- the re-planned reference
@pytest.mark.parametrize("name", ["tde", "tde_asmc"])
def test_budgeted_reference_slows_down_within_its_bounds(name):
    """On a torque-limited run (the controller told the saturated torque) the phase slows
    down (sigma < 1) and stays above T_d / T_max; x advances by sigma L / T_d each step and
    q_d integrates qd_d (trapezoid): both checked step by step from the named state."""
    sc = load_scenario("detumble", overrides(name, (1.0, 1.0), 8.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorqueBudgetWarning)
        sim = Simulation(sc)
    ctl = sim.controller
    assert type(ctl.desired) is BudgetedRateDecay
    T_d, T_max, L = ctl.desired.T_d, ctl.desired.T_max, ctl.control_dt
    seen = []
    step = ctl.step

    def recording(t, m):
        tau = step(t, m)
        st = ctl.law_state[0]
        seen.append((float(st["x"]), float(st["sigma"]), st["q_d"].copy(), st["qd_d"].copy()))
        return tau

    ctl.step = recording
    assert sim.run(None).status == "completed"
    x = np.array([s[0] for s in seen])
    sigma = np.array([s[1] for s in seen])
    assert T_d / T_max <= sigma.min() and sigma[-1] < 1.0 and 0.0 < x[-1] < 1.0
    assert np.all(np.diff(sigma) <= 0.0)  # only ever slows down
    np.testing.assert_allclose(np.diff(x), sigma[:-1] * L / T_d, rtol=1e-12, atol=0.0)
    q_d = np.array([s[2] for s in seen])
    qd_d = np.array([s[3] for s in seen])
    np.testing.assert_allclose(np.diff(q_d, axis=0), 0.5 * (qd_d[1:] + qd_d[:-1]) * L, rtol=1e-9, atol=1e-15)
