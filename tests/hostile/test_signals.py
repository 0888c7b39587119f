"""Signals and stalls (issue 12). SIGINT/SIGTERM/SIGHUP during a run and a hung disk are in
tests/test_log.py (exit 130, a complete file, Ctrl-C within ~1 s whatever the disk does);
here: interrupts during start-up, bursts of SIGTERM, and what a stalled writer reports."""
from __future__ import annotations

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


def test_an_import_error_not_caused_by_an_interrupt_is_not_hidden(monkeypatch):
    import tsrsim.cli as cli

    def broken(args):
        raise ImportError("no module named x")

    monkeypatch.setattr(cli, "cmd_list", broken)
    with pytest.raises(ImportError):
        cli.main(["list"])
