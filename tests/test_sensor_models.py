"""Sensor and actuator error models (tsrsim/core/sensors.py, docs/model/sensors-and-actuators.md):
their statistics against closed forms on long samples, exact deterministic parts, seeds, the
default (off: nothing changes) and a run of each bundled system with the models on."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tsrsim.core.loop import Simulation, recorded_measurements
from tsrsim.core.sensors import ErrorModels, generator
from tsrsim.errors import ScenarioError
from tsrsim.io.log import read_log
from tsrsim.scenario import load_scenario
from tsrsim.scenario.schema import ActuatorModelConfig, SensorModelConfig

H = 0.005  # the detumble scenario's control period, s


@dataclasses.dataclass(frozen=True)
class Meas:
    t: float
    x: np.ndarray
    s: float
    names: tuple = ()


@pytest.fixture(scope="module")
def base():
    sc = load_scenario("detumble", {"duration_s": 0.1})
    assert sc.control.period_s == H
    return sc


def models(base, sensors=None, actuators=None, seed=0, n_act=4):
    sc = dataclasses.replace(base, seed=seed, sensors=sensors or {}, actuators=actuators or ActuatorModelConfig())
    return ErrorModels(sc, Meas(0.0, np.zeros(4), 0.0), n_act)


def sample(em, n, truth=lambda k: np.zeros(4), field="x"):
    """The measured ``field`` of ``n`` steps (rows) for the truth ``truth(k)``."""
    measure, _ = em.wrap(lambda t: Meas(t, truth(round(t / H)), 0.0), lambda u: u, dt_ns=5_000_000)
    return np.array([getattr(measure(k * H), field) for k in range(n)])


def test_white_noise_mean_and_variance(base):
    std = np.array([0.1, 0.5, 1.0, 2.0])
    n = 100_000
    y = sample(models(base, {"x": SensorModelConfig(noise_std=tuple(std))}), n)
    # mean within 4 standard errors; variance within 4 of its standard errors (sqrt(2/n) relative)
    assert np.all(np.abs(y.mean(0)) < 4 * std / math.sqrt(n))
    assert np.all(np.abs(y.var(0) / std**2 - 1) < 4 * math.sqrt(2 / n))
    # white: the lag-1 autocorrelation within 4/sqrt(n) of 0
    r1 = [np.corrcoef(y[:-1, i], y[1:, i])[0, 1] for i in range(4)]
    assert np.all(np.abs(r1) < 4 / math.sqrt(n))


def test_gauss_markov_variance_and_correlation_time(base):
    sigma, tau = 0.3, 20 * H  # a correlation time of 20 control periods
    n = 400_000
    y = sample(models(base, {"x": SensorModelConfig(bias_sigma=sigma, bias_tau_s=tau)}), n)
    phi = math.exp(-H / tau)
    # Stationary from the first sample: the variance is sigma^2 (the 4 components pooled; about
    # n (1 - phi) / (1 + phi) = 10^4 independent samples each: 2 % tolerance is > 4 standard errors).
    assert abs(y.var() / sigma**2 - 1) < 0.02

    def acf(lag):
        return np.mean([np.corrcoef(y[:-lag, i], y[lag:, i])[0, 1] for i in range(4)])

    assert abs(acf(1) - phi) < 0.005  # exp(-h / tau)
    assert abs(acf(20) - math.exp(-1)) < 0.03  # at the correlation time: 1/e
    # the correlation time estimated as -h / ln(rho_1): within 5 % of tau
    assert abs(-H / math.log(acf(1)) / tau - 1) < 0.05


def test_constant_bias_without_tau(base):
    y = sample(models(base, {"x": SensorModelConfig(bias_sigma=1.0)}), 1000)
    assert np.all(y == y[0]) and np.all(y[0] != 0)


def test_quantisation_error_bounded_and_uniform(base):
    q = 0.01
    n = 200_000
    truth = lambda k: np.array([k * 1.2345e-4, -k * 3.7e-5 + 0.3, 1e-3 * math.sin(k * 1e-3) * k, 0.123456])
    y = sample(models(base, {"x": SensorModelConfig(quantum=q)}), n, truth)
    x = np.array([truth(k) for k in range(n)])
    e = (y - x)[:, :3]  # (the 4th component is constant: one error value)
    assert np.all(np.abs(e) <= q / 2 * (1 + 1e-9))
    assert np.allclose(y / q, np.round(y / q), atol=1e-6)  # on the grid
    assert np.all(np.abs(e.var(0) / (q**2 / 12) - 1) < 0.02)  # uniform on [-q/2, q/2]: q^2 / 12
    assert np.all(np.abs(e.mean(0)) < 0.01 * q)


def test_delay_is_exactly_k_periods(base):
    truth = lambda k: np.full(4, float(k))
    for d in (0, 1, 3):
        y = sample(models(base, {"x": SensorModelConfig(delay_steps=d)}), 20, truth)
        assert np.array_equal(y[:, 0], np.maximum(np.arange(20) - d, 0).astype(float))


def test_scalar_field_and_per_component_lists(base):
    em = models(base, {"s": SensorModelConfig(quantum=0.5), "x": SensorModelConfig(noise_std=[0, 0, 0, 1.0])})
    measure, _ = em.wrap(lambda t: Meas(t, np.ones(4), 0.3), lambda u: u)
    m = measure(0.0)
    assert type(m.s) is float and m.s == 0.5
    assert np.array_equal(m.x[:3], np.ones(3)) and m.x[3] != 1.0
    with pytest.raises(ScenarioError, match=r"sensors\.x\.noise_std.*4 values"):
        models(base, {"x": SensorModelConfig(noise_std=(1.0, 2.0))})


def test_actuator_lag_step_response(base):
    T = 0.05
    em = models(base, actuators=ActuatorModelConfig(lag_s=T))
    _, apply = em.wrap(lambda t: None, lambda u: u)
    n = 200
    u = np.array([apply(np.ones(4))[0] for _ in range(n)])
    a = math.exp(-H / T)
    k = np.arange(n)
    # what acts in period k is the lag's mean over it: 1 - (T/h)(1 - a) a^k, so the impulse up
    # to t = k h is that of the continuous lag, the integral of 1 - exp(-t/T): t - T (1 - exp(-t/T))
    assert np.allclose(u, 1 - T / H * (1 - a) * a**k, rtol=0, atol=1e-14)
    t = (k + 1) * H
    assert np.allclose(np.cumsum(u) * H, t - T * (1 - np.exp(-t / T)), rtol=0, atol=1e-12)
    assert np.all(np.diff(u) > 0) and u[-1] < 1


def test_actuator_scale_and_dead_zone_exact(base):
    em = models(base, actuators=ActuatorModelConfig(dead_zone=1.0, scale_error=0.1))
    _, apply = em.wrap(lambda t: None, lambda u: u)
    assert np.array_equal(apply(np.array([-3.0, -0.5, 1.0, 2.0])), np.array([-2.0, 0.0, 0.0, 1.0]) * 1.1)


def test_actuator_noise_statistics(base):
    std = np.array([0.5, 1.0, 0.0, 3.0])
    em = models(base, actuators=ActuatorModelConfig(noise_std=tuple(std)))
    _, apply = em.wrap(lambda t: None, lambda u: u)
    n = 50_000
    u = np.array([apply(np.full(4, 2.0)) for _ in range(n)])
    assert np.all(np.abs(u.mean(0) - 2.0) <= 4 * std / math.sqrt(n))
    assert np.all(u[:, 2] == 2.0)
    keep = std > 0
    assert np.all(np.abs(u.var(0)[keep] / std[keep]**2 - 1) < 4 * math.sqrt(2 / n))


def test_determinism_and_independent_sources(base):
    cfg = {"x": SensorModelConfig(noise_std=1.0)}
    a = sample(models(base, cfg, seed=7), 50)
    assert np.array_equal(a, sample(models(base, cfg, seed=7), 50))
    assert not np.array_equal(a, sample(models(base, cfg, seed=8), 50))
    # a second source (another field, a bias of this one) leaves this noise stream alone
    more = {"x": SensorModelConfig(noise_std=1.0), "s": SensorModelConfig(noise_std=1.0)}
    assert np.array_equal(a, sample(models(base, more, seed=7), 50))
    # the stream is the documented one: SeedSequence(seed, spawn_key=(domain, crc32(source), 0))
    g = generator(7, "sensors.x.noise")
    assert np.array_equal(a, np.array([g.standard_normal(4) for _ in range(50)]))
    # a second wrap (a second run) starts the streams again
    em = models(base, cfg, seed=7)
    sample(em, 10)
    assert np.array_equal(a, sample(em, 50))


def test_unknown_field_is_one_line_error(base):
    sc = dataclasses.replace(base, sensors={"bogus": SensorModelConfig(noise_std=1.0)})
    with pytest.raises(ScenarioError) as exc:
        Simulation(sc)
    msg = str(exc.value)
    assert "sensors.bogus" in msg and "q, qd" in msg and "\n" not in msg


def test_keys_typed_and_validated():
    sc = load_scenario("detumble", ["sensors.q.noise_std=[0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]",
                                    "actuators.lag_s=0.01"])
    assert sc.sensors["q"].noise_std == (0.1,) * 7 and sc.actuators.lag_s == 0.01
    with pytest.raises(ScenarioError, match=r"sensors\.q\.noise_std.*>= 0"):
        load_scenario("detumble", ["sensors.q.noise_std=-1"])
    with pytest.raises(ScenarioError, match=r"sensors\.q\.nois.*unknown key"):
        load_scenario("detumble", ["sensors.q.nois=1"])
    with pytest.raises(ScenarioError, match=r"actuators\.scale_error"):
        load_scenario("detumble", ["actuators.scale_error=abc"])
    from tsrsim.scenario.schema import Scenario
    from tsrsim.scenario.typed import describe

    keys = [row[0] for row in describe(Scenario)]
    assert "sensors.<name>.bias_tau_s" in keys and "actuators.dead_zone" in keys


def test_off_by_default_changes_nothing(tmp_path):
    plain = load_scenario("detumble", {"duration_s": 0.2})
    given = load_scenario("detumble", {"duration_s": 0.2, "sensors": {}, "actuators": {}})
    assert plain == given and "sensors" not in plain.to_yaml() and "actuators" not in plain.to_yaml()
    assert Simulation(plain).errors is None
    r1 = Simulation(plain).run(tmp_path / "a.mcap", record_states=True)
    r2 = Simulation(given).run(tmp_path / "b.mcap", record_states=True)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    # the models present but zero: the wrapper passes the truth through (the same states)
    zero = load_scenario("detumble", {"duration_s": 0.2, "sensors": {"q": {"noise_std": 0.0}},
                                      "actuators": {"scale_error": 0.0, "lag_s": 0.0}})
    r3 = Simulation(zero).run(tmp_path / "c.mcap", record_states=True)
    assert np.array_equal(r1.states, r3.states) and np.array_equal(r1.states, r2.states)
    assert "/measurement" in read_log(str(tmp_path / "c.mcap")).topics
    assert "/measurement" not in read_log(str(tmp_path / "a.mcap")).topics


def _check_logged(path, field, expected_diff):
    """/measurement: measured - truth at each step k equals expected_diff(k)."""
    msgs = read_log(str(path)).load("/measurement")
    assert msgs[0][0] == 0 and msgs[1][0] > 0
    for k, (_, m) in enumerate(msgs):
        d = np.asarray(m["measured"][field]) - np.asarray(m["truth"][field])
        assert np.allclose(d, expected_diff(k, m), rtol=0, atol=1e-12), k
    return msgs


def test_dual_arm_run_with_sensors(tmp_path):
    std = 0.01
    sc = load_scenario("detumble", {"duration_s": 0.2, "seed": 3, "sensors": {"q": {"noise_std": std}},
                                    "actuators": {"noise_std": 0.05}})
    r = Simulation(sc).run(tmp_path / "d.mcap")
    assert r.status == "completed"
    g = generator(3, "sensors.q.noise")
    noise = [std * g.standard_normal(7) for _ in range(r.n_control_steps + 1)]
    _check_logged(tmp_path / "d.mcap", "q", lambda k, m: noise[k])
    # the controller saw the measured values (recorded at its input)
    _, seen = recorded_measurements(dataclasses.replace(sc, log=dataclasses.replace(sc.log, enabled=False)))
    msgs = read_log(str(tmp_path / "d.mcap")).load("/measurement")
    assert np.array_equal(seen[5][1].q, np.asarray(msgs[5][1]["measured"]["q"]))
    # and the plant differs from a run without the models
    clean = Simulation(load_scenario("detumble", {"duration_s": 0.2})).run(None, record_states=True)
    noisy = Simulation(sc).run(None, record_states=True)
    assert not np.array_equal(clean.states[-1], noisy.states[-1])


def test_tsr_run_with_sensors(tmp_path):
    sc = load_scenario("vbar_capture", {"duration_s": 0.1, "seed": 5, "sensors": {
        "xi": {"noise_std": [0.01, 0.001, 0.001]}, "psi_t": {"quantum": 0.01},
        "r_handle_O": {"delay_steps": 2}}, "actuators": {"dead_zone": 0.01}})
    r = Simulation(sc).run(tmp_path / "t.mcap")
    assert r.status == "completed"
    g = generator(5, "sensors.xi.noise")
    std = np.array([0.01, 0.001, 0.001])
    noise = [std * g.standard_normal(3) for _ in range(r.n_control_steps + 1)]
    msgs = _check_logged(tmp_path / "t.mcap", "xi", lambda k, m: noise[k])
    truth = [np.asarray(m["truth"]["r_handle_O"]) for _, m in msgs]
    for k, (_, m) in enumerate(msgs):
        assert np.array_equal(m["measured"]["r_handle_O"], truth[max(k - 2, 0)])
        assert abs(m["measured"]["psi_t"] - m["truth"]["psi_t"]) <= 0.005 + 1e-12


def test_environment_sees_the_models():
    from tsrsim.envs.core import build

    sc = load_scenario("detumble", {"duration_s": 0.05, "seed": 2, "sensors": {"q": {"delay_steps": 1}},
                                    "log": {"enabled": False}})
    runner = build(sc)
    ep = []
    for _ in range(2):
        runner.reset()
        first = runner.meas.q.copy()
        qs = []
        while not runner.done():
            runner.step(np.zeros(runner.n_u))
            qs.append(runner.meas.q.copy())
        ep.append(qs)
        # one period late: the first step's measurement is still the initial one
        assert np.array_equal(qs[0], first)
        assert not np.array_equal(qs[1], qs[0])
        truth = runner.system.measure(runner.t).q
        assert not np.array_equal(runner.meas.q, truth)
    runner.close()
    assert np.array_equal(ep[0], ep[1])  # (a delay draws nothing: the episodes agree)
