"""The -V-bar capture end to end on our simulation (issue 5), with each contact model.

60 s runs of the bundled scenario. The bounds are the scale of the cage, not the seed's
numbers (those are compared in docs/results.md): at the end the handle can sit anywhere in
the closed fingers, up to two handle radii (0.1 m) from the capture-area centre, so
|e_l| < 0.1 m and |e_alpha| < 0.03 deg (0.1 m at 198 m); the handle is a cylinder, so the
yaw is not held by the cage and |e_psi| < 5 deg is the tracking bound. The tension is never
negative and the handle ends caged (capture_outcome) with both controllers and both contact
models."""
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
    assert abs(e[-1, 0]) < 0.1
    assert abs(math.degrees(e[-1, 1])) < 0.03
    assert abs(math.degrees(e[-1, 2])) < 5.0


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
