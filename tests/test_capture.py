"""The -V-bar capture end to end on our simulation (issue 5), with each contact model.

60 s runs of the bundled scenario (SPEC 1.2's initial state: the gripper a quarter turn from
the capture attitude). What holds and is checked: the run completes, the reel tension is never
negative, both contact models report the 7 places in one format,
and the free response runs, logs and replays exactly.

Caging: no run ends with the handle caged. TC never reaches the handle; ARTC brings it to
the fingers but, with a solid gripper (the palm block runs back through the gripper body, in
both contact models), it is not caged at the end (docs/results.md gives the measured outcome,
docs/decisions.md "Why TC does not reach the handle" the causes). An earlier "caged" ARTC run
with the analytic contact came from the handle passing behind a 20 mm palm plate (no gripper
body) and switching the face on at depth. The four runs are kept as strict expected failures,
which fail loudly (XPASS) once one captures, so the results and this note get updated.
"""
from __future__ import annotations

import pytest

from tsrsim.replay import replay
from tsrsim.scenario import load_scenario
from tsrsim.sim import Simulation
from tsrsim.summary import summarize

PLACES = {"a0a1", "a1a2", "b0b1", "b1b2", "c0c1", "c1c2", "front_plane"}


@pytest.fixture(scope="module", params=[("artc", "analytic"), ("tc", "analytic"), ("artc", "mujoco"), ("tc", "mujoco")],
                ids=lambda p: f"{p[0]}-{p[1]}")
def capture(request, tmp_path_factory):
    ctrl, contact = request.param
    path = tmp_path_factory.mktemp("capture") / f"{ctrl}_{contact}.mcap"
    sc = load_scenario("vbar_capture", [f"controller.name={ctrl}", "controller.params={}",
                                        f"tsr.contact.model={contact}"])
    res = Simulation(sc).run(path)
    return path, res, summarize(path)


def test_run_completes(capture):
    _, res, m = capture
    assert res.status == "completed", res.error
    assert m["duration_s"] == pytest.approx(60.0)


def test_tension_never_negative(capture):
    _, _, m = capture
    assert m["tension_min_N"] >= 0.0


def test_contact_forces_reported_for_every_place(capture):
    _, _, m = capture
    assert set(m["contact_count"]) == PLACES
    assert set(m["impact_force_peak_by_place_N"]) == PLACES
    assert m["impulse_total_Ns"] >= 0.0 and all(v >= 0 for v in m["contact_count"].values())


@pytest.mark.xfail(strict=True, reason="non-reproduction: TC never reaches the handle; ARTC reaches it but does "
                                       "not end with it caged (docs/results.md, capture section)")
def test_handle_not_caged_yet(capture):
    _, _, m = capture
    assert m["captured"], m["capture_detail"]


def test_free_response_runs_logs_and_replays(tmp_path):
    """Issue 4: --controller none, 60 s end to end; a 2 s replay is exact."""
    sc = load_scenario("vbar_capture", ["controller.name=none", "controller.params={}"])
    res = Simulation(sc).run(tmp_path / "free.mcap")
    assert res.status == "completed", res.error
    m = summarize(tmp_path / "free.mcap")
    assert m["duration_s"] == pytest.approx(60.0) and m["tension_min_N"] == 0.0
    short = load_scenario("vbar_capture", ["controller.name=none", "controller.params={}", "duration_s=2"])
    Simulation(short).run(tmp_path / "short.mcap")
    rep = replay(tmp_path / "short.mcap")
    assert rep["max_abs_state_diff"] == 0.0 and rep["steps_compared"] == 201
