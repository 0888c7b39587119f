"""An environment's episode replays (issue 14): `tsrsim replay LOG --verify` re-simulates an
agent-only episode (controller ``agent``: no law to recompute its commands) and a residual one
(the law's command plus the agent's) from the commands the episode logged, bit-exactly
(tolerance 0), with the scenario's actuator models on the episode's own generator stream; a
copy of the log with one command changed fails the check.

The altered logs are rewritten record by record with the ``mcap`` library (tests/test_replay.py).
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

gymnasium = pytest.importorskip("gymnasium")
pytest.importorskip("dm_control")

import tsrsim.envs  # noqa: E402,F401 (registers the ids)
from test_replay import _perturb_state, rewrite  # noqa: E402
from tsrsim.analysis.replay import COMMAND_TOPIC, EPISODE_METADATA, replay  # noqa: E402
from tsrsim.cli import main  # noqa: E402
from tsrsim.io.log import read_log  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

# id -> (episode duration s, its state topic)
CASES = {"tsrsim/Detumble-v0": (0.3, "/dual_arm/state"), "tsrsim/Capture-v0": (0.3, "/tsr/state")}
# actuator models on: a dead zone, a lag and noise (a stream per episode)
ACTUATOR_MODELS = ["actuators.noise_std=0.05", "actuators.lag_s=0.02", "actuators.dead_zone=0.01"]


def _random_episodes(env_id, out: Path, *, episodes=2, residual=False, extra=()):
    """``episodes`` random-action episodes of ``env_id`` logged to out/ep{n}.mcap (the
    action space sampled, seeded); the logs' paths."""
    from tsrsim.envs import GYM_IDS

    duration, _ = CASES[env_id]
    base = [f"{k}={v}" for k, v in GYM_IDS[env_id][1].items()]  # (the id's limits, kept)
    env = gymnasium.make(env_id, duration=duration, residual=residual, overrides=base + list(extra),
                         log_path=str(out / "ep{episode}.mcap")).unwrapped
    env.action_space.seed(3)
    for ep in range(episodes):
        env.reset(seed=ep)
        done = False
        while not done:
            _, _, te, tr, _ = env.step(env.action_space.sample())
            done = te or tr
    env.close()
    return [out / f"ep{ep}.mcap" for ep in range(episodes)]


@pytest.fixture(scope="module", params=sorted(CASES))
def agent_logs(request, tmp_path_factory):
    return request.param, _random_episodes(request.param, tmp_path_factory.mktemp("agent"))


def test_agent_episode_log_says_it_is_one(agent_logs):
    env_id, logs = agent_logs
    for ep, path in enumerate(logs):
        log = read_log(path)
        assert log.metadata["tsrsim"]["controller"] == "agent"
        meta = log.metadata[EPISODE_METADATA]
        assert meta["mode"] == "agent" and meta["episode"] == str(ep)
        t, _ = log.columns(COMMAND_TOPIC, ["u"])
        assert len(t) == int(round(CASES[env_id][0] / float(log.metadata["tsrsim"]["control_dt_s"])))


def test_random_agent_episode_verifies_bit_exactly(agent_logs, capsys):
    _, logs = agent_logs
    for path in logs:
        rep = replay(path, tolerance=0.0)
        assert rep["verified"], rep["problems"]
        assert rep["max_abs_state_diff"] == 0.0 and rep["steps_compared"] == rep["steps_logged"] > 10
        assert main(["replay", str(path), "--verify", "--tolerance", "0"]) == 0
    capsys.readouterr()


def test_the_command_line_verifies_an_agent_episode(agent_logs):
    """The command as a user types it (a process of its own)."""
    _, logs = agent_logs
    r = subprocess.run([sys.executable, "-m", "tsrsim", "replay", str(logs[1]), "--verify"],
                       cwd=ROOT, env={**__import__("os").environ, "PYTHONPATH": str(ROOT)},
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


def test_a_changed_command_fails_verify(agent_logs, tmp_path, capsys):
    env_id, logs = agent_logs
    # the first component (a base torque; the reel tension) lowered: inside the limits or clipped
    # at the other one, the applied command changes either way
    bad = rewrite(logs[0], tmp_path / "bad.mcap", message=_perturb_state(COMMAND_TOPIC, "u.0", -1.0, step=10))
    rep = replay(bad, tolerance=0.0)
    assert not rep["verified"] and rep["max_abs_state_diff"] > 0.0
    assert rep["max_diff_t_s"] > 10 * 0.005 - 1e-12  # (after the changed step)
    assert main(["replay", str(bad), "--verify"]) != 0
    capsys.readouterr()
    # and the unchanged copy verifies (the rewriting itself changes nothing)
    same = rewrite(logs[0], tmp_path / "same.mcap")
    assert replay(same, tolerance=0.0)["verified"]


@pytest.mark.parametrize("env_id", sorted(CASES))
def test_residual_episode_with_a_nonzero_action_verifies(env_id, tmp_path):
    """The residual command (the law's plus the action) is what replays; recomputing the law
    alone (the replay of a run) would miss the action."""
    logs = _random_episodes(env_id, tmp_path, episodes=1, residual=True)
    log = read_log(logs[0])
    assert log.metadata[EPISODE_METADATA]["mode"] == "residual"
    assert log.metadata["tsrsim"]["controller"] not in ("agent", "none")
    rep = replay(logs[0], tolerance=0.0)
    assert rep["verified"] and rep["max_abs_state_diff"] == 0.0, rep["problems"]


@pytest.mark.parametrize("env_id", sorted(CASES))
def test_episode_with_actuator_models_verifies_on_its_own_stream(env_id, tmp_path):
    """Actuator noise, lag and dead zone: episode 1 draws from its own stream (not a run's 0);
    the replay starts the models on the logged episode's stream."""
    logs = _random_episodes(env_id, tmp_path, episodes=2, extra=ACTUATOR_MODELS)
    for path in logs:
        rep = replay(path, tolerance=0.0)
        assert rep["verified"] and rep["max_abs_state_diff"] == 0.0, (path, rep["problems"])
    # the stream matters: episode 1 replayed on episode 0's stream does not verify
    def as_episode_0(name, data):
        return {**data, "episode": "0"} if name == EPISODE_METADATA else data

    wrong = replay(_copy(logs[1], tmp_path / "wrong.mcap", metadata=as_episode_0), tolerance=0.0)
    assert not wrong["verified"] and wrong["max_abs_state_diff"] > 0.0


def _copy(src, dst, *, drop_topic=None, metadata=None):
    """Copy the MCAP ``src`` to ``dst`` without the channel ``drop_topic``, the metadata
    records changed by ``metadata(name, dict) -> dict``."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        atts = list(reader.iter_attachments())
        meta = list(reader.iter_metadata())
        recs = list(reader.iter_messages(log_time_order=False))
    with open(dst, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start()
        for m in meta:
            w.add_metadata(m.name, dict(m.metadata) if metadata is None else metadata(m.name, dict(m.metadata)))
        for a in atts:
            w.add_attachment(create_time=a.create_time, log_time=a.log_time, name=a.name,
                             media_type=a.media_type, data=a.data)
        sids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        cids = {cid: w.register_channel(c.topic, c.message_encoding, sids.get(c.schema_id, 0), dict(c.metadata))
                for cid, c in summary.channels.items() if c.topic != drop_topic}
        for _, ch, msg in recs:
            if ch.id in cids:
                w.add_message(cids[ch.id], msg.log_time, msg.data, msg.publish_time, msg.sequence)
        w.finish()
    return dst


def test_a_log_without_its_commands_is_one_clear_error(agent_logs, tmp_path):
    from tsrsim.errors import LogError

    _, logs = agent_logs
    with pytest.raises(LogError, match=COMMAND_TOPIC):
        replay(_copy(logs[0], tmp_path / "nocmd.mcap", drop_topic=COMMAND_TOPIC))
