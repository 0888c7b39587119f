"""Property-based fuzzing (Hypothesis) of the scenario loader, the ``--set`` parser and the log
reader (issue 12). The properties: the exit code is one README documents (0, 1, 2, 130), no
traceback, each example within 10 s and 500 MB (its peak resident memory above the resident
memory at its start: Linux's VmHWM, reset for each example through /proc/self/clear_refs), and
a complete log read is never damaged.

CI runs a bounded number of examples (TSRSIM_FUZZ_EXAMPLES, default 15 per property; the run
of a scenario is always few); ``TSRSIM_FUZZ_EXAMPLES=500 pytest tests/hostile/test_fuzz.py``
fuzzes longer. Examples are derandomized unless TSRSIM_FUZZ_RANDOM=1."""
from __future__ import annotations

import contextlib
import hashlib
import io
import os
import struct
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _hostile import EXIT_CODES
from tsrsim.errors import TsrsimError

N = int(os.environ.get("TSRSIM_FUZZ_EXAMPLES", "15"))
FUZZ = settings(max_examples=N, deadline=None, database=None, derandomize=os.environ.get("TSRSIM_FUZZ_RANDOM") != "1",
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                       HealthCheck.data_too_large])
SLOW = settings(FUZZ, max_examples=max(3, N // 5))
PER_EXAMPLE_S = 10.0
PER_EXAMPLE_MB = 500.0


def _vm_mb(key: str) -> float | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def _start() -> tuple[float, float | None]:
    """An example starts: its clock, and the resident memory its peak is measured from (the
    peak reset to the current resident memory; None where Linux's /proc does not allow it)."""
    base = None
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # VmHWM := VmRSS
        base = _vm_mb("VmRSS")
    except OSError:
        import resource

        base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # (a peak: an upper bound)
    return time.perf_counter(), base


def _check(start: tuple[float, float | None], limit_s: float) -> None:
    """The example stayed within ``limit_s`` of wall time and PER_EXAMPLE_MB of memory."""
    t0, base = start
    assert time.perf_counter() - t0 < limit_s
    peak = _vm_mb("VmHWM")
    if peak is None:
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    assert peak - base < PER_EXAMPLE_MB, f"peak resident memory {peak - base:.0f} MB above the example's start"


def _main(*argv) -> tuple[int, str]:
    """The command line in-process: (exit code, stderr); a traceback fails the example."""
    from tsrsim.cli import main

    err = io.StringIO()
    t0 = _start()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    _check(t0, PER_EXAMPLE_S * 3)  # (a command may build a model: a few s)
    assert code in EXIT_CODES, (code, err.getvalue())
    assert "Traceback" not in err.getvalue()
    return code, err.getvalue()


# ------------------------------------------------------------------ values around the schema
_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-10**30, max_value=10**30),
    st.sampled_from([0, -1, 1e-300, 1e300, 1e-6, 1e6, 135, 134.999, 1e7, 1e9, 0.05, 1.0, -0.0]))
_leaves = st.one_of(_numbers, st.booleans(), st.none(),
                    st.text(st.characters(codec="utf-8"), max_size=30), st.just("a\x00b"), st.just("../x"))
_values = st.recursive(_leaves, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                        st.dictionaries(st.text(max_size=8), inner, max_size=3)),
                       max_leaves=12)


def _key_paths(data, prefix=()):
    out = []
    for k, v in data.items():
        out.append(prefix + (k,))
        if isinstance(v, dict):
            out.extend(_key_paths(v, prefix + (k,)))
    return out


def _base(name: str) -> dict:
    from tsrsim.scenario import load_scenario

    return load_scenario(name).to_data()


_BASES = {}


def _mutated(draw_name, paths_and_values):
    data = _BASES.setdefault(draw_name, _base(draw_name))
    import copy

    data = copy.deepcopy(data)
    for path, value in paths_and_values:
        node = data
        for p in path[:-1]:
            nxt = node.get(p)
            if not isinstance(nxt, dict):
                nxt = node[p] = {}
            node = nxt
        node[path[-1]] = value
    return data


@st.composite
def scenarios(draw):
    name = draw(st.sampled_from(["detumble", "vbar_capture"]))
    paths = _key_paths(_BASES.setdefault(name, _base(name)))
    edits = draw(st.lists(st.tuples(st.one_of(st.sampled_from(paths), st.tuples(st.text(max_size=6))), _values),
                          min_size=1, max_size=4))
    return _mutated(name, edits)


def _dump(data) -> str:
    try:
        return yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
    except (yaml.YAMLError, ValueError):
        return "name: [unrepresentable\n"


@FUZZ
@given(data=scenarios())
def test_fuzz_loader_accepts_or_refuses_in_one_line(tmp_path_factory, data):
    from tsrsim.scenario import load_scenario

    p = tmp_path_factory.mktemp("fz") / "s.yaml"
    p.write_text(_dump(data))
    t0 = _start()
    try:
        load_scenario(p)
    except TsrsimError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 2000
    _check(t0, PER_EXAMPLE_S)


@FUZZ
@given(text=st.one_of(st.text(max_size=300),
                      st.text(st.sampled_from(list("[]{}:,-&*!|>'\"#\n\t ab01.eE+") + ["\x00"]), max_size=300)))
def test_fuzz_raw_yaml_text(tmp_path_factory, text):
    from tsrsim.scenario import load_scenario

    p = tmp_path_factory.mktemp("fz") / "raw.yaml"
    p.write_bytes(text.encode("utf-8", "surrogatepass"))
    t0 = _start()
    with contextlib.suppress(TsrsimError):
        load_scenario(p)
    _check(t0, PER_EXAMPLE_S)


@FUZZ
@given(text=st.one_of(st.text(max_size=120),
                      st.builds(lambda k, v: f"{k}={v}",
                                st.sampled_from(["duration_s", "name", "log.path", "dual_arm.target.mass_kg",
                                                 "controller.params", "log", "a..b", ".x", "dual_arm.initial.arm_a_deg"]),
                                st.text(st.sampled_from(list("[]{}:,&*!'\"#0123456789.eE+-a\x00 ")), max_size=60))))
def test_fuzz_set_parser(text):
    from tsrsim.scenario import load_scenario

    t0 = _start()
    with contextlib.suppress(TsrsimError):
        load_scenario("detumble", [text])
    _check(t0, PER_EXAMPLE_S)


@SLOW
@given(data=scenarios())
def test_fuzz_what_validate_accepts_run_runs(tmp_path_factory, data):
    d = tmp_path_factory.mktemp("fzrun")
    p = d / "s.yaml"
    p.write_text(_dump(data))
    code, err = _main("validate", p, "--duration", "0.02")
    if code == 0:
        code, err = _main("run", p, "--duration", "0.02", "--out", d / "x.mcap", "--quiet")
        assert code in (0, 1), err  # validate accepted it: run runs it (1: a divergence, reported)


# ------------------------------------------------------------------ logs
def _chunk_offsets(path: Path) -> list[tuple[int, int]]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(c.chunk_start_offset, c.chunk_length) for c in make_reader(f).get_summary().chunk_indexes]


@st.composite
def damaged(draw, data: bytes, chunks):
    blob = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "truncate", "chunk_byte", "chunk_length", "zero_run"]))
        if not blob:
            break
        if kind == "flip":
            i = draw(st.integers(0, len(blob) - 1))
            blob[i] ^= 1 << draw(st.integers(0, 7))
        elif kind == "truncate":
            del blob[draw(st.integers(0, len(blob) - 1)):]
        elif kind == "zero_run":
            i = draw(st.integers(0, len(blob) - 1))
            blob[i:i + 64] = bytes(len(blob[i:i + 64]))
        else:
            start, length = draw(st.sampled_from(chunks))
            if start + length > len(blob):
                continue
            if kind == "chunk_byte":
                i = start + draw(st.integers(0, length - 1))
                blob[i] = draw(st.integers(0, 255))
            else:  # the record's length, or the declared uncompressed size
                field = draw(st.sampled_from([1, 9 + 16]))
                blob[start + field:start + field + 8] = struct.pack("<Q", draw(st.sampled_from(
                    [0, 1, 2**31, 2**40, 2**63, 200 << 20])))
    return bytes(blob)


@pytest.fixture(scope="module")
def log_bytes(real_logs):
    path = real_logs["detumble"]
    return path, path.read_bytes(), _chunk_offsets(path)


@FUZZ
@given(data=st.data())
def test_fuzz_log_reader(tmp_path_factory, log_bytes, data):
    path, original, chunks = log_bytes
    blob = data.draw(damaged(original, chunks))
    p = tmp_path_factory.mktemp("fzlog") / "d.mcap"
    p.write_bytes(blob)
    t0 = _start()
    code, err = _main("summary", p, "--json")
    assert code in (0, 2), err
    from tsrsim.io.log import read_log

    with contextlib.suppress(TsrsimError):
        log = read_log(p)
        for topic in list(log.topics):
            for _ in log.iter_messages(topic):
                pass
    _check(t0, PER_EXAMPLE_S * 2)
    assert hashlib.sha256(path.read_bytes()).digest() == hashlib.sha256(original).digest()  # never damaged


def test_the_per_example_memory_bound_fails_an_example_that_exceeds_it():
    import numpy as np

    t0 = _start()
    a = np.ones(int((PER_EXAMPLE_MB + 100) * 2**20 / 8))  # touched: resident
    del a
    with pytest.raises(AssertionError, match="peak resident memory"):
        _check(t0, PER_EXAMPLE_S)
    _check(_start(), PER_EXAMPLE_S)  # (the next example starts from its own resident memory)
