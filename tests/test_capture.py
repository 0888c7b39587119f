"""The -V-bar capture end to end on our simulation (issue 5), with each contact model.

60 s runs of the bundled scenario. Stated bounds (ours, not the seed's: see docs/results.md):
at the end |e_alpha| < 0.05 deg and |e_psi| < 2 deg for both controllers; |e_l| < 0.05 m for
ARTC and < 0.1 m for TC, which has no adaptation and keeps a steady length error under the
nominal-model mismatch and the tension floor (the seed reports 0.035 m for TC); the tension
never negative; the handle caged by the closed fingers with small relative motion."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tsrsim.mcaplog import read_log
from tsrsim.scenario import load_scenario
from tsrsim.sim import Simulation
from tsrsim.summary import summarize


@pytest.fixture(scope="module", params=[("artc", "analytic"), ("tc", "analytic"), ("artc", "mujoco"), ("tc", "mujoco")],
                ids=lambda p: f"{p[0]}-{p[1]}")
def capture(request, tmp_path_factory):
    ctrl, contact = request.param
    path = tmp_path_factory.mktemp("capture") / f"{ctrl}_{contact}.mcap"
    sc = load_scenario("vbar_capture", [f"controller.name={ctrl}", "controller.params={}",
                                        f"tsr.contact.model={contact}"])
    res = Simulation(sc).run(path)
    assert res.status == "completed", res.error
    return path, summarize(path)


def test_tracks_the_reference(capture):
    path, m = capture
    log = read_log(path)
    _, e = log.series("/controller/state", "e")
    ctrl = log.metadata["tsrsim"]["controller"]
    assert abs(e[-1, 0]) < (0.05 if ctrl == "artc" else 0.1)
    assert abs(math.degrees(e[-1, 1])) < 0.05
    assert abs(math.degrees(e[-1, 2])) < 2.0


def test_tension_never_negative(capture):
    _, m = capture
    assert m["tension_min_N"] >= 0.0


def test_handle_caged(capture):
    _, m = capture
    assert m["captured"], m["capture_detail"]


def test_contact_forces_reported_for_every_place(capture):
    path, m = capture
    assert set(m["contact_count"]) == {"a0a1", "a1a2", "b0b1", "b1b2", "c0c1", "c1c2", "front_plane"}
    assert sum(m["contact_count"].values()) > 0  # the fingers do touch the handle
    assert m["impulse_total_Ns"] > 0.0
