"""Files written: never clobbered, never escaping (issue 12, docs/decisions/0301).

A log goes to ``<target>.partial`` and is renamed over ``<target>`` when complete; a second
run on the same target is refused (``<target>.lock`` names the holder); paths from scenario
files stay under ``runs/``; a symbolic link, a directory, a device or an input of the run is
never written; a bad ``--out`` is one line and exit 2; a full disk is exit 1 and says so."""
from __future__ import annotations

import errno
import hashlib
import os
import signal
import time
from pathlib import Path

import pytest

from _hostile import REPO, assert_one_line, tsrsim_process
from tsrsim.errors import OutputError
from tsrsim.io.log import LogWriter, read_log


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# ------------------------------------------------------------------ tmp + rename, lock
def test_a_killed_run_leaves_the_previous_log_intact_and_its_own_partial_readable(tmp_path, real_logs):
    out = tmp_path / "run.mcap"
    out.write_bytes(real_logs["detumble"].read_bytes())
    before = _digest(out)
    proc = tsrsim_process("run", "detumble", "--duration", "3000", "--out", out, "--quiet")
    partial = Path(str(out) + ".partial")
    deadline = time.monotonic() + 120
    while not (partial.exists() and partial.stat().st_size > 300_000) and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert _digest(out) == before  # the previous complete log survives
    log = read_log(partial)  # the killed run's partial file reads up to its last chunk
    assert log.truncated and log.count("/dual_arm/state") > 100


def test_a_complete_run_replaces_the_previous_log(tmp_path, cli):
    out = tmp_path / "run.mcap"
    out.write_bytes(b"an older file")
    code, _, err = cli("run", "detumble", "--duration", "0.05", "--out", out, "--quiet")
    assert code == 0, err
    assert not read_log(out).truncated
    assert not Path(str(out) + ".partial").exists() and not Path(str(out) + ".lock").exists()


def test_a_second_run_on_the_same_out_is_refused_naming_the_first(tmp_path, cli):
    out = tmp_path / "run.mcap"
    holder = LogWriter(out)  # the first run, still writing
    try:
        code, _, err = cli("run", "detumble", "--duration", "0.05", "--out", out, "--quiet")
        assert code == 2
        assert_one_line(err)
        assert "being written by another run" in err and f"pid {os.getpid()}" in err
        with pytest.raises(OutputError, match="another run"):
            LogWriter(out)
    finally:
        holder.close()
    assert not read_log(out).truncated  # the first run's file is whole


def test_without_fcntl_the_lock_is_msvcrts_and_still_refuses_a_second_writer(tmp_path, monkeypatch):
    """Where there is no ``fcntl`` (Windows) the writer locks with ``msvcrt.locking``: here an
    msvcrt that locks with flock underneath stands in for Windows' (not on this machine)."""
    import fcntl
    import sys
    import types

    calls = []

    def locking(fd, mode, nbytes):
        calls.append((mode, nbytes, os.lseek(fd, 0, os.SEEK_CUR)))
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)

    monkeypatch.setitem(sys.modules, "fcntl", None)  # import fcntl: ImportError
    monkeypatch.setitem(sys.modules, "msvcrt", types.SimpleNamespace(LK_NBLCK=2, locking=locking))
    out = tmp_path / "run.mcap"
    first = LogWriter(out)
    try:
        with pytest.raises(OutputError, match=f"being written by another run \\(pid {os.getpid()}"):
            LogWriter(out)
    finally:
        first.close()
    assert calls == [(2, 1, 0), (2, 1, 0)]  # a non-blocking lock of the first byte, each writer
    with LogWriter(out):  # released with the first writer
        pass
    assert not read_log(out).truncated and not Path(str(out) + ".lock").exists()


def test_a_stale_lock_of_a_killed_run_does_not_block(tmp_path):
    out = tmp_path / "run.mcap"
    Path(str(out) + ".lock").write_text("pid 999999: tsrsim run (killed)\n")  # no flock held
    Path(str(out) + ".partial").write_bytes(b"half a log")
    with pytest.warns(UserWarning, match="partial log an earlier run"), LogWriter(out):
        pass
    assert not read_log(out).truncated


# ------------------------------------------------------------------ bad --out
def _bad_outs(tmp_path: Path) -> dict[str, Path]:
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("x")
    (tmp_path / "victim.txt").write_text("precious")
    (tmp_path / "link.mcap").symlink_to(tmp_path / "victim.txt")
    return {"dev_full": Path("/dev/full"), "proc": Path("/proc/x.mcap"), "directory": tmp_path / "adir",
            "parent_is_a_file": tmp_path / "afile" / "x.mcap", "300_chars": tmp_path / ("n" * 300),
            "symlink": tmp_path / "link.mcap"}


@pytest.mark.parametrize("case", ["dev_full", "proc", "directory", "parent_is_a_file", "300_chars", "symlink"])
def test_bad_out_paths_are_one_line_exit_2(tmp_path, cli, case):
    out = _bad_outs(tmp_path)[case]
    code, _, err = cli("run", "detumble", "--duration", "0.05", "--out", out, "--quiet")
    assert code == 2
    assert_one_line(err)
    assert (tmp_path / "victim.txt").read_text() == "precious"


def test_the_input_scenario_is_never_an_output(tmp_path, cli):
    base = tmp_path / "base.yaml"
    base.write_text("extends: " + str(Path(__file__).parents[2] / "scenarios" / "detumble.yaml") + "\n")
    child = tmp_path / "child.yaml"
    child.write_text("extends: base.yaml\nduration_s: 0.05\n")
    for target in (child, base):
        before = target.read_text()
        code, _, err = cli("run", child, "--out", target, "--quiet")
        assert code == 2 and "is an input of this run" in err
        assert_one_line(err)
        assert target.read_text() == before


# ------------------------------------------------------------------ paths from scenario files
@pytest.mark.parametrize("override", ["log.path=../escape.mcap", "log.path=/tmp/escape.mcap", "name=../x",
                                      "log.path=sub/../../escape.mcap"])
def test_scenario_paths_stay_under_runs(tmp_path, cli, monkeypatch, override):
    monkeypatch.chdir(tmp_path)
    code, _, err = cli("run", "detumble", "--duration", "0.05", "--quiet", "--set", override)
    assert code == 2
    assert_one_line(err)
    assert not list(tmp_path.rglob("*.mcap")) and not Path("/tmp/escape.mcap").exists()


def test_a_symlink_under_runs_is_not_followed(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs").mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (tmp_path / "runs" / "x.mcap").symlink_to(victim)
    code, _, err = cli("run", "detumble", "--duration", "0.05", "--quiet", "--set", "log.path=x.mcap")
    assert code == 2
    assert_one_line(err)
    assert victim.read_text() == "precious"


def test_a_scenario_log_path_inside_runs_is_written_there(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = cli("run", "detumble", "--duration", "0.05", "--quiet", "--set", "log.path=sub/x.mcap")
    assert code == 0, err
    assert not read_log(tmp_path / "runs" / "sub" / "x.mcap").truncated


# ------------------------------------------------------------------ disk full, read-only
def test_disk_full_is_exit_1_says_so_and_keeps_what_fitted(tmp_path, cli, monkeypatch):
    import tsrsim.io.log as L

    out = tmp_path / "full.mcap"
    out.write_bytes(b"the previous log")
    real, written = L._write, [0]

    def write(f, data):  # a disk with room for about 300 kB
        if written[0] + len(data) > 300_000:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        written[0] += len(data)
        real(f, data)

    monkeypatch.setattr(L, "_write", write)
    code, _, err = cli("run", "detumble", "--duration", "30", "--out", out, "--quiet")
    assert code == 1, err
    assert_one_line(err)
    assert "disk full" in err
    assert out.read_bytes() == b"the previous log"
    partial = read_log(str(out) + ".partial")  # every chunk that fitted
    assert partial.truncated and partial.count("/dual_arm/state") > 0


def test_an_output_folder_the_os_refuses_is_one_line_exit_2(cli):
    code, _, err = cli("compare", "detumble", "--duration", "0.05", "--controller", "tde,tde_asmc",
                       "--out-dir", "/proc/self/no/such/dir", "--no-plot")
    assert code == 2
    assert_one_line(err)


# ------------------------------------------------------------------ render --out, run --video
@pytest.mark.parametrize("target", ["the_log", "symlink_to_file", "symlink_to_dir"])
def test_render_out_never_over_its_log_nor_through_a_symlink(tmp_path, cli, real_logs, target):
    log = tmp_path / "in.mcap"
    log.write_bytes(real_logs["detumble"].read_bytes())
    other = tmp_path / "other.mp4"
    other.write_bytes(b"keep me")
    frames = tmp_path / "frames"
    frames.mkdir()
    if target == "the_log":
        out = log
    else:
        out = tmp_path / ("link.mp4" if target == "symlink_to_file" else "link_frames")
        out.symlink_to(other if target == "symlink_to_file" else frames)
    before = _digest(log)
    code, _, err = cli("render", log, "--out", out, "--from", "0", "--to", "0.1")
    assert code == 2, err
    assert_one_line(err)
    assert str(out) in err and ("input" in err or "symbolic link" in err), err
    assert _digest(log) == before and other.read_bytes() == b"keep me" and not any(frames.iterdir())


def test_run_video_never_over_the_runs_log_or_its_scenario(tmp_path, cli):
    scenario = tmp_path / "s.yaml"
    scenario.write_text(f"extends: {REPO / 'scenarios' / 'detumble.yaml'}\nduration_s: 0.1\n")
    before = scenario.read_bytes()
    for video in (scenario, tmp_path / "x.mcap"):
        code, _, err = cli("run", scenario, "--out", tmp_path / "x.mcap", "--video", video, "--quiet")
        assert code == 2, err
        assert_one_line(err)
        assert "--video" in err or "input of this run" in err, err
    assert scenario.read_bytes() == before


def _read_only_run(tmp_path, argv_of):
    """Run ``python -m tsrsim argv_of(dir)`` with ``dir`` on a really read-only file system: a
    tmpfs remounted read-only in a user and mount namespace of its own (``unshare``: root cannot
    write there either, unlike a chmod 0555 folder). Where namespaces are not allowed: a 0555
    folder for a user other than root, or /sys (refused to root too). Returns (code, err, how)."""
    import shlex
    import shutil
    import subprocess
    import sys

    from _hostile import ENV, REPO

    mnt = tmp_path / "mnt"
    mnt.mkdir()
    probe = subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "true"], capture_output=True) \
        if shutil.which("unshare") else None
    if probe is not None and probe.returncode == 0:
        cmd = " ".join(shlex.quote(a) for a in [sys.executable, "-m", "tsrsim", *map(str, argv_of(mnt))])
        script = (f"mount -t tmpfs none {shlex.quote(str(mnt))} && mkdir {shlex.quote(str(mnt / 'existing'))} && "
                  f"mount -o remount,ro {shlex.quote(str(mnt))} && exec {cmd}")
        proc = subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "sh", "-c", script],
                              capture_output=True, text=True, env=ENV, cwd=REPO, timeout=300)
        return proc.returncode, proc.stderr, "read-only mount"
    if os.geteuid() != 0:
        (mnt / "existing").mkdir()
        mnt.chmod(0o555)
        (mnt / "existing").chmod(0o555)
        base, how = mnt, "0555 folder"
    else:
        base, how = Path("/sys"), "/sys"
    proc = subprocess.run([sys.executable, "-m", "tsrsim", *map(str, argv_of(base))], capture_output=True, text=True,
                          env=ENV, cwd=REPO, timeout=300)
    return proc.returncode, proc.stderr, how


@pytest.mark.parametrize("where", ["new_folder", "existing_folder"])
def test_compare_out_dir_on_a_read_only_file_system_is_one_line_exit_2(tmp_path, where):
    sub = "out" if where == "new_folder" else "existing"
    code, err, how = _read_only_run(tmp_path, lambda d: ["compare", "detumble", "--controller", "tde_asmc,zero",
                                                          "--duration", "0.2", "--out-dir", d / sub, "--no-plot"])
    assert code == 2, (how, err)
    assert_one_line(err)
    assert sub in err, err
