"""tsrsim.io.log: MCAP logs written with the mcap library's Writer and read by streaming.

* Round trip of every channel of real runs, decoded independently: protobuf channels with
  Google's protobuf runtime (from the FileDescriptorSet the file embeds), JSON with ``json``;
  the files pass ``pymcap-cli doctor`` and ``pymcap-cli info`` (skipped where not installed).
* Signals: SIGINT / SIGTERM / SIGHUP of a running ``tsrsim run`` exit 130 with a complete file;
  ``kill -9`` leaves a file that reads up to within 1 s of simulated time of the kill; a writer
  blocked in its write does not keep Ctrl-C from ending the run.
* Truncated and bit-flipped files read what is intact and say so; reading a 300 s log for
  ``tsrsim summary`` stays within 100 MB (tracemalloc).
"""
from __future__ import annotations

import importlib.util
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from tsrsim.errors import LogError
from tsrsim.io.log import RUN_EPOCH_NS, LogWriter, read_log
from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation
from _stalled_disk import STALLED_RUN

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO)}
MS = 1_000_000


# --------------------------------------------------------------------------- helpers
def _pymcap_cli() -> list[str] | None:
    exe = shutil.which("pymcap-cli")
    if exe:
        return [exe]
    if importlib.util.find_spec("pymcap_cli") is not None:
        return [sys.executable, "-c", "import sys; from pymcap_cli.cli import main; sys.exit(main())"]
    return None


def assert_doctor_clean(path: Path) -> None:
    """``pymcap-cli doctor`` finds no error and no warning; ``info`` reads the file."""
    cmd = _pymcap_cli()
    if cmd is None:
        pytest.skip("pymcap-cli is not installed (pip install pymcap-cli)")
    run = subprocess.run([*cmd, "doctor", str(path), "--format", "jsonl"], capture_output=True, text=True,
                         timeout=120)
    lines = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    problems = [f for f in lines if f.get("type") == "finding" and f["severity"] in ("error", "warning")]
    assert run.returncode == 0 and not problems, (run.returncode, problems, run.stderr[-2000:])
    info = subprocess.run([*cmd, "info", str(path)], capture_output=True, text=True, timeout=120)
    assert info.returncode == 0 and "Messages" in info.stdout, info.stderr[-2000:]


def _protobuf_class(schema):
    """The message class of a protobuf schema, from Google's runtime (not tsrsim's decoder)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def _as_dict(msg) -> dict:
    """A protobuf message as nested dicts / lists of floats, every field present."""
    out = {}
    for fd in msg.DESCRIPTOR.fields:
        v = getattr(msg, fd.name)
        if fd.message_type is not None:
            out[fd.name] = _as_dict(v)
        elif getattr(fd, "is_repeated", None) or getattr(fd, "label", None) == 3:  # LABEL_REPEATED
            out[fd.name] = list(v)
        else:
            out[fd.name] = v
    return out


@pytest.fixture(scope="module")
def run_logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    out = {}
    for name, duration in (("detumble", 2.5), ("vbar_capture", 0.1)):
        path = d / f"{name}.mcap"
        assert Simulation(load_scenario(name)).run(path, duration=duration).status == "completed"
        out[name] = path
    return out


# --------------------------------------------------------------------------- round trip
@pytest.mark.parametrize("name", ["detumble", "vbar_capture"])
def test_every_channel_round_trips(run_logs, name):
    path = run_logs[name]
    log = read_log(path)
    assert not log.truncated and log.metadata["tsrsim"]["scenario"] == name
    mine = {t: log.load(t) for t in log.topics}
    seen = {t: [] for t in log.topics}
    classes = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.message_encoding == "protobuf":
                assert schema.encoding == "protobuf"
                cls = classes.get(schema.id) or classes.setdefault(schema.id, _protobuf_class(schema))
                decoded = _as_dict(cls.FromString(message.data))
            else:
                assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
                decoded = json.loads(message.data)
            seen[channel.topic].append((message.log_time - RUN_EPOCH_NS, decoded))
    for topic in log.topics:
        assert seen[topic] == mine[topic], topic
        assert len(mine[topic]) == log.count(topic) > 0
    per_step = {"detumble": ["/dual_arm/state", "/dual_arm/command", "/dual_arm/momentum", "/controller/state"],
                "vbar_capture": ["/tsr/state", "/tsr/target", "/tsr/command", "/tsr/contact"]}[name]
    fixed = {"detumble": {"/dual_arm/state", "/dual_arm/command", "/dual_arm/momentum", "/controller/state"},
             "vbar_capture": {"/tsr/state", "/tsr/target", "/tsr/command", "/tsr/contact", "/controller/state"}}[name]
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
    assert {t for t, e in encodings.items() if e == "protobuf"} == fixed
    assert encodings["/tf"] == encodings["/scene"] == "json"  # Foxglove's own JSON channels
    for topic in per_step:  # one message per control step, at the step's time, in order
        t = [t_ns for t_ns, _ in mine[topic]]
        assert t == sorted(t) and all(abs(m["t"] - t_ns * 1e-9) < 1e-12 for t_ns, m in mine[topic])
    assert_doctor_clean(path)


def test_field_names_and_values_of_the_detumble_state(run_logs):
    """The named fields Foxglove's layouts plot, with the state the simulation had."""
    log = read_log(run_logs["detumble"])
    t0, first = log.messages["/dual_arm/state"][0]
    sim = Simulation(load_scenario("detumble"))
    sim.system.reset()
    q = dict(zip(("base_x", "base_y"), sim.data.qpos[:2]))
    assert t0 == 0 and set(first) == {"t", "q", "qd"} and first["q"]["base_x"] == q["base_x"]
    assert list(first["q"]) == list(sim.system.state_names[i][2:] for i in range(len(first["q"])))
    t, theta = log.series("/dual_arm/state", "q.base_theta")
    assert theta[0] == pytest.approx(0.1752) and np.all(np.diff(t) > 0)
    _, P = log.series("/dual_arm/momentum", "P")
    _, P1 = log.series("/dual_arm/momentum", "P.1")
    assert P.shape == (len(t), 3) and np.array_equal(P[:, 1], P1)
    _, k = log.series("/controller/state", "k")
    assert k.shape[1] == 7


@pytest.mark.parametrize("scenario, name, fewer", [("vbar_capture", "tc", ("e", "Q")),
                                                   ("vbar_capture", "artc", ("e", "Q")),
                                                   ("detumble", "tde", ("s", "e")),
                                                   ("detumble", "tde_asmc", ("k", "e"))])
def test_controller_state_is_logged_from_its_row_as_state_gives_it(tmp_path, scenario, name, fewer):
    """The laws write their logged state as a row (log_into): the logged messages equal the
    controller's state() at each step (independent: the dicts the step's state holds), and a
    subclass logging other keys falls back to the dicts, with its own keys in the log."""
    import controllers.tsr.tc as tc

    for sub in (False, True):
        sc = load_scenario(scenario, overrides={"controller.name": name})
        sim = Simulation(sc)
        if sub:  # the same law, other keys logged: the inherited log_into cannot write them
            sim.controller.__class__ = type("Fewer", (type(sim.controller),), {"log_keys": fewer})
            if hasattr(sim.controller, "_bind"):
                sim.controller._bind()  # (the TDE laws bind their state's views at construction)
        seen = []
        real_step = sim.controller.step

        def step(t, m, _real=real_step, _seen=seen, _c=sim.controller):
            u = _real(t, m)
            _seen.append({k: np.array(v, dtype=float) for k, v in _c.state().items() if k in _c.log_keys})
            return u

        sim.controller.step = step
        path = tmp_path / f"{name}_{sub}.mcap"
        assert sim.run(path, duration=0.3).status == "completed"
        assert (sim._ctrl_row is None) == sub
        logged = [m for _, m in read_log(path).messages["/controller/state"]]
        n = round(0.3 / sc.control.period_s)
        assert len(logged) >= len(seen) == n and set(logged[0]) == set(seen[0]) | {"t"}
        assert set(seen[0]) == set(fewer if sub else sim.controller.log_keys)
        for want, got in zip(seen, logged):
            for k, v in want.items():
                np.testing.assert_array_equal(np.asarray(got[k], dtype=float), v, err_msg=k)
        assert tc.TCController._row_keys == tc.TCController.log_keys


def test_writer_round_trip_and_encodings(tmp_path):
    path = tmp_path / "w.mcap"
    with LogWriter(path, flush_every_s=0.05) as w:
        w.add_metadata("m", {"a": "b"})
        w.add_attachment("x.bin", b"\x00\x01", "application/octet-stream", t_ns=5)
        a = w.channel("/a", "test.A", {}, fields={"t": 0.0, "v": np.zeros(3), "d": {"x": 0.0, "y": 0.0}})
        b = w.channel("/b", "test.B", {}, fields={"t": 0.0, "flag": True})  # not numbers: JSON
        c = w.channel("/c", "test.C", {}, fields={"t": 0.0})
        d = w.channel("/d", "test.D", {}, fields={"u": [0.0, 0.0]})
        g = w.group([c, d])
        assert w.is_fixed(a) and not w.is_fixed(b) and w.channel("/a", "test.A", {}) == a
        for k in range(100):
            t = k * MS
            w.write(a, t, {"t": k * 1e-3, "v": np.array([k, -k, math.nan]), "d": {"x": 1.5 * k, "y": -0.0}})
            w.write(b, t, {"t": k * 1e-3, "flag": bool(k % 2), "nan": math.nan})
            w.write_group(g, t, [k * 1e-3, k, 2 * k])
        with pytest.raises(ValueError, match="fixed layout"):
            w.write(a, 100 * MS, {"t": 0.0, "v": [1.0, 2.0, 3.0]})  # no "d"
    log = read_log(path)
    assert log.metadata == {"m": {"a": "b"}} and log.attachments == {"x.bin": b"\x00\x01"}
    assert log.topics == {"/a": "test.A", "/b": "test.B", "/c": "test.C", "/d": "test.D"}
    msgs = log.load("/a")
    assert len(msgs) == 100 and msgs[7][0] == 7 * MS
    assert msgs[7][1]["v"][:2] == [7.0, -7.0] and math.isnan(msgs[7][1]["v"][2])  # NaN kept (binary)
    assert msgs[7][1]["d"] == {"x": 10.5, "y": -0.0}
    assert log.load("/b")[3][1] == {"t": 0.003, "flag": True, "nan": None}  # JSON: NaN as null
    t, u1 = log.series("/d", "u.1")
    assert np.array_equal(u1, 2.0 * np.arange(100)) and np.allclose(t, np.arange(100) * 1e-3)
    _, flags = log.series("/b", "flag")
    assert flags.tolist() == [bool(k % 2) for k in range(100)]
    _, nan = log.series("/b", "nan")
    assert np.isnan(nan).all()
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) == 2  # a chunk per flush period: 0.05 s of simulated time
    assert_doctor_clean(path)


def test_times_must_not_go_back(tmp_path):
    w = LogWriter(tmp_path / "t.mcap")
    ch = w.channel("/j", "test.J", {})
    w.write(ch, 10 * MS, {"a": 1})
    with pytest.raises(ValueError, match="non-decreasing"):
        w.write(ch, 5 * MS, {"a": 1})
    w.close()
    with pytest.raises(ValueError, match="closed"):
        w.write(ch, 20 * MS, {"a": 1})


def test_bad_files_are_log_errors(tmp_path):
    with pytest.raises(LogError, match="no such log file"):
        read_log(tmp_path / "missing.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(LogError, match="empty file"):
        read_log(tmp_path / "empty.mcap")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file")
    with pytest.raises(LogError, match="not an MCAP file"):
        read_log(tmp_path / "junk.mcap")


# --------------------------------------------------------------------------- damage
def test_truncated_files_read_every_complete_chunk(run_logs, tmp_path):
    data = run_logs["detumble"].read_bytes()
    full = read_log(run_logs["detumble"]).load("/dual_arm/state")
    with open(run_logs["detumble"], "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3
    for cut in (chunks[1].chunk_start_offset + chunks[1].chunk_length + 10,  # inside the next chunk
                chunks[2].chunk_start_offset + 5, len(data) - 30, len(data) - 1):
        p = tmp_path / f"cut{cut}.mcap"
        p.write_bytes(data[:cut])
        log = read_log(p)
        assert log.truncated and log.truncation_reason
        got = log.load("/dual_arm/state")
        assert got == full[:len(got)]  # a prefix, complete chunk by chunk
        complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
        n_before = sum(1 for t, _ in full if t + RUN_EPOCH_NS <= complete[-1].message_end_time)
        assert len(got) >= n_before
        t, v = log.series("/dual_arm/state", "q.base_x")
        assert len(t) == len(got)
    p = tmp_path / "head.mcap"
    p.write_bytes(data[:chunks[0].chunk_start_offset + 3])
    with pytest.raises(LogError, match="before its first complete message"):
        read_log(p)


def test_a_bit_flip_in_a_chunk_skips_that_chunk_reads_the_rest_and_says_so(run_logs, tmp_path):
    data = bytearray(run_logs["detumble"].read_bytes())
    full = read_log(run_logs["detumble"]).load("/dual_arm/command")
    with open(run_logs["detumble"], "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    c = chunks[1]
    data[c.chunk_start_offset + c.chunk_length // 2] ^= 0x10
    p = tmp_path / "flip.mcap"
    p.write_bytes(bytes(data))
    log = read_log(p)
    with pytest.warns(UserWarning, match="damaged chunk"):
        got = log.load("/dual_arm/command")
    assert log.truncated and log.truncation_reason and list(log.bad_chunks) == [c.chunk_start_offset]
    lost = [m for m in full if c.message_start_time <= m[0] + RUN_EPOCH_NS <= c.message_end_time]
    assert 0 < len(lost) and got == [m for m in full if m not in lost]  # every other chunk is read


# --------------------------------------------------------------------------- signals
def _start(tmp_path, duration=3000, **popen):
    out = tmp_path / "long.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "tsrsim", "run", "detumble", "--duration", str(duration),
                             "--out", str(out), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=ENV, **popen)
    deadline = time.monotonic() + 90
    partial = Path(str(out) + ".partial")  # (renamed to out when complete)
    while time.monotonic() < deadline:
        if partial.exists() and partial.stat().st_size > 400_000:  # a few chunks on disk
            return proc, out
        time.sleep(0.05)
    proc.kill()
    pytest.fail("the run did not start writing")


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM", "SIGHUP"])
def test_signals_exit_130_with_a_complete_file(tmp_path, sig):
    proc, out = _start(tmp_path)
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    log = read_log(out)
    assert not log.truncated
    assert log.count("/dual_arm/state") > 100
    assert_doctor_clean(out)


_KILL_SCRIPT = """
import sys
from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation
sim = Simulation(load_scenario("detumble"))
step = sim.controller.step
def stepping(t, m):
    if round(t / 0.005) % 10 == 0:
        print(t, flush=True)
    return step(t, m)
sim.controller.step = stepping
sim.run(sys.argv[1], duration=3000)
"""


def test_kill_9_loses_at_most_the_last_simulated_second(tmp_path):
    out = tmp_path / "k.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _KILL_SCRIPT, str(out)], stdout=subprocess.PIPE,
                            text=True, env=ENV)
    t_seen = 0.0
    for line in proc.stdout:
        t_seen = float(line)
        if t_seen >= 4.0:
            break
    proc.kill()
    rest = proc.stdout.read()  # what it printed before it died
    proc.wait(timeout=30)
    t_kill = float(rest.split()[-1]) if rest.split() else t_seen
    assert not out.exists()  # a killed run leaves its partial file, readable
    log = read_log(str(out) + ".partial")
    assert log.truncated
    t, _ = log.series("/dual_arm/state", "t")
    assert len(t) > 100 and np.all(np.diff(t) > 0)
    assert t[-1] >= t_kill - 1.0 - 0.005, (t[-1], t_kill)  # (the controller prints before the log)
    assert "scenario.yaml" in log.attachments


def test_a_hung_disk_does_not_keep_ctrl_c_waiting(tmp_path):
    out = tmp_path / "s.mcap"
    proc = subprocess.Popen([sys.executable, "-c", STALLED_RUN, str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)
    assert proc.stdout.readline().strip() == "stalled"
    time.sleep(1.0)  # the queue to the writer thread fills; the simulation waits on it
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 130, err
    assert elapsed < 3.0, elapsed  # STALL_TIMEOUT_S (1 s) inside one write, then it gives up


def test_a_writer_thread_waiting_for_the_cpu_is_not_a_hung_disk(tmp_path, monkeypatch):
    """Found on a loaded machine (CI): after a signal, a writer thread that had not been
    scheduled for over STALL_TIMEOUT_S was taken for a hung disk and the log abandoned. Here
    the thread is held 1.5 s between taking a block and writing it (outside any write): the
    close waits for it and the file is complete; a stall is one write under way that long."""
    import tsrsim.io.log as L

    real_write, held = L._write, []

    def late_write(f, data):  # (the hold counts as not yet writing: writing_since is reset)
        if not held:
            held.append(1)
            L_sink.writing_since = None
            time.sleep(1.5 * L.STALL_TIMEOUT_S)
            L_sink.writing_since = time.monotonic()
        real_write(f, data)

    monkeypatch.setattr(L, "_write", late_write)
    path = tmp_path / "slow.bin"
    L_sink = L._Sink(str(path), give_up=lambda: True)  # (a signal has come)
    L_sink.write(b"x" * 1000)
    L_sink.close()  # raised _Stalled when "no progress for 1 s" was the rule
    assert held and path.read_bytes() == b"x" * 1000


# --------------------------------------------------------------------------- memory, API
def test_summary_of_a_300_s_log_reads_in_bounded_memory(tmp_path):
    path = tmp_path / "long.mcap"
    assert Simulation(load_scenario("detumble")).run(path, duration=300.0).status == "completed"
    from tsrsim.analysis.summary import summarize

    tracemalloc.start()
    out = summarize(path)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert out["duration_s"] == pytest.approx(300.0) and not out["truncated"]
    assert peak < 100e6, f"peak {peak / 1e6:.1f} MB"


def test_read_log_is_exported_lazily():
    code = textwrap.dedent("""
        import sys, tsrsim
        assert "mcap" not in sys.modules and "tsrsim.io.log" not in sys.modules
        assert tsrsim.read_log.__module__ == "tsrsim.io.log"
    """)
    r = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
