"""A controller step that never returns is interrupted by the watchdog (issue 14;
docs/decisions/0305-controller-watchdog.md): the ControllerError's one line (name, time,
"did not return within N s"), exit 1, the log complete up to the step that hung."""
from __future__ import annotations

import os
import threading
import time

import pytest

from _hostile import ENV, assert_one_line, tsrsim_process
from tsrsim.core.loop import Simulation
from tsrsim.core.watchdog import ENV_TIMEOUT, Watchdog
from tsrsim.io.log import read_log
from tsrsim.scenario import load_scenario

HANG = '''
import time
import numpy as np

class _Base:
    def __init__(self, context):
        self.n = len(context.actuator_names)
    def reset(self):
        pass
    def state(self):
        return {}

class Forever(_Base):
    def step(self, t, m):
        if t >= 0.1 - 1e-12:
            while True:
                pass
        return np.zeros(self.n)

class Sleeps(_Base):
    def step(self, t, m):
        if t >= 0.1 - 1e-12:
            time.sleep(1e9)
        return np.zeros(self.n)

class Swallows(_Base):  # a law's own "except Exception" does not keep it running
    def step(self, t, m):
        if t >= 0.1 - 1e-12:
            while True:
                try:
                    time.sleep(1e9)
                except Exception:
                    pass
        return np.zeros(self.n)
'''


@pytest.fixture
def hang(tmp_path):
    path = tmp_path / "hang.py"
    path.write_text(HANG)
    return path


@pytest.mark.parametrize("law", ["Forever", "Sleeps", "Swallows"])
def test_a_step_that_never_returns_is_interrupted_exit_1_one_line(tmp_path, hang, law):
    out = tmp_path / "h.mcap"
    ref = f"{hang}:{law}"
    t0 = time.monotonic()
    proc = tsrsim_process("run", "detumble", "--controller", ref, "--duration", "1", "--out", out, "--quiet",
                          env={**ENV, ENV_TIMEOUT: "0.5"})
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 1, err
    assert_one_line(err)
    assert ref in err and "t = 0.1 s" in err and "did not return within 0.5 s" in err, err
    log = read_log(out)
    assert not log.truncated
    t, _ = log.series("/dual_arm/state", "q.a1")
    assert t[-1] == pytest.approx(0.1, abs=1e-9) and len(t) == 21  # steps 0..19, the state at 0.1 s
    assert time.monotonic() - t0 < 60


def test_a_run_in_another_thread_is_interrupted_too(hang):
    sc = load_scenario("detumble", controller=f"{hang}:Forever", duration=1.0)
    sim = Simulation(sc)
    results = []
    worker = threading.Thread(target=lambda: results.append(sim.run(None, controller_timeout_s=0.3)), daemon=True)
    worker.start()
    worker.join(timeout=60)
    assert not worker.is_alive()
    (res,) = results
    assert res.status == "failed" and "did not return within 0.3 s" in str(res.error)
    assert res.t_end == pytest.approx(0.1)


def test_a_bad_limit_in_the_environment_is_one_line_exit_2(tmp_path):
    proc = tsrsim_process("run", "detumble", "--duration", "0.1", "--out", tmp_path / "x.mcap", "--quiet",
                          env={**ENV, ENV_TIMEOUT: "soon"})
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err
    assert_one_line(err)
    assert ENV_TIMEOUT in err


def test_no_limit_no_thread_and_the_handler_is_put_back():
    import signal

    before = threading.active_count(), signal.getsignal(signal.SIGALRM)
    with Watchdog(None) as watch:
        assert threading.active_count() == before[0]
        watch.slot[0] = time.perf_counter()
    with Watchdog(5.0):
        assert threading.active_count() == before[0] + 1
    assert (threading.active_count(), signal.getsignal(signal.SIGALRM)) == before
