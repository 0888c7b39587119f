"""Signals and stalls (issue 12). SIGINT/SIGTERM/SIGHUP during a run and a hung disk are in
tests/test_log.py (exit 130, a complete file, Ctrl-C within ~1 s whatever the disk does);
here: interrupts during start-up, bursts of SIGTERM, and what a stalled writer reports."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from _hostile import ENV, assert_one_line, tsrsim_process
from tsrsim.io.log import read_log
from _stalled_disk import STALLED_RUN


@pytest.mark.parametrize("burst", [("SIGINT",), ("SIGTERM",) * 5, ("SIGHUP",)], ids=["ctrl_c", "sigterm_burst", "sighup"])
def test_an_interrupt_during_start_up_is_exit_130_one_line(tmp_path, burst):
    proc = tsrsim_process("run", "detumble", "--duration", "3000", "--out", tmp_path / "x.mcap", "--quiet")
    time.sleep(1.0)  # inside the imports and the model build (about 2 s on an idle machine)
    for name in burst:
        proc.send_signal(getattr(signal, name))
        time.sleep(0.01)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert_one_line(err)
    assert "interrupted" in err


def test_a_sigterm_burst_during_a_run_leaves_a_complete_file(tmp_path):
    out = tmp_path / "long.mcap"
    proc = tsrsim_process("run", "detumble", "--duration", "3000", "--out", out, "--quiet")
    partial = Path(str(out) + ".partial")
    deadline = time.monotonic() + 120
    while not (partial.exists() and partial.stat().st_size > 300_000) and time.monotonic() < deadline:
        time.sleep(0.05)
    for _ in range(10):
        proc.send_signal(signal.SIGTERM)
        time.sleep(0.005)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert not read_log(out).truncated


def test_a_stalled_writer_is_left_within_a_second_and_says_what_was_not_written(tmp_path):
    out = tmp_path / "s.mcap"
    out.write_bytes(b"previous")
    proc = subprocess.Popen([sys.executable, "-c", STALLED_RUN, str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)
    assert proc.stdout.readline().strip() == "stalled"
    time.sleep(1.0)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert time.monotonic() - t0 < 3.0
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "could not be completed" in err and ".partial" in err
    assert out.read_bytes() == b"previous"


def test_ctrl_c_inside_an_extension_import_is_exit_130_one_line(monkeypatch, capsys):
    """Ctrl-C while a C extension initialises (MuJoCo's, during start-up) surfaces as that
    module's ImportError caused by the KeyboardInterrupt: still exit 130 with one line."""
    import tsrsim.cli as cli

    def interrupted_import(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr(cli, "cmd_list", interrupted_import)
    assert cli.main(["list"]) == 130
    assert capsys.readouterr().err.strip() == "tsrsim: interrupted"


def test_ctrl_c_a_c_extension_turned_into_its_own_error_is_exit_130_one_line(monkeypatch, capsys):
    """Found by the CPU-time offsets under load: Ctrl-C inside a pybind11 call of MuJoCo's
    model editing (the KeyboardInterrupt raised while it converted an argument) came out as
    "incompatible function arguments", reported as a bad scenario key with exit 2. An error
    while the command has received an interrupt is reported as the interrupt."""
    import tsrsim.cli as cli
    from tsrsim.errors import ScenarioError

    def swallowing_extension(args):
        try:
            os.kill(os.getpid(), signal.SIGINT)  # (handled at once, by the command's handler)
        except KeyboardInterrupt:
            pass  # what pybind11 does with an error while it converts an argument
        raise ScenarioError("detumble", "controller.params", "incompatible function arguments")

    monkeypatch.setattr(cli, "cmd_list", swallowing_extension)
    assert cli.main(["list"]) == 130
    assert capsys.readouterr().err.strip() == "tsrsim: interrupted"
    def bad_key(args):
        raise ScenarioError("x", "y", "bad")

    monkeypatch.setattr(cli, "cmd_list", bad_key)
    assert cli.main(["list"]) == 2  # (no interrupt: the error as it is)
    assert capsys.readouterr().err.strip() == "tsrsim: x: key 'y': bad"


def test_an_import_error_not_caused_by_an_interrupt_is_not_hidden(monkeypatch):
    import tsrsim.cli as cli

    def broken(args):
        raise ImportError("no module named x")

    monkeypatch.setattr(cli, "cmd_list", broken)
    with pytest.raises(ImportError):
        cli.main(["list"])


# ------------------------------------------------ Ctrl-C at any moment (decision 0306)
def _readable_or_absent(out: Path) -> None:
    for p in (out, Path(str(out) + ".partial")):
        if p.exists():
            read_log(p)  # raises on a file that is not a log
    assert not Path(str(out) + ".lock").exists()


def test_ctrl_c_at_any_moment_of_a_run_is_exit_130_one_line_and_no_broken_file(tmp_path):
    """The command in this process, SIGINT sent at many CPU-time offsets (a SIGPROF timer whose
    handler sends it), dense around the log's creation: every interrupted command returns 130
    with one line, no exception escapes, any file left is a readable log, no lock is left."""
    import contextlib
    import ctypes
    import io

    import numpy as np

    import tsrsim.io.log as L
    from tsrsim.cli import main

    import tsrsim.cli as cli

    libc = ctypes.CDLL(None)
    out = tmp_path / "x.mcap"
    argv = ["run", "detumble", "--duration", "0.05", "--out", str(out), "--quiet"]
    fired, marks, active = [], {}, [False]

    def kick(signum, frame):
        if not active[0]:  # (the timer ran out after the command: a Ctrl-C of this test's own)
            return
        fired.append(1)
        libc.kill(os.getpid(), signal.SIGINT)  # (not os.kill: the handler must run in the command's code)

    real_main = cli._main

    def command(argv):
        active[0] = True
        try:
            return real_main(argv)
        finally:
            active[0] = False

    real_init = L.LogWriter.__init__

    def init(self, *a, **k):
        marks["writer"] = time.process_time() - marks["c0"]
        real_init(self, *a, **k)

    def once(delay):
        for p in (out, Path(str(out) + ".partial"), Path(str(out) + ".lock")):
            p.unlink(missing_ok=True)
        fired.clear()
        err = io.StringIO()
        marks["c0"] = time.process_time()
        if delay:
            signal.setitimer(signal.ITIMER_PROF, delay)
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                code = main(argv)
        finally:
            signal.setitimer(signal.ITIMER_PROF, 0)
        return code, err.getvalue(), bool(fired)

    previous = signal.signal(signal.SIGPROF, kick)
    L.LogWriter.__init__ = init
    cli._main = command
    try:
        assert once(0)[0] == 0  # (warm: the imports and compilations done)
        t_writers, totals = [], []
        for _ in range(4):  # (the offsets from the fastest of four: the runs that follow are as fast)
            assert once(0)[0] == 0
            t_writers.append(marks["writer"])
            totals.append(time.process_time() - marks["c0"])
        t_writer, total = min(t_writers), min(totals)
        delays = np.unique(np.round(np.r_[np.linspace(0.001, total, 30), np.linspace(t_writer - 0.01, t_writer + 0.03, 70)], 5))
        interrupted = 0
        t0 = time.monotonic()
        for delay in delays[delays > 0]:
            code, err, hit = once(float(delay))
            if not hit:
                continue
            interrupted += 1
            assert code == 130, (delay, err)
            assert_one_line(err)
            _readable_or_absent(out)
        assert time.monotonic() - t0 < 120
    finally:
        L.LogWriter.__init__ = real_init
        cli._main = real_main
        signal.signal(signal.SIGPROF, previous)
    assert interrupted >= 25  # (the timer fired inside the command that often: not vacuous)


def test_ctrl_c_at_wall_clock_offsets_of_start_up_is_exit_130(tmp_path):
    """The real command (python -m tsrsim): SIGINT at offsets through its start-up (imports,
    model, log creation), counted from the moment Python's own start-up is done (a Ctrl-C
    inside that is the interpreter's), four processes at a time."""
    delays = [0.02, 0.3, 0.6, 0.9, 1.1, 1.3, 1.5, 1.7, 1.9, 2.2, 2.6, 3.0]
    start = "import runpy, sys; print('up', flush=True); runpy.run_module('tsrsim', run_name='__main__', alter_sys=True)"
    for batch in range(0, len(delays), 4):
        procs = []
        for i, delay in enumerate(delays[batch:batch + 4]):
            out = tmp_path / f"w{batch + i}.mcap"
            proc = subprocess.Popen([sys.executable, "-c", start, "run", "detumble", "--duration", "0.5", "--out", str(out),
                                     "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
            assert proc.stdout.readline().strip() == "up"
            procs.append((delay, out, proc, time.monotonic()))
        for delay, out, proc, t_start in sorted(procs, key=lambda p: p[3] + p[0]):
            time.sleep(max(0.0, t_start + delay - time.monotonic()))
            proc.send_signal(signal.SIGINT)
        for delay, out, proc, _ in procs:
            _, err = proc.communicate(timeout=120)
            if proc.returncode == 0:  # (finished before the signal: a complete log)
                assert not read_log(out).truncated
                continue
            assert proc.returncode == 130, (delay, err)
            assert_one_line(err)
            _readable_or_absent(out)


def _stalled(out, *extra, **popen):
    proc = subprocess.Popen([sys.executable, "-c", STALLED_RUN, str(out), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, **popen)
    assert proc.stdout.readline().strip() == "stalled"
    return proc


def test_a_stalled_writer_with_sigint_ignored_by_the_parent(tmp_path):
    """SIGINT ignored by the parent (``cmd &``, a supervisor): it stays ignored, as asked (the
    writer does not take it over); SIGTERM still ends the stalled run within a second or so,
    exit 130, one line."""
    proc = _stalled(tmp_path / "s.mcap", preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        time.sleep(1.5)
        assert proc.poll() is None  # ignored
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert time.monotonic() - t0 < 3.0
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "could not be completed" in err and ".partial" in err


def test_a_stalled_writer_whose_signal_handler_does_not_stop_the_run(tmp_path):
    """A host's SIGINT handler that returns: the writer gives the log up (the disk hangs), the
    run's next write says so in one line, exit 1, not the traceback of a closed writer."""
    out = tmp_path / "s.mcap"
    proc = _stalled(out, "noop")
    try:
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 1, err
    assert_one_line(err)
    assert "disk stopped accepting writes" in err and f"{out}.partial" in err


def test_ctrl_c_inside_a_nested_c_extension_import_is_exit_130(monkeypatch, capsys):
    """Ctrl-C while MuJoCo initialises its C module: the KeyboardInterrupt causes the module's
    ImportError, which causes mujoco's own ("initialization failed" twice): one line, exit 130."""
    import tsrsim.cli as cli

    def interrupted_import(args, sc):
        try:
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as ki:
                raise ImportError("initialization failed") from ki
        except ImportError as inner:
            raise ImportError("initialization failed") from inner

    monkeypatch.setattr(cli, "_simulation", interrupted_import)
    assert cli.main(["run", "detumble", "--duration", "0.1", "--quiet"]) == 130
    err = capsys.readouterr().err
    assert err.strip() == "tsrsim: interrupted"


# ------------------------------------------------ Ctrl-C while a log is closed (decision 0417)
def _open_writer(path):
    from tsrsim.io.log import LogWriter

    w = LogWriter(path)
    w.add_metadata("m", {"a": "b"})  # (the first block: the creation's hold ends here)
    ch = w.channel("/x", "json", {"type": "object"})
    w.write(ch, 0, {"v": 1})
    return w


def test_a_signal_met_in_a_closing_function_is_held_and_the_log_completes(tmp_path):
    """What the CPU-time offsets found (CI, under load): a SIGINT that Python handles at the
    first instruction of LogWriter.close (or of the loop's end of a run), before any flag
    can be set, raised there and left the .partial without its footer. The writer's handler,
    met in a frame of a `closing` function, holds it; the close drops it (the command exits
    130 through DROPPED_SIGNALS) and the log is complete."""
    import tsrsim.io.log as L
    from tsrsim.io.closing import closing

    out = tmp_path / "x.mcap"
    w = _open_writer(out)
    dropped = len(L.DROPPED_SIGNALS)

    @closing
    def end_of_run(writer):
        writer._on_signal(signal.SIGINT, sys._getframe())  # as Python would at this frame's entry
        writer.close()

    end_of_run(w)
    assert len(L.DROPPED_SIGNALS) == dropped + 1
    assert out.exists() and not Path(str(out) + ".partial").exists()
    log = read_log(out)
    assert not log.truncated and log.load("/x") == [(0, {"v": 1})] and log.metadata["m"] == {"a": "b"}


def test_a_signal_met_outside_a_closing_function_still_interrupts(tmp_path):
    """The control case: between writer blocks and outside any closing function the
    writer's handler raises at once (Ctrl-C stops a run whose controller never returns)."""
    out = tmp_path / "x.mcap"
    w = _open_writer(out)
    try:
        with pytest.raises(KeyboardInterrupt):
            w._on_signal(signal.SIGINT, sys._getframe())
    finally:
        w.close()
    assert not read_log(out).truncated


_AT_IMPORT = """
import importlib.abc, importlib.metadata, runpy, signal, sys
target, package, how = sys.argv.pop(1), sys.argv.pop(1), sys.argv.pop(1)
class AtImport(importlib.abc.MetaPathFinder):  # Ctrl-C at the first import of `target`
    def find_spec(self, name, path, target_=None):
        if name == target:
            sys.meta_path.remove(self)
            spec = getattr(sys.modules.get(package), "__spec__", None)
            inside = package == "-" or getattr(spec, "_initializing", False)  # (- : no package to be inside)
            print(f"inside {package}" if inside else "elsewhere", flush=True)
            signal.raise_signal(signal.SIGINT)
        return None
sys.meta_path.insert(0, AtImport())
if how == "script":  # as the installed console script does
    (entry,) = importlib.metadata.entry_points(group="console_scripts", name="tsrsim")
    sys.exit(entry.load()())
runpy.run_module("tsrsim", run_name="__main__", alter_sys=True)
"""


@pytest.mark.parametrize("target, package, how", [("uuid", "orjson", "-m"), ("numba._devicearray", "numba", "-m"),
                                                  ("tsrsim.cli", "-", "script")],
                         ids=["orjson_segfault", "numba_traceback", "console_script"])
def test_ctrl_c_inside_an_extensions_init_is_exit_130_one_line(tmp_path, target, package, how):
    """Ctrl-C at imports that were not exit 130 with one line: orjson's init imports uuid
    (datetime, dataclasses, json: imported before by then) and uses the result unchecked, a
    SIGSEGV (exit -11, nothing on stderr; found by the offset test below in CI); numba's
    _dispatcher init printed a traceback; the console script imported tsrsim.cli outside any
    handler. Fixed by importing orjson and numba with interrupts held (tsrsim.io.held) and the
    script's entry point tsrsim.__main__:main (docs/decisions/0419-...)."""
    proc = subprocess.run([sys.executable, "-c", _AT_IMPORT, target, package, how, "run", "detumble", "--duration",
                           "0.5", "--out", str(tmp_path / "x.mcap"), "--quiet"], capture_output=True, text=True,
                          env=ENV, timeout=120)
    assert proc.stdout.splitlines()[:1] == [f"inside {package}"], proc.stdout  # (the case is the one meant)
    assert proc.returncode == 130, (proc.returncode, proc.stderr)
    assert_one_line(proc.stderr)


def test_signals_held_delivers_each_held_signal_once_at_the_end_of_the_block():
    from tsrsim.io.held import signals_held

    seen = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    try:
        after = []
        with pytest.raises(KeyboardInterrupt):
            with signals_held():
                signal.raise_signal(signal.SIGINT)
                signal.raise_signal(signal.SIGTERM)
                signal.raise_signal(signal.SIGTERM)
                for _ in range(1000):  # (bytecode, where a pending signal would be handled)
                    after.append(None)
                assert seen == []
        assert len(after) == 1000  # the block ran to its end
        assert seen == [signal.SIGTERM]  # delivered after the block, once
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers put back
        assert signal.getsignal(signal.SIGTERM) is not previous
        with pytest.raises(KeyboardInterrupt):  # and outside a block a signal is raised at once
            signal.raise_signal(signal.SIGINT)
            after.append(None)
        assert len(after) == 1000
    finally:
        signal.signal(signal.SIGTERM, previous)
