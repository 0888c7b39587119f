"""One implementation of the control step (issue 11, issue 14): ``Simulation.run`` is
``Simulation.start`` + ``Run.step`` + ``Run.finish``, and the environments drive that same Run.
An environment episode therefore writes the log ``tsrsim run`` writes, message for message
(every channel, every time stamp, every byte of every message) and metadata for metadata, in
residual mode with a zero action against the bundled law's run and with a zero agent action
against the ``none`` controller (whose logs differ only in the controller's name); beside them an
episode's log has only its commands for replay (the ``episode`` metadata and ``/episode/command``,
record 0415)."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("dm_control")
from mcap.reader import make_reader  # noqa: E402

import tsrsim.envs as envs  # noqa: E402
from tsrsim.analysis.replay import COMMAND_TOPIC, EPISODE_METADATA  # noqa: E402
from tsrsim.core.loop import Run, Simulation  # noqa: E402
from tsrsim.scenario import load_scenario  # noqa: E402


def _episode(env, action) -> list:
    """Step a dm_env with a constant action to its end; the states after reset and each step."""
    ts = env.reset()
    states = [env.runner.system.state_vector()]
    while not ts.last():
        ts = env.step(action)
        states.append(env.runner.system.state_vector())
    return states


def _messages(path) -> list:
    """Every message but an episode's commands (which a run does not have)."""
    with open(path, "rb") as f:
        return [(ch.topic, msg.log_time, msg.publish_time, msg.data) for _, ch, msg in make_reader(f).iter_messages()
                if ch.topic != COMMAND_TOPIC]


def _metadata(path) -> dict:
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata() if m.name != EPISODE_METADATA}


def _attachments(path) -> list:
    with open(path, "rb") as f:
        return [(a.name, a.media_type, a.data) for a in make_reader(f).iter_attachments()]


@pytest.mark.parametrize("name, duration", [("detumble", 0.3), ("vbar_capture", 0.2)])
def test_zero_residual_episode_log_is_the_bundled_runs(tmp_path, name, duration):
    env = envs.make_dm_env(name, duration=duration, residual=True, log_path=str(tmp_path / "ep{episode}.mcap"))
    _episode(env, np.zeros(env.runner.n_u))
    env.close()
    run = Simulation(load_scenario(name, duration=duration)).run(tmp_path / "run.mcap")
    assert run.status == "completed"
    ep, ref = tmp_path / "ep0.mcap", tmp_path / "run.mcap"
    assert _messages(ep) == _messages(ref) and len(_messages(ref)) > 40
    assert _metadata(ep) == _metadata(ref) and _attachments(ep) == _attachments(ref)
    with open(ep, "rb") as f:  # (and its commands: the bundled law's, with a zero action added)
        assert sum(ch.topic == COMMAND_TOPIC for _, ch, _ in make_reader(f).iter_messages()) == run.n_control_steps


def test_zero_agent_episode_equals_the_none_controller_run_in_states_and_log(tmp_path):
    name, duration = "detumble", 0.3
    env = envs.make_dm_env(name, duration=duration, log_path=str(tmp_path / "ep{episode}.mcap"))
    states = _episode(env, np.zeros(env.runner.n_u))
    env.close()
    run = Simulation(load_scenario(name, controller="none", duration=duration)).run(
        tmp_path / "run.mcap", record_states=True)
    np.testing.assert_array_equal(np.array(states), run.states)
    ep, ref = tmp_path / "ep0.mcap", tmp_path / "run.mcap"
    assert _messages(ep) == _messages(ref) and len(_messages(ref)) > 60
    meta_ep, meta_ref = _metadata(ep), _metadata(ref)
    assert (meta_ep["tsrsim"].pop("controller"), meta_ref["tsrsim"].pop("controller")) == ("agent", "none")
    assert meta_ep == meta_ref


def test_run_is_start_steps_finish(tmp_path):
    """Driving the Run by hand, as an environment does, gives run()'s log and states."""
    sc = load_scenario("detumble", duration=0.2)
    ref = Simulation(sc).run(tmp_path / "a.mcap", record_states=True)
    run = Simulation(sc).start(tmp_path / "b.mcap", record_states=True)
    assert isinstance(run, Run) and run.status is None and run.n_steps == ref.n_control_steps
    while run.k < run.n_steps:
        assert run.step()
    summary = run.finish()
    assert run.status == "completed" and summary == ref.summary
    np.testing.assert_array_equal(np.array(run.states), ref.states)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_a_stopped_step_ends_the_run_as_run_does(tmp_path):
    """A NaN command stops the Run at that step with the loop's error; finish() closes the
    log with status "diverged", as run() does for a controller's NaN."""
    sc = load_scenario("detumble", duration=0.2)
    run = Simulation(sc).start(tmp_path / "b.mcap")
    assert run.step(np.zeros(7))
    assert not run.step(np.full(7, np.nan))
    assert run.k == 1 and run.status == "diverged"
    assert "command u.base_torque = nan N m is not finite" in str(run.error)
    run.finish()
    assert _metadata(tmp_path / "b.mcap")["tsrsim_run_end"] == {"status": "diverged"}
    assert run.finish() is run.summary  # (once)


def test_each_environment_has_its_own_observation_layout():
    """A residual detumble on TDE-ASMC (exact accelerations) observes qdd; an agent detumble in
    the same process does not (its measurement has none), whichever was made first."""
    residual = envs.make_dm_env("detumble", ["controller.params.acceleration=exact"], duration=0.02, residual=True)
    agent = envs.make_dm_env("detumble", duration=0.02)
    for env, keys in ((residual, {"q", "qd", "qdd"}), (agent, {"q", "qd"})):
        ts = env.reset()
        assert set(ts.observation) == set(env.observation_spec()) == keys
        ts = env.step(np.zeros(7))
        assert all(ts.observation[k].shape == (7,) and np.isfinite(ts.observation[k]).all() for k in keys)
        env.close()


def test_a_stopped_run_steps_no_more(tmp_path):
    run = Simulation(load_scenario("detumble", duration=0.2)).start(None)
    assert not run.step(np.full(7, np.inf))
    state = run.system.state_vector().copy()
    assert not run.step(np.zeros(7)) and run.k == 0
    np.testing.assert_array_equal(run.system.state_vector(), state)
    run.finish()
    assert run.status == "diverged"
