"""The command line end to end: run, summary, replay, validate, list; exit codes; crashes."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tsrsim.cli import main
from tsrsim.io.log import read_log

REPO = Path(__file__).resolve().parents[1]


def tsrsim(*args, timeout=120, **kw):
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, "-m", "tsrsim", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env, **kw)


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "detumble.mcap"
    assert main(["run", "detumble", "--duration", "1", "--out", str(out), "--quiet"]) == 0
    return out


def test_run_writes_a_reproducible_log(short_log):
    log = read_log(short_log)
    assert not log.truncated
    meta = log.metadata["tsrsim"]
    assert meta["scenario"] == "detumble" and meta["seed"] == "0" and meta["version.mujoco"]
    assert {"scenario.yaml", "model.xml", "model.mjb"} <= set(log.attachments)
    assert {"/dual_arm/state", "/dual_arm/command", "/dual_arm/momentum", "/tf", "/scene"} <= set(log.topics)
    assert log.topics["/tf"] == "foxglove.FrameTransforms"
    # One state message per control step (0.005 s) plus the final state.
    assert len(log.messages["/dual_arm/state"]) == 201
    t = [t_ns for t_ns, _ in log.messages["/dual_arm/state"]]
    assert t == sorted(t) and t[-1] == 1_000_000_000


def test_same_scenario_same_log_messages(short_log, tmp_path):
    again = tmp_path / "again.mcap"
    assert main(["run", "detumble", "--duration", "1", "--out", str(again), "--quiet"]) == 0
    a, b = read_log(short_log), read_log(again)
    assert a.messages == b.messages
    assert a.attachments == b.attachments


def test_a_compilation_is_announced_once_on_the_terminal_stream(tmp_path):
    """What `tsrsim run` writes to a terminal while numba compiles (a first run): one line for
    the process, however many kernels follow; nothing while nothing compiles."""
    import io

    import numba

    from tsrsim.cli import announce_compilation

    stream = io.StringIO()
    announce_compilation(stream)
    assert stream.getvalue() == ""

    @numba.njit  # (no cache: compiled here)
    def first(x):
        return x + 1.0

    @numba.njit
    def second(x):
        return first(x) * 2.0

    assert second(1.0) == 4.0
    lines = stream.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tsrsim: compiling the numba kernels")


def test_summary_json(short_log, capsys):
    assert main(["summary", str(short_log), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    for key in ("duration_s", "angular_momentum_initial", "angular_momentum_final", "linear_momentum_drift",
                "energy_drift_rel", "target_rate_initial", "target_rate_final", "base_attitude_error_final",
                "momentum_reduction", "base_attitude_error_max", "sliding_settle_time_s", "torque_peak",
                "torque_total_variation"):
        assert key in m, key
    assert m["duration_s"] == pytest.approx(1.0)
    assert m["target_rate_initial"] == pytest.approx(-0.175234, abs=1e-9)
    assert set(m["torque_peak"]) == {"base_torque", "tau_a1", "tau_a2", "tau_a3", "tau_b1", "tau_b2", "tau_b3"}


def test_replay_verify_is_exact(short_log, capsys):
    assert main(["replay", str(short_log), "--verify", "--json", "--tolerance", "0"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["max_abs_state_diff"] == 0.0
    assert rep["steps_compared"] == rep["steps_logged"] == 201


def test_validate_and_list(capsys):
    assert main(["validate", "detumble_case_e"]) == 0
    assert "valid" in capsys.readouterr().out
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("detumble", "detumble_case_a", "tde_asmc", "tde", "none", "dual_arm"):
        assert name in out
    assert main(["validate", "--keys"]) == 0
    assert "dual_arm.target.mass_kg" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, needle",
    [
        (["run", "nope.yaml"], "nope.yaml: file not found"),
        (["run", "detumble", "--controller", "pid"], "unknown controller 'pid'"),
        (["run", "detumble", "--set", "dual_arm.target.mass_kg=-1"], "dual_arm.target.mass_kg"),
        (["run", "detumble", "--set", "controller.params.bogus=1"], "'bogus'"),
        (["summary", "missing.mcap"], "missing.mcap"),
        (["validate", "detumble", "--set", "control.period_s=0.007"], "integer multiple"),
    ],
)
def test_bad_input_exit_2_one_line_no_traceback(tmp_path, args, needle):
    r = tsrsim(*args, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_corrupt_and_truncated_logs(tmp_path, short_log):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    r = tsrsim("summary", junk)
    assert r.returncode == 2 and "junk.mcap" in r.stderr and "Traceback" not in r.stderr
    small = tmp_path / "small.mcap"  # small chunks: a cut keeps some complete ones
    assert main(["run", "detumble", "--duration", "1", "--set", "log.chunk_size_bytes=4096", "--out", str(small),
                 "--quiet"]) == 0
    data = small.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    r = tsrsim("summary", cut, "--json")
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    assert m["truncated"] is True and 0 < m["duration_s"] < 1.0


def test_divergence_exits_1_and_finalises_the_log(tmp_path):
    out = tmp_path / "div.mcap"
    # gain_set "seed": the former name of "paper", still accepted on the command line
    r = tsrsim("run", "detumble", "--set", "controller.params.gain_set=seed", "--out", out, "--quiet")
    assert r.returncode == 1, r.stderr
    assert "simulation failed at t =" in r.stderr and "Traceback" not in r.stderr
    log = read_log(out)
    assert not log.truncated and len(log.messages["/dual_arm/state"]) > 10


def _start_long_run(tmp_path, **popen):
    out = tmp_path / "long.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    proc = subprocess.Popen([sys.executable, "-m", "tsrsim", "run", "detumble", "--duration", "3000",
                             "--out", str(out), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, **popen)
    partial = Path(str(out) + ".partial")  # the log while it is written (renamed when complete)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait until some chunks are on disk
        if partial.exists() and partial.stat().st_size > 600_000:
            return proc, out
        time.sleep(0.1)
    proc.kill()
    pytest.fail("the run did not start writing")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupt_finalises_the_log(tmp_path, sig):
    proc, out = _start_long_run(tmp_path)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    log = read_log(out)
    assert not log.truncated
    assert len(log.messages["/dual_arm/state"]) > 100


def test_kill_9_keeps_every_completed_chunk(tmp_path):
    """kill -9 of the run: the file has no summary, and tsrsim's reader returns every message
    of the completed chunks (one a simulated second; tests/test_log.py checks the second)."""
    proc, out = _start_long_run(tmp_path, start_new_session=True)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert not out.exists()  # a killed run's log stays under its temporary name, readable
    log = read_log(str(out) + ".partial")
    assert log.truncated
    t = [t_ns for t_ns, _ in log.messages["/dual_arm/state"]]
    assert len(t) > 100 and t == sorted(t)
    assert "scenario.yaml" in log.attachments  # written before the first chunk


def test_a_warning_is_one_line_without_source(tmp_path):
    """A controller warning at start (a T_d the torque limits cannot meet) reaches the user as
    one line naming the feasible T_d, not Python's two-line form quoting the source."""
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "tsrsim", "run", "detumble", "--duration", "0.05", "--quiet",
         "--set", "dual_arm.torque_limits.joint_N_m=2", "--out", str(tmp_path / "w.mcap")],
        capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    warned = [ln for ln in lines if ln.startswith("tsrsim: warning: ")]
    assert len(warned) == 1 and "feasible T_d" in warned[0], proc.stderr
    assert len(lines) == 1, proc.stderr  # nothing else: no source line, no traceback


def test_the_run_line_prints_a_real_time_factor_below_one_with_its_digits():
    """A 0.1 s run that takes 0.8 s printed '(0x real time)'; now two significant digits below
    10x, whole numbers from there."""
    from tsrsim.cli import _times

    assert [_times(f) for f in (0.125, 0.0123, 2.5, 9.96, 42.4, 343.2)] == ["0.12x", "0.012x", "2.5x", "10x", "42x",
                                                                          "343x"]
