"""Inputs read: bounded in time and memory; what validate accepts, run can run (issue 12,
docs/decisions/0302, 0303)."""
from __future__ import annotations

import math
import os
import time
import tracemalloc
from pathlib import Path

import pytest

from _hostile import assert_one_line, tsrsim_process

REPO = Path(__file__).resolve().parents[2]

_BOMB = """name: bomb
system: dual_arm
a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]
b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]
c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]
d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]
e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]
f: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]
g: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]
h: &h [*g,*g,*g,*g,*g,*g,*g,*g,*g]
i: &i [*h,*h,*h,*h,*h,*h,*h,*h,*h]
dual_arm: {target: {mass_kg: *i}}
"""


def _bounded(fn, seconds=10.0, megabytes=50.0):
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        result = fn()
    finally:
        elapsed = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert elapsed < seconds, elapsed
    assert peak < megabytes * 1e6, peak
    return result


def test_an_alias_bomb_in_a_scenario_is_refused_at_once(tmp_path, cli):
    p = tmp_path / "bomb.yaml"
    p.write_text(_BOMB)
    code, _, err = _bounded(lambda: cli("validate", p))
    assert code == 2 and "alias" in err and len(err) < 400
    assert_one_line(err)


def test_an_alias_bomb_in_a_set_value_is_refused(cli):
    value = "[" + ",".join(["&a [1,2,3,4,5,6,7,8,9,10]"] + ["&b [" + ",".join(["*a"] * 10) + "]"]
                           + ["&c [" + ",".join(["*b"] * 10) + "]", "&d [" + ",".join(["*c"] * 10) + "]",
                              "[" + ",".join(["*d"] * 200) + "]"]) + "]"
    code, _, err = _bounded(lambda: cli("validate", "detumble", "--set", f"duration_s={value}"))
    assert code == 2 and "alias" in err and len(err) < 500
    assert_one_line(err)


def test_a_recursive_alias_is_refused(tmp_path, cli):
    p = tmp_path / "rec.yaml"
    p.write_text("name: r\nsystem: dual_arm\nduration_s: &a [*a]\n")
    code, _, err = cli("validate", p)
    assert code == 2
    assert_one_line(err)


def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    proc = tsrsim_process("validate", fifo)
    _, err = proc.communicate(timeout=120)  # (blocked forever before)
    assert proc.returncode == 2 and "not a regular file" in err
    assert_one_line(err)


def test_a_directory_is_refused(tmp_path, cli):
    code, _, err = cli("validate", tmp_path)
    assert code == 2 and "directory" in err
    assert_one_line(err)


def test_a_50_MB_scenario_is_refused_at_once(tmp_path, cli):
    p = tmp_path / "big.yaml"
    with open(p, "w") as f:
        f.write("name: big\nsystem: dual_arm\ndescription: '")
        f.write("x" * 50_000_000)
        f.write("'\n")
    code, _, err = _bounded(lambda: cli("validate", p), seconds=2.0)
    assert code == 2 and "at most 1000000 bytes" in err
    assert_one_line(err)


def test_20000_nested_brackets_are_refused(tmp_path, cli):
    p = tmp_path / "nest.yaml"
    p.write_text("name: x\nsystem: dual_arm\nduration_s: " + "[" * 20000 + "\n")
    code, _, err = _bounded(lambda: cli("validate", p))
    assert code == 2
    assert_one_line(err)
    p.write_text("name: x\nsystem: dual_arm\nduration_s: " + "[" * 70 + "1" + "]" * 70 + "\n")
    code, _, err = cli("validate", p)
    assert code == 2 and "nesting" in err


def test_a_bad_value_is_shown_as_a_short_excerpt(cli):
    code, _, err = cli("validate", "detumble", "--set", "dual_arm.target.mass_kg=" + "z" * 100_000)
    assert code == 2 and len(err) < 600
    assert_one_line(err)


# ------------------------------------------------------------------ values that crashed later
CRASHED_LATER = {
    "triangle": ("vbar_capture", ["--set", "tsr.target.inertia_kg_m2=[1, 1, 1000]"], "triangle inequality"),
    "gamma1_closed": ("vbar_capture", ["--set", "tsr.fingers.gamma1_closed_deg=1e6"], "135"),
    "gripper_mass": ("vbar_capture", ["--set", "tsr.gripper.mass_kg=1e-6"], "finger links"),
    "duration": ("detumble", ["--duration", "1e308"], "duration_s"),
    "nul_in_name": ("detumble", ["--set", 'name="a\\0b"'], "name"),
    "frame_rate": ("detumble", ["--set", "log.frame_rate_hz=1e-300"], "frame_rate_hz"),
    "dual_arm_mass_1e300": ("detumble", ["--set", "dual_arm.target.mass_kg=1e300"], "singular"),
    "tsr_mass_1e300": ("vbar_capture", ["--set", "tsr.target.mass_kg=1e300"], "singular"),
    "gripper_inertia": ("vbar_capture", ["--set", "tsr.gripper.I_z_kg_m2=1e-9"], "finger links"),
    "chunk": ("detumble", ["--set", "log.chunk_size_bytes=100000000000"], "chunk"),
}


@pytest.mark.parametrize("case", list(CRASHED_LATER))
def test_values_that_crashed_run_are_refused_by_validate(cli, case):
    scenario, args, reason = CRASHED_LATER[case]
    for command in ("validate", "run"):
        code, _, err = cli(command, scenario, *args, *(["--quiet"] if command == "run" else []))
        assert code == 2, (command, err)
        assert_one_line(err)
        assert reason in err


@pytest.mark.parametrize("override", ["tsr.target.mass_kg=1e7", "tsr.gripper.mass_kg=1",
                                      "tsr.target.inertia_kg_m2=[1e9, 1e9, 1e9]",
                                      "tsr.fingers.gamma1_closed_deg=134.9", "tsr.gripper.I_z_kg_m2=0.05"])
def test_the_ends_of_the_ranges_run(cli, tmp_path, override):
    code, _, err = cli("run", "vbar_capture", "--duration", "0.05", "--set", override, "--out", tmp_path / "x.mcap",
                       "--quiet")
    assert code in (0, 1), err  # (1: a divergence is a result, reported as such)
    assert "Traceback" not in err


def test_a_diverging_run_reports_the_divergence_before_any_table(cli, tmp_path):
    # (a mass of 1e300 is refused now; a 1e-9 inertia still diverges within a step or so)
    code, out, err = cli("run", "detumble", "--duration", "0.2", "--set", "dual_arm.target.inertia_kg_m2=1e-9",
                         "--out", tmp_path / "d.mcap")
    assert code == 1 and "simulation failed" in err and "Traceback" not in err
