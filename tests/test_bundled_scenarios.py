"""Every bundled scenario file validates and runs (issue 10, item 8): a smoke test over the
files in ``scenarios/``, so a scenario that no longer loads, builds or runs is caught.

Cheap: 1 s of simulated time each, no log (the log path is exercised elsewhere).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tsrsim.cli import main
from tsrsim.paths import bundled_scenarios
from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation

_DIR = Path(__file__).resolve().parents[1] / "scenarios"
_FILES = sorted(_DIR.glob("*.yaml"))


def test_every_file_in_scenarios_is_bundled():
    """The package's bundled list is the directory's contents (nothing missing, nothing extra)."""
    assert _FILES, f"no scenario files in {_DIR}"
    assert sorted(p.name for p in bundled_scenarios().values()) == [p.name for p in _FILES]


@pytest.mark.parametrize("path", _FILES, ids=[p.stem for p in _FILES])
def test_bundled_scenario_validates_and_runs_1s(path, capsys):
    assert main(["validate", str(path)]) == 0
    assert "valid" in capsys.readouterr().out
    sc = load_scenario(path)
    res = Simulation(sc).run(None, duration=1.0, record_states=True)
    assert res.status == "completed", res.error
    assert res.t_end == pytest.approx(1.0)
    assert res.n_control_steps == round(1.0 / sc.control.period_s)
    assert np.isfinite(res.states).all()
    assert not np.array_equal(res.states[0], res.states[-1])  # something moved
