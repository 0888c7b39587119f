"""Every number of the summary table has its unit (issue 11: "every number the CLI prints has
its unit"): a metric's name ends in its unit (``_s``, ``_N``, ...) or its system's Metrics
declares it (``units``; "" for a dimensionless number), and the table prints it."""
from __future__ import annotations

import pytest

from tsrsim.analysis.summary import format_table, units_of
from tsrsim.core.loop import Simulation
from tsrsim.scenario import load_scenario

#: endings that are units (SI and the degrees the capture's tables use)
SUFFIXES = ("_s", "_J", "_N", "_m", "_Ns", "_deg", "_deg_s", "_N_m")
#: the run's names, not numbers of the physics
NAMES = {"scenario", "system", "controller", "status", "truncated", "captured", "caged", "capture_detail"}


@pytest.fixture(scope="module", params=[("detumble", None), ("vbar_capture", "artc")])
def summary(request, tmp_path_factory):
    name, controller = request.param
    sc = load_scenario(name, controller=controller, duration=0.3)
    res = Simulation(sc).run(tmp_path_factory.mktemp("units") / "s.mcap")
    assert res.status == "completed"
    return res.summary


def test_every_number_has_a_unit_or_is_declared_dimensionless(summary):
    units = units_of(summary)
    bare = [k for k in summary if k not in NAMES and not k.endswith(SUFFIXES) and k not in units]
    assert not bare, f"metrics without a unit: {bare}"


def test_the_table_prints_the_declared_units(summary):
    units = units_of(summary)
    lines = dict(line.split(None, 1) for line in format_table(summary).splitlines())
    for key, unit in units.items():
        if unit and summary.get(key) is not None:
            assert lines[key].endswith((f" {unit}", f"({unit})")), (key, lines[key])
