"""Initial-state randomisation from scenario dispersions (issue 14): ``dispersions={...}`` of the
environments, in the campaign files' syntax, drawn at every reset from the reset's seed and
applied as scenario overrides (a model key rebuilds the episode's model)."""
from __future__ import annotations

import math

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
pytest.importorskip("dm_control")
from absl.testing import absltest  # noqa: E402
from dm_env import test_utils  # noqa: E402
from gymnasium.utils import seeding  # noqa: E402

import tsrsim.envs as envs  # noqa: E402
from tsrsim.errors import ScenarioError  # noqa: E402

DET, CAP = envs.GYM_IDS["tsrsim/Detumble-v0"], envs.GYM_IDS["tsrsim/Capture-v0"]
RATE = "dual_arm.initial.base_rate_rad_s"
MASS = "dual_arm.target.mass_kg"
SPIN = "tsr.target.spin_deg_s"
STATE = {RATE: {"dist": "uniform", "low": 0.0, "high": 0.01}}
BOTH = {**STATE, MASS: {"dist": "normal", "mean": 1.0, "std": 0.1, "relative": True}}


def _trajectory(env, seed, n=5, action=None):
    obs, info = env.reset(seed=seed)
    out = [obs["qd"].copy()]
    for _ in range(n):
        obs = env.step(np.full(env.action_space.shape, 3.0) if action is None else action)[0]
        out.append(obs["qd"].copy())
    return info["dispersions"], np.array(out)


def test_same_seed_same_draw_and_trajectory_different_seeds_differ():
    env = gymnasium.make("tsrsim/Detumble-v0", duration=0.1, dispersions=BOTH).unwrapped
    a, ta = _trajectory(env, 11)
    _trajectory(env, 12)  # (another episode between: no state carried over)
    b, tb = _trajectory(env, 11)
    assert a == b
    np.testing.assert_array_equal(ta, tb)
    c, tc = _trajectory(env, 12)
    assert c[RATE] != a[RATE] and c[MASS] != a[MASS]
    assert not np.array_equal(ta, tc)
    env.close()


def test_draws_are_the_inverse_cdf_of_the_seeds_uniforms_in_key_order():
    """Independently: Gymnasium's generator of the seed, one uniform per key in order."""
    env = gymnasium.make("tsrsim/Detumble-v0", duration=0.05, dispersions=BOTH).unwrapped
    for seed in (0, 5):
        obs, info = env.reset(seed=seed)
        u = seeding.np_random(seed)[0].random(2)
        assert info["dispersions"][RATE] == pytest.approx(0.01 * u[0], rel=1e-15, abs=0)
        z = math.sqrt(2.0) * _erfinv(2.0 * u[1] - 1.0)
        assert info["dispersions"][MASS] == pytest.approx(200.0 * (1.0 + 0.1 * z), rel=1e-9)
        # the initial state is the drawn scenario's: the base rate is the drawn one
        assert obs["qd"][0] == pytest.approx(info["dispersions"][RATE], abs=1e-15)
    env.close()


def _erfinv(y: float) -> float:
    """Inverse error function by Newton's method on math.erf (independent of scipy)."""
    x = 0.0
    for _ in range(60):
        x -= (math.erf(x) - y) / (2.0 / math.sqrt(math.pi) * math.exp(-x * x))
    return x


def test_draws_follow_the_distributions():
    """N = 300 resets: a uniform inside its bounds with mean (low + high) / 2 within 4 standard
    errors (sigma = (high - low) / sqrt 12); a truncated normal inside its bounds; a choice's
    frequencies within 4 standard errors of its weights."""
    disp = {RATE: {"dist": "uniform", "low": 0.002, "high": 0.012},
            "dual_arm.initial.arm_a_rate_rad_s": {"dist": "choice", "values": [[0.0, 0.0, 0.0], [0.1, 0.1, 0.1]],
                                                  "weights": [3, 1]},
            "dual_arm.initial.base_theta_rad": {"dist": "truncated_normal", "mean": 0.1, "std": 0.5,
                                                "low": 0.0, "high": 0.2}}
    env = envs.make_dm_env(DET[0], DET[1], duration=0.01, dispersions=disp, seed=3)
    assert env.dispersions.model_keys == ()  # (initial-state keys only: the compiled model is kept)
    model = env.runner.sim.model
    n = 300
    rates, picks, thetas = [], [], []
    for _ in range(n):
        ts = env.reset()
        s = env.sampled
        rates.append(s[RATE])
        picks.append(s["dual_arm.initial.arm_a_rate_rad_s"][0] > 0)
        thetas.append(s["dual_arm.initial.base_theta_rad"])
        assert ts.observation["qd"][0] == pytest.approx(s[RATE], abs=1e-15)
        assert env.runner.sim.model is model
    rates, thetas = np.array(rates), np.array(thetas)
    assert rates.min() >= 0.002 and rates.max() <= 0.012
    assert abs(rates.mean() - 0.007) < 4 * (0.01 / math.sqrt(12)) / math.sqrt(n)
    assert thetas.min() >= 0.0 and thetas.max() <= 0.2
    p = np.mean(picks)
    assert abs(p - 0.25) < 4 * math.sqrt(0.25 * 0.75 / n)
    env.close()


def test_a_model_key_changes_the_episodes_model_and_the_log_replays(tmp_path):
    from tsrsim.analysis.replay import replay
    from tsrsim.io.log import read_log
    from tsrsim.scenario import load_yaml

    disp = {MASS: {"dist": "uniform", "low": 100.0, "high": 300.0}}
    env = gymnasium.make("tsrsim/Detumble-v0", duration=0.05, dispersions=disp,
                         log_path=str(tmp_path / "ep{episode}.mcap")).unwrapped
    assert env._env.dispersions.model_keys == (MASS,)
    masses, trajectories = [], []
    for seed in (1, 2):
        drawn, traj = _trajectory(env, seed, n=5)  # (of the 10 steps of the episode)
        tid = env.runner.system.model.body("target").id
        assert env.runner.system.model.body_mass[tid] == drawn[MASS]
        masses.append(drawn[MASS])
        trajectories.append(traj)
        while not env.step(np.zeros(7))[3]:  # to the time limit: the log complete
            pass
    env.close()
    assert masses[0] != masses[1]
    assert not np.allclose(trajectories[0][1:], trajectories[1][1:], rtol=0, atol=1e-12)  # another plant
    for ep, m in enumerate(masses):
        log = read_log(tmp_path / f"ep{ep}.mcap")
        assert load_yaml(log.attachments["scenario.yaml"].decode())["dual_arm"]["target"]["mass_kg"] == m
        rep = replay(tmp_path / f"ep{ep}.mcap", tolerance=0.0)
        assert rep["verified"] and not rep["model_differences"], rep["problems"]


def test_capture_spin_dispersion_sets_the_targets_initial_rate():
    disp = {SPIN: {"dist": "uniform", "low": 0.5, "high": 2.0}}
    env = gymnasium.make("tsrsim/Capture-v0", duration=0.05, dispersions=disp).unwrapped
    for seed in (0, 1):
        obs, info = env.reset(seed=seed)
        spin = info["dispersions"][SPIN]
        assert 0.5 <= spin <= 2.0
        assert obs["psid_t"][0] == pytest.approx(math.radians(spin), rel=1e-9)
    env.close()


def test_qvel_noise_still_works_with_dispersions():
    env = gymnasium.make("tsrsim/Detumble-v0", duration=0.05, dispersions=STATE, qvel_noise=0.01).unwrapped
    a, _ = env.reset(seed=4)
    b, _ = env.reset(seed=4)
    np.testing.assert_array_equal(a["qd"], b["qd"])
    plain = gymnasium.make("tsrsim/Detumble-v0", duration=0.05, dispersions=STATE).unwrapped
    c, _ = plain.reset(seed=4)
    assert 0 < np.max(np.abs(a["qd"][1:] - c["qd"][1:])) < 0.05  # the noise on top of the drawn state
    env.close()
    plain.close()


@pytest.mark.parametrize("env_id, disp", [("tsrsim/Detumble-v0", BOTH),
                                          ("tsrsim/Capture-v0", {SPIN: {"dist": "normal", "mean": 1.15, "std": 0.1}})])
def test_gymnasium_env_checker_with_dispersions(env_id, disp):
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(env_id, duration=0.2, dispersions=disp)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


class DetumbleDispersedDmEnvTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    def make_object_under_test(self):
        return envs.make_dm_env(DET[0], DET[1], duration=0.06, dispersions=BOTH, seed=0)


class CaptureDispersedDmEnvTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    def make_object_under_test(self):
        return envs.make_dm_env(CAP[0], CAP[1], duration=0.1, seed=0,
                                dispersions={SPIN: {"dist": "lognormal", "mu": 0.1, "sigma": 0.2}})


@pytest.mark.parametrize("disp, key, words", [
    ({RATE: {"dist": "beta", "a": 1}}, f"dispersions.{RATE}.dist", "expected one of"),
    ({RATE: {"dist": "uniform", "low": 1.0, "high": 0.0}}, f"dispersions.{RATE}", "high > low"),
    ({RATE: {"dist": "normal", "mean": 0.0}}, f"dispersions.{RATE}", "std"),
    ({RATE: 0.01}, f"dispersions.{RATE}", "expected a mapping"),
    ({"dual_arm.target.mass_kgg": {"dist": "uniform", "low": 1.0, "high": 2.0}}, "dispersions.dual_arm.target.mass_kgg",
     "mass_kgg"),
    ({MASS: {"dist": "uniform", "low": -2.0, "high": -1.0}}, f"dispersions.{MASS}", "value"),
    ({RATE: {"dist": "grid", "values": [0.0, 0.1]}}, f"dispersions.{RATE}", "choice"),
    ({"seed": {"dist": "choice", "values": [1, 2]}}, "dispersions.seed", "seed"),
    ({"dual_arm.torque_limits.joint_N_m": {"dist": "uniform", "low": 10.0, "high": 20.0}},
     "dispersions.dual_arm.torque_limits.joint_N_m", "action bounds"),
    ({"name": {"dist": "normal", "mean": 1.0, "std": 0.1, "relative": True}}, "dispersions.name", "relative"),
    (["not", "a", "mapping"], "dispersions", "expected a mapping"),
])
def test_bad_dispersions_are_one_clear_error_naming_the_key(disp, key, words):
    with pytest.raises(ScenarioError) as exc:
        envs.make_dm_env(DET[0], DET[1], duration=0.05, dispersions=disp)
    assert exc.value.key.startswith(key), (exc.value.key, str(exc.value))
    assert words in str(exc.value)
    assert "\n" not in str(exc.value)
    with pytest.raises(ScenarioError):  # the same through Gymnasium
        gymnasium.make("tsrsim/Detumble-v0", duration=0.05, dispersions=disp)


@pytest.mark.parametrize("vector", ["sync", "async"])
def test_vector_envs_with_dispersions_equal_single_envs(vector):
    cls = gymnasium.vector.SyncVectorEnv if vector == "sync" else gymnasium.vector.AsyncVectorEnv
    make = lambda: gymnasium.make("tsrsim/Detumble-v0", duration=0.05, dispersions=BOTH)  # noqa: E731
    v = cls([make for _ in range(2)])
    obs, info = v.reset(seed=[3, 4])
    obs2 = v.step(np.ones((2, 7)))[0]
    v.close()
    for i, seed in enumerate((3, 4)):
        single = make()
        o, inf = single.reset(seed=seed)
        o2 = single.step(np.ones(7))[0]
        single.close()
        assert info["dispersions"][MASS][i] == inf["dispersions"][MASS]
        np.testing.assert_array_equal(obs2["qd"][i], o2["qd"])


def test_an_initial_state_dispersed_episode_replays_on_the_kept_model(tmp_path):
    """The compiled model kept (an initial-state key): the drawn scenario still gives it, and
    the episode re-simulates bit-exactly."""
    from tsrsim.analysis.replay import replay

    env = gymnasium.make("tsrsim/Capture-v0", duration=0.05, log_path=str(tmp_path / "ep{episode}.mcap"),
                         dispersions={SPIN: {"dist": "uniform", "low": 0.5, "high": 2.0},
                                      "tsr.initial.psi_dot_deg_s": {"dist": "normal", "mean": 5.0, "std": 1.0}}).unwrapped
    assert env._env.dispersions.model_keys == ()
    env.action_space.seed(0)
    for seed in (0, 1):
        env.reset(seed=seed)
        while not env.step(env.action_space.sample())[3]:
            pass
    env.close()
    for ep in (0, 1):
        rep = replay(tmp_path / f"ep{ep}.mcap", tolerance=0.0)
        assert rep["verified"] and not rep["model_differences"], rep["problems"]
