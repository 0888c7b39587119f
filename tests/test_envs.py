"""tsrsim.envs (issue 14): the dm_env (dm_control control.Environment) and Gymnasium
environments pass their checkers, give the loop's trajectories (zero action = ``--controller
none``; zero residual = the bundled law), reward as their equations say, seed reproducibly,
log episodes as ``tsrsim run`` does, vectorise, and render headless where GL exists."""
from __future__ import annotations

import math

import numpy as np
import pytest

dm_env = pytest.importorskip("dm_env")
pytest.importorskip("dm_control")
from absl.testing import absltest  # noqa: E402
from dm_env import test_utils  # noqa: E402

import tsrsim.envs as envs  # noqa: E402
from tsrsim.core.loop import Simulation  # noqa: E402
from tsrsim.scenario import load_scenario  # noqa: E402

gymnasium = pytest.importorskip("gymnasium")

DET, CAP = envs.GYM_IDS["tsrsim/Detumble-v0"], envs.GYM_IDS["tsrsim/Capture-v0"]


def _episode_states(env, action, n=None):
    """Step a dm_env with a constant action to the end (or n steps); the states after reset
    and after each step (as Simulation.run(record_states=True) records them)."""
    ts = env.reset()
    states = [env.runner.system.state_vector()]
    k = 0
    while not ts.last() and (n is None or k < n):
        ts = env.step(action)
        states.append(env.runner.system.state_vector())
        k += 1
    return np.array(states), ts


# ------------------------------------------------------------------ checkers
@pytest.mark.parametrize("env_id", sorted(envs.GYM_IDS))
def test_gymnasium_env_checker(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(env_id, duration=0.2)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.spec.id == env_id
    env.close()


class DetumbleDmEnvTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    def make_object_under_test(self):
        return envs.make_dm_env(DET[0], DET[1], duration=0.06)


class CaptureDmEnvTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    def make_object_under_test(self):
        return envs.make_dm_env(CAP[0], CAP[1], duration=0.1)


def test_dm_env_is_dm_controls_environment_with_named_physics():
    from dm_control.rl import control

    env = envs.make_dm_env("detumble", duration=0.1)
    assert isinstance(env, control.Environment)
    ts = env.reset()
    assert set(ts.observation) == {"q", "qd"}
    sc = load_scenario("detumble")
    assert env.physics.named.data.qpos["a1"] == pytest.approx(math.radians(sc.dual_arm.initial.arm_a_deg[0]))
    # the Physics is the system's MjData itself, not a copy
    assert env.physics.data.ptr is env.runner.system.data
    assert env.control_timestep() == pytest.approx(sc.control.period_s)
    env.close()


# --------------------------------------------------------- the loop's trajectories
@pytest.mark.parametrize("name, duration", [("detumble", 0.5), ("vbar_capture", 0.3)])
def test_zero_action_episode_equals_controller_none_run(name, duration):
    env = envs.make_dm_env(name, duration=duration)
    states, ts = _episode_states(env, np.zeros(len(env.runner.system.actuator_names)))
    assert ts.last() and ts.discount == 1.0  # the time limit: a truncation
    run = Simulation(load_scenario(name, controller="none", duration=duration)).run(None, record_states=True)
    assert run.status == "completed"
    np.testing.assert_array_equal(states, run.states)
    env.close()


@pytest.mark.parametrize("name, duration", [("detumble", 0.5), ("vbar_capture", 0.3)])
def test_zero_residual_episode_equals_the_bundled_controller_run(name, duration):
    env = envs.make_dm_env(name, duration=duration, residual=True)
    states, _ = _episode_states(env, np.zeros(len(env.runner.system.actuator_names)))
    sc = load_scenario(name, duration=duration)
    assert sc.controller.name in ("tde_asmc", "artc")
    run = Simulation(sc).run(None, record_states=True)
    np.testing.assert_array_equal(states, run.states)
    env.close()


def test_several_environments_in_one_process_interleaved():
    """Two capture environments (orbital forces and analytic contact in the passive callback)
    stepped in alternation give each the trajectory it has alone."""
    a = envs.make_dm_env("vbar_capture", duration=0.2, residual=True)
    b = envs.make_dm_env("vbar_capture", duration=0.2)
    alone_a, _ = _episode_states(a, np.zeros(4))
    alone_b, _ = _episode_states(b, np.array([2.0, 0.1, -0.1, 0.01]))
    a.reset(), b.reset()
    sa, sb = [a.runner.system.state_vector()], [b.runner.system.state_vector()]
    for _ in range(len(alone_a) - 1):
        a.step(np.zeros(4))
        b.step(np.array([2.0, 0.1, -0.1, 0.01]))
        sa.append(a.runner.system.state_vector())
        sb.append(b.runner.system.state_vector())
    np.testing.assert_array_equal(np.array(sa), alone_a)
    np.testing.assert_array_equal(np.array(sb), alone_b)


# --------------------------------------------------------------------- rewards
def test_detumble_reward_is_its_equation_under_a_constant_base_torque():
    """Only the base torque changes the compound system's angular momentum (orbit off):
    L_{k+1} = L_k + tau dt (zero-order hold), so with c_theta = 0 and u = (tau, 0, ..., 0)
    r_k = (|L_k| - |L_k + tau dt|) / |L_0| - c_tau dt tau^2, in closed form from L_0."""
    tau, c_tau = 1.5, 2e-3
    env = envs.make_dm_env("detumble", duration=0.5, reward={"c_tau": c_tau, "c_theta": 0.0})
    ts = env.reset()
    L0 = env.runner.task.L0 * np.sign(env.runner.task.L)  # signed initial momentum
    dt = env.runner.period
    rewards = []
    while not ts.last():
        ts = env.step(np.array([tau, 0, 0, 0, 0, 0, 0.0]))
        rewards.append(ts.reward)
    k = np.arange(len(rewards))
    L = L0 + tau * dt * k
    expect = (np.abs(L) - np.abs(L + tau * dt)) / abs(L0) - c_tau * dt * tau**2
    np.testing.assert_allclose(rewards, expect, rtol=0, atol=1e-9)
    assert len(rewards) == 100


def test_capture_reward_terms_at_the_start():
    """At the start the handle is far from the capture area and there is no contact: the
    reward is -c_d dt d - c_T dt v with the tension shortfall v = T_min - T."""
    env = envs.make_dm_env("vbar_capture", duration=0.05, reward={"c_d": 2.0, "c_T": 0.5})
    env.reset()
    sys_ = env.runner.system
    ts = env.step(np.zeros(4))  # T = 0 < tension_min_N = 1 N
    _, rel, _ = sys_._cage_geometry()
    d = math.hypot(rel[0], rel[1])
    dt = env.runner.period
    assert not np.asarray(ts.observation["contact_wrench_O"]).any()
    assert ts.reward == pytest.approx(-2.0 * dt * d - 0.5 * dt * 1.0, rel=1e-12)


def test_unknown_reward_option_is_one_clear_error():
    from tsrsim.errors import ScenarioError

    with pytest.raises(ScenarioError, match=r"unknown reward option\(s\) \['c_x'\]; expected: c_tau, c_theta"):
        envs.make_dm_env("detumble", reward={"c_x": 1.0})


# ------------------------------------------------------------------ termination
def test_divergence_terminates_with_the_loops_message():
    env = gymnasium.make("tsrsim/Detumble-v0", duration=0.5).unwrapped
    env.reset(seed=0)
    env.step(np.zeros(7))
    obs, r, terminated, truncated, info = env.step(np.full(7, np.nan))
    assert terminated and not truncated and r == 0.0
    assert "simulation failed at t = 0.005 s: command u.base_torque = nan N m is not finite" in info["error"]


def test_time_limit_is_a_truncation():
    env = gymnasium.make("tsrsim/Detumble-v0", duration=0.02).unwrapped
    env.reset(seed=0)
    flags = [env.step(np.zeros(7))[2:4] for _ in range(4)]
    assert flags == [(False, False)] * 3 + [(False, True)]


# ----------------------------------------------------------------------- seeds
def test_reset_seed_is_reproducible_and_randomises_the_initial_state():
    env = gymnasium.make("tsrsim/Detumble-v0", duration=0.1, qvel_noise=0.01).unwrapped
    a, _ = env.reset(seed=7)
    a2 = env.step(np.ones(7))[0]
    b, _ = env.reset(seed=7)
    b2 = env.step(np.ones(7))[0]
    c, _ = env.reset(seed=8)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
        np.testing.assert_array_equal(a2[k], b2[k])
    assert not np.array_equal(a["qd"], c["qd"])
    # the noise is what was asked: 0.01 rad/s on each rate
    nominal, _ = gymnasium.make("tsrsim/Detumble-v0", duration=0.1).unwrapped.reset(seed=7)
    assert 0 < np.max(np.abs(a["qd"] - nominal["qd"])) < 0.05
    np.testing.assert_array_equal(a["q"], nominal["q"])


# ---------------------------------------------------------------------- logging
def test_episode_logs_like_tsrsim_run(tmp_path):
    """A zero-residual episode's log is the bundled run's: same summary; replay --verify passes."""
    from tsrsim.analysis.replay import replay
    from tsrsim.analysis.summary import summarize

    env = gymnasium.make("tsrsim/Detumble-v0", duration=0.5, residual=True,
                         log_path=str(tmp_path / "ep{episode}.mcap")).unwrapped
    for _ in range(2):
        env.reset(seed=0)
        done = False
        while not done:
            _, _, te, tr, info = env.step(np.zeros(7))
            done = te or tr
    env.close()
    assert info["log_path"] == str(tmp_path / "ep1.mcap")
    sc = load_scenario("detumble", DET[1], duration=0.5)
    run = Simulation(sc).run(tmp_path / "run.mcap")
    s_env, s_run = summarize(tmp_path / "ep1.mcap"), summarize(tmp_path / "run.mcap")
    assert s_env == s_run
    rep = replay(tmp_path / "ep0.mcap")
    assert rep["steps_compared"] == run.n_control_steps + 1 and rep["max_abs_state_diff"] == 0.0
    assert not rep["problems"], rep["problems"]


def test_agent_episode_log_names_the_agent(tmp_path):
    from tsrsim.analysis.summary import summarize

    env = envs.make_dm_env("detumble", duration=0.1, log_path=tmp_path / "a.mcap")
    _episode_states(env, np.zeros(7))
    env.close()
    s = summarize(tmp_path / "a.mcap")
    assert s["controller"] == "agent" and s["duration_s"] == pytest.approx(0.1)


# -------------------------------------------------------------------- vectorised
@pytest.mark.parametrize("vector", ["sync", "async"])
def test_vector_envs_equal_single_envs(vector):
    n, steps = 4, 5
    make = lambda: gymnasium.make("tsrsim/Capture-v0", duration=0.2, qvel_noise=1e-3)  # noqa: E731
    cls = gymnasium.vector.SyncVectorEnv if vector == "sync" else gymnasium.vector.AsyncVectorEnv
    kw = {} if vector == "sync" else {"context": "fork"}
    venv = cls([make] * n, **kw)
    seeds = [11, 12, 13, 14]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, n, 4)) * np.array([1.0, 2.0, 2.0, 0.1]) + np.array([2.0, 0, 0, 0])
    obs, _ = venv.reset(seed=seeds)
    vec = [obs["xi"].copy()]
    for k in range(steps):
        obs, *_ = venv.step(actions[k])
        vec.append(obs["xi"].copy())
    venv.close()
    for i in range(n):
        env = make().unwrapped
        o, _ = env.reset(seed=seeds[i])
        single = [o["xi"]]
        for k in range(steps):
            single.append(env.step(actions[k, i])[0]["xi"])
        np.testing.assert_array_equal(np.array(single), np.array(vec)[:, i])
        env.close()


# ---------------------------------------------------------------------- render
def test_render_rgb_frames():
    env = gymnasium.make("tsrsim/Detumble-v0", duration=0.1, render_mode="rgb_array").unwrapped
    env.reset(seed=0)
    try:
        frame = env.render()
    except Exception as exc:  # no EGL/OSMesa on this machine
        pytest.skip(f"no offscreen GL ({type(exc).__name__}: {exc})")
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    env.step(np.full(7, 50.0))
    for _ in range(10):
        env.step(np.full(7, 50.0))
    assert not np.array_equal(frame, env.render())  # the robot moved
    env.close()


# ------------------------------------------------------------------ the example
def test_cem_example_beats_zero_action_on_a_small_budget(capsys):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "cem_detumble.py"
    spec = importlib.util.spec_from_file_location("cem_detumble", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--iterations", "2", "--population", "4", "--duration", "1.0"]) == 0
    out = capsys.readouterr().out
    zero = float(out.split("zero action: return ")[1].split()[0])
    best = float(out.split("linear rate feedback: return ")[1].split(";")[0])
    assert best > zero and abs(zero) < 1e-6  # zero action: the momentum stays (the attitude cost ~ 0)


def test_an_agent_episode_runs_no_watchdog_thread_and_a_residual_one_does():
    """Agent-only episodes have no law to watch (the action is the command): no watchdog
    thread per episode; a residual episode runs the scenario's controller (possibly a user's)
    under the watchdog as `tsrsim run` does."""
    import threading

    def watchdogs():  # (another test's, still alive in this process, were there before: not counted)
        return {t for t in threading.enumerate() if t.name == "tsrsim-controller-watchdog"}

    for residual, expected in ((False, 0), (True, 1)):
        before = watchdogs()
        env = envs.make_dm_env("detumble", duration=0.05, residual=residual)
        env.reset()
        env.step(np.zeros(env.action_spec().shape))
        assert len(watchdogs() - before) == expected, residual
        env.close()
