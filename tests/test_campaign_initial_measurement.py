"""``ControllerContext.initial`` with sensor models on is the measured value the controller is
first given (docs/decisions/0355-initial-measurement-is-measured.md), and drawing it changes no
measurement of the run; with the models off it is the system's true measurement."""
from __future__ import annotations

import numpy as np
import pytest

import controllers
from tsrsim.core.loop import Simulation, recorded_measurements
from tsrsim.scenario import load_scenario

NOISY = {"duration_s": 0.05, "sensors.q.noise_std": 0.01, "sensors.qd.noise_std": 0.02,
         "sensors.qd.bias_sigma": 0.005, "sensors.q.delay_steps": 2, "seed": 7}


def _context_and_first(monkeypatch, overrides):
    seen = []
    make = controllers.make

    def recording_make(name, context):
        seen.append(context)
        return make(name, context)

    monkeypatch.setattr(controllers, "make", recording_make)
    result, measured = recorded_measurements(load_scenario("detumble", overrides))
    assert result.status == "completed" and len(seen) == 1
    return seen[0], measured


def test_initial_is_the_first_measurement_with_noise_bias_and_delay(monkeypatch):
    ctx, measured = _context_and_first(monkeypatch, NOISY)
    t0, first = measured[0]
    assert t0 == 0.0
    for name in ("q", "qd"):  # (qdd: None at t = 0 once the controller has said it needs none)
        np.testing.assert_array_equal(getattr(ctx.initial, name), getattr(first, name))
    # ... and it is not the truth (the noise is on), which the old context gave.
    truth = Simulation(load_scenario("detumble", NOISY)).system.measure(0.0)
    assert not np.array_equal(ctx.initial.q, truth.q) and not np.array_equal(ctx.initial.qd, truth.qd)
    assert np.max(np.abs(ctx.initial.q - truth.q)) < 6 * 0.01


def test_drawing_the_initial_sample_shifts_no_stream(monkeypatch):
    """The run's measurements are those of the error models started once at the run's start:
    the same models' measure, wrapped afresh, replays them exactly."""
    _, measured = _context_and_first(monkeypatch, NOISY)
    sim = Simulation(load_scenario("detumble", NOISY))
    measure, _ = sim.errors.wrap(lambda t: m_true[0], sim.system.apply)
    m_true = [sim.system.measure(0.0)]
    np.testing.assert_array_equal(measure(0.0).q, measured[0][1].q)
    # a second run of the same simulation object sees the same first measurement
    first_again = recorded_measurements(load_scenario("detumble", NOISY))[1][0][1]
    np.testing.assert_array_equal(first_again.qd, measured[0][1].qd)


@pytest.mark.parametrize("overrides", [{"duration_s": 0.05}])
def test_models_off_initial_is_the_truth(monkeypatch, overrides):
    ctx, measured = _context_and_first(monkeypatch, overrides)
    sim = Simulation(load_scenario("detumble", overrides))
    assert sim.errors is None
    truth = sim.system.measure(0.0)
    for name in ("q", "qd"):
        np.testing.assert_array_equal(getattr(ctx.initial, name), getattr(truth, name))
        np.testing.assert_array_equal(getattr(measured[0][1], name), getattr(truth, name))
