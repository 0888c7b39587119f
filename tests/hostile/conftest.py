"""Fixtures of the hostile-input suite (issue 12): the command line in-process (fast), and one
real log per system to damage."""
from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def cli(capsys):
    """``cli(*argv) -> (exit code, stdout, stderr)``, in this process."""
    from tsrsim.cli import main

    def run(*argv):
        capsys.readouterr()
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse
            code = exc.code
        out, err = capsys.readouterr()
        return code, out, err

    return run


@pytest.fixture(scope="session")
def real_logs(tmp_path_factory) -> dict[str, Path]:
    """A complete log of each bundled system (a few chunks each)."""
    from tsrsim.core.loop import Simulation
    from tsrsim.scenario import load_scenario

    d = tmp_path_factory.mktemp("hostile_logs")
    out = {}
    for name, duration in (("detumble", 3.2), ("vbar_capture", 0.3)):
        path = d / f"{name}.mcap"
        assert Simulation(load_scenario(name)).run(path, duration=duration).status == "completed"
        out[name] = path
    return out
