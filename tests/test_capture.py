"""The -V-bar capture end to end on our simulation (issue 5), with each contact model.

60 s runs of the bundled scenario (docs/model/parameters.md's initial state: the gripper a quarter turn from
the capture attitude; the chapter's gains with K read per unit mass, docs/decisions/ "The units
of the chapter's K"). What holds and is checked: the run completes, every tether segment carries
tension (MuJoCo's constraint forces), contact forces push the handle away, both contact models
report the 7 places in one format, both controllers bring l,
alpha and psi to the reference within the bounds below, the handle ends caged by the closed
fingers and with small relative motion (captured) with every controller and contact model,
ARTC tracks the approach more accurately than TC (the chapter's claim), and the free
response runs, logs and replays exactly.

Bounds (stated from the cage, not from the runs): on the approach (30 s to the first touch of
the closing fingers, after the 90 deg yaw slew) |e_l| and |l e_alpha| <= 0.01 m (the chapter's
l band) and |e_psi| <= 4 deg (r_t / |d_b0 + h| = 0.05 / 0.75 rad: the capture centre within
one handle radius); over the last 5 s, caged, |e_l| and |l e_alpha| <= r_t = 0.05 m and
|e_psi| <= 5 deg (the grip, not the reference, holds the gripper then).
"""
from __future__ import annotations

import numpy as np
import pytest

from tsrsim.io.log import read_log
from tsrsim.analysis.replay import replay
from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation
from tsrsim.analysis.summary import summarize
from tsrsim.systems.tsr.model import segment_axial_forces

PLACES = {"a0a1", "a1a2", "b0b1", "b1b2", "c0c1", "c1c2", "front_plane"}


# One xdist group a variant: its run (the module fixture) is computed by one worker only.
@pytest.fixture(scope="module", params=[pytest.param(v, id=f"{v[0]}-{v[1]}", marks=pytest.mark.xdist_group(f"capture-{v[0]}-{v[1]}"))
                                        for v in (("artc", "analytic"), ("tc", "analytic"), ("artc", "mujoco"), ("tc", "mujoco"))])
def capture(request, tmp_path_factory):
    ctrl, contact = request.param
    path = tmp_path_factory.mktemp("capture") / f"{ctrl}_{contact}.mcap"
    sc = load_scenario("vbar_capture", [f"controller.name={ctrl}", "controller.params={}",
                                        f"tsr.contact.model={contact}"])
    sim = Simulation(sc)
    request.node.physics = rec = _Physics(sim.system)
    res = sim.run(path)  # the measurement hook (below) runs in this process, the writer may not
    return path, res, summarize(path), rec


class _Physics:
    """Recorded at every control step (after the simulation's forward pass, at measure time):
    the axial force of every tether segment (MuJoCo's constraint and actuator forces, not the
    logged, clamped command) and, per active contact place, the force on the target and the
    vector from the contact point to the handle axis."""

    def __init__(self, system):
        self.t, self.axial, self.push = [], [], []
        self._system, self._measure = system, system.measure
        system.measure = self

    def __call__(self, t):
        out = self._measure(t)
        s = self._system
        m, d = s.model, s.data
        if t > 0.0:  # t = 0: before the first command
            self.t.append(t)
            self.axial.append(segment_axial_forces(m, d))
        rep = s._report if s._report is not None else s.contact.report(m, d)
        hg = m.geom("handle").id
        c, u, hl = d.geom_xpos[hg], d.geom_xmat[hg].reshape(3, 3)[:, 2], m.geom_size[hg, 1]
        for i in np.flatnonzero(rep.active):
            p = rep.point_O[i]
            axis_pt = c + np.clip((p - c) @ u, -hl, hl) * u
            self.push.append((t, i, rep.force_O[i].copy(), axis_pt - p))
        return out


def test_run_completes(capture):
    _, res, m, _ = capture
    assert res.status == "completed", res.error
    assert m["duration_s"] == pytest.approx(60.0)


def test_tether_segments_never_in_compression(capture):
    """The force each segment carries along its axis (what the chain transmits, from MuJoCo's
    constraint forces), at every control step after the first command: positive."""
    *_, rec = capture
    axial = np.array(rec.axial)
    assert axial.shape == (len(rec.t), 20)
    assert axial.min() > 0.0, (axial.min(), rec.t[int(axial.min(axis=1).argmin())])


def test_contact_forces_push_the_handle_away(capture):
    """Every reported contact force on the target points from the place into the handle (the
    vector from the contact point to the handle axis): a contact never pulls, whatever the
    model's clamps."""
    *_, rec = capture
    assert rec.push, "no contact in the capture"
    for t, i, force, inward in rec.push:
        if np.linalg.norm(force) > 1e-9:
            assert force @ inward > 0.0, (t, i, force, inward)


def test_contact_forces_reported_for_every_place(capture):
    _, _, m, _ = capture
    assert set(m["contact_count"]) == PLACES
    assert set(m["impact_force_peak_by_place_N"]) == PLACES
    assert m["impulse_total_Ns"] > 0.0 and sum(m["contact_count"].values()) > 0  # the capture touches


def _errors(path):
    """(t, e_l, l e_alpha, e_psi) from the controller's logged errors, and the grasp time."""
    log = read_log(path)
    cs = log.messages["/controller/state"]
    t = np.array([m["t"] for _, m in cs])
    e = np.array([m["e"] for _, m in cs])
    l = np.array([m["xi"]["l"] for _, m in log.messages["/tsr/state"]])[:len(t)]
    return t, e[:, 0], l * e[:, 1], e[:, 2]


def _window(path, m, t0, t1):
    t, el, ea, ep = _errors(path)
    s = (t >= t0) & (t < t1)
    assert s.sum() > 100
    return np.abs(el[s]).max(), np.abs(ea[s]).max(), np.degrees(np.abs(ep[s]).max())


def test_approach_within_bounds(capture):
    path, _, m, _ = capture
    assert m["grasp_time_s"] is not None and m["grasp_time_s"] > 30.0
    el, ea, ep = _window(path, m, 30.0, m["grasp_time_s"])
    assert el <= 0.01 and ea <= 0.01 and ep <= 4.0, (el, ea, ep)


def test_end_within_bounds(capture):
    path, _, m, _ = capture
    el, ea, ep = _window(path, m, m["duration_s"] - 5.0, m["duration_s"] + 1.0)
    assert el <= 0.05 and ea <= 0.05 and ep <= 5.0, (el, ea, ep)


def test_handle_ends_caged(capture):
    _, _, m, _ = capture
    assert m["caged"], m["capture_detail"]


def test_handle_ends_captured(capture):
    """Caged and at rest relative to the gripper: RMS relative motion over the last second
    below 0.05 m/s and 2 deg/s (the handle rattles in the cage at ~0.03 m/s)."""
    _, _, m, _ = capture
    assert m["captured"], m["capture_detail"]


def test_cage_criterion_sees_a_handle_that_left(tmp_path):
    """The criterion can fail: with the literal reading of K (docs/decisions/) ARTC brings the
    handle into the closing fingers, which push it out; at 60 s the fingers are closed and the
    handle is outside, and it was outside at steps while they were closed."""
    sc = load_scenario("vbar_capture", ["controller.name=artc", "controller.params={K_units: absolute}"])
    Simulation(sc).run(tmp_path / "literal.mcap")
    m = summarize(tmp_path / "literal.mcap")
    assert not m["caged"] and not m["captured"]
    assert "fingers closed" in m["capture_detail"] and "the handle left the cage since" in m["capture_detail"]


@pytest.mark.parametrize("contact", ["analytic", "mujoco"])
def test_artc_tracks_the_approach_better_than_tc(contact, tmp_path):
    """The chapter's claim (docs/model/tsr.md), on the approach: ARTC's l settles first (0.01 m band) and its
    yaw error is smaller. Own runs (the fixture is per variant)."""
    out = {}
    for ctrl in ("artc", "tc"):
        sc = load_scenario("vbar_capture", [f"controller.name={ctrl}", "controller.params={}",
                                            f"tsr.contact.model={contact}", "duration_s=50"])
        path = tmp_path / f"{ctrl}.mcap"
        assert Simulation(sc).run(path).status == "completed"
        m = summarize(path)
        out[ctrl] = (m["length_settle_before_grasp_s"], _window(path, m, 30.0, m["grasp_time_s"] or 50.0)[2])
    assert out["artc"][0] is not None and out["tc"][0] is not None
    assert out["artc"][0] < out["tc"][0], out
    assert out["artc"][1] < out["tc"][1], out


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
