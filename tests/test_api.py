"""The public API (issue 11, requirement 6) and the cheap start-up it needs."""
from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

import tsrsim
from tsrsim import cli

HEAVY = ("mujoco", "numba", "numpy", "yaml", "matplotlib", "scipy", "dm_control")


def _loaded_after(code: str) -> list[str]:
    """The heavy modules a fresh interpreter has imported after ``code``."""
    probe = (f"import sys\ntry:\n    {code}\nexcept SystemExit:\n    pass\n"
             f"print('HEAVY:' + ','.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    line = next(x for x in out.splitlines() if x.startswith("HEAVY:"))
    return [m for m in line[len("HEAVY:"):].split(",") if m]


def test_import_and_version_load_nothing_heavy():
    assert _loaded_after("import tsrsim") == []
    assert _loaded_after("from tsrsim.cli import main; main(['--version'])") == []
    assert _loaded_after("from tsrsim.cli import main; main(['--help'])") == []


def test_names_are_exported_lazily():
    assert set(tsrsim.__all__) <= set(dir(tsrsim))
    from tsrsim.scenario import load_scenario
    from tsrsim.core.loop import Simulation

    assert tsrsim.load_scenario is load_scenario and tsrsim.Simulation is Simulation
    with pytest.raises(AttributeError):
        tsrsim.no_such_name


def test_load_scenario_dict_overrides_equal_set_strings():
    a = tsrsim.load_scenario("detumble", {"duration_s": 5, "dual_arm.target.mass_kg": 150})
    b = tsrsim.load_scenario("detumble", ["duration_s=5", "dual_arm.target.mass_kg=150"])
    assert a.to_data() == b.to_data()
    assert a.duration_s == 5.0 and a.dual_arm.target.mass_kg == 150.0
    assert a.to_data() != tsrsim.load_scenario("detumble").to_data()
    # values are Python values, not YAML text
    c = tsrsim.load_scenario("detumble", {"orbit.enabled": True, "controller.params": {}})
    assert c.orbit.enabled is True
    with pytest.raises(tsrsim.ScenarioError, match="no_such_key"):
        tsrsim.load_scenario("detumble", {"no_such_key": 1})
    with pytest.raises(tsrsim.ScenarioError, match="dotted key"):
        tsrsim.load_scenario("detumble", {"orbit..enabled": True})


def test_simulation_run_result_and_summary(tmp_path):
    sc = tsrsim.load_scenario("detumble", {"duration_s": 1.0})
    log = tmp_path / "d.mcap"
    result = tsrsim.Simulation(sc).run(log, 0.2)
    assert result.status == "completed"
    assert result.t_end == pytest.approx(0.2)
    printed = subprocess.run([sys.executable, "-m", "tsrsim", "summary", "--json", str(log)],
                             capture_output=True, text=True, check=True).stdout
    assert json.dumps(result.summary, indent=2) == printed.strip()
    assert result.summary["duration_s"] == pytest.approx(0.2)
    bare = tsrsim.Simulation(sc).run(duration=0.1)
    assert bare.status == "completed" and bare.summary is None


def _choices(parser: argparse.ArgumentParser) -> dict[str, str]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {c.dest: c.help for c in action._choices_actions}


def test_help_lists_every_command_with_its_modules_help():
    assert _choices(cli.build_parser("")) == cli.COMMANDS
    assert _choices(cli.build_parser(None)) == cli.COMMANDS  # the plugin modules' own help strings
    for name in cli.COMMANDS:  # each command's parser, built alone, has its arguments
        p = cli.build_parser(name)
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        assert sub.choices[name].add_help, name


def test_command_of():
    assert cli._command_of(["--version"]) is None
    assert cli._command_of(["run", "detumble", "--duration", "1"]) == "run"
    assert cli._command_of(["-h"]) is None
