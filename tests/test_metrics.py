"""Summary metrics computed during the run (tsrsim.analysis.summary, systems/<name>/metrics.py).

* The live summary (``RunResult.summary``, fed chunk by chunk while the log is written) equals
  ``summarize`` of the log it wrote, for both systems, with chunks small enough that the
  batches straddle control steps.
* Metrics against independent computations: the initial kinetic energy from MuJoCo's mass
  matrix; torque peaks and total variation from the whole logged arrays; the TSR contact,
  grasp and convergence metrics of a synthetic log against a whole-array computation.
* A system plug-in without metrics gets the common ones.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tsrsim import systems
from tsrsim.analysis.summary import RUN_END_METADATA, summarize
from tsrsim.core.loop import Simulation
from tsrsim.io.log import LogWriter, read_log
from tsrsim.scenario import load_scenario


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("metrics")
    out = {}
    for name, duration in (("detumble", 3.0), ("vbar_capture", 1.0)):
        sc = load_scenario(name, ["log.chunk_size_bytes=4096"])
        res = Simulation(sc).run(d / f"{name}.mcap", duration=duration)
        assert res.status == "completed"
        out[name] = res
    return out


@pytest.mark.parametrize("name", ["detumble", "vbar_capture"])
def test_live_summary_equals_the_summary_of_its_log(runs, name):
    res = runs[name]
    live = res.summary
    assert live is not None and live["status"] == "completed" and live["truncated"] is False
    assert summarize(res.log_path) == live
    assert read_log(res.log_path).metadata[RUN_END_METADATA] == {"status": "completed"}


def test_run_without_a_log_has_no_summary():
    res = Simulation(load_scenario("detumble")).run(None, duration=0.05)
    assert res.summary is None


def test_dual_arm_metrics_against_independent_computations(runs):
    res = runs["detumble"]
    m = res.summary
    # The initial kinetic energy: MuJoCo's own (mjENBL_ENERGY) at the initial state.
    sim = Simulation(load_scenario("detumble"))
    sim.system.reset()
    sim.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    mujoco.mj_forward(sim.model, sim.data)
    assert m["energy_initial_J"] == pytest.approx(sim.data.energy[1], rel=1e-9)
    # Torque peaks and total variation over the whole logged command arrays.
    log = read_log(res.log_path)
    names = list(log.first("/dual_arm/command")[1]["u"])
    t, cols = log.columns("/dual_arm/command", [f"u.{n}" for n in names])
    u = np.stack(cols, axis=1)
    for i, n in enumerate(names):
        assert m["torque_peak"][n] == np.max(np.abs(u[:, i]))
        tv = np.sum(np.abs(np.diff(u[:, i]))) / (t[-1] - t[0])
        assert m["torque_total_variation"][n] == pytest.approx(tv, rel=1e-12, abs=1e-300)
    _, Lz = log.series("/dual_arm/momentum", "L_z")
    assert m["momentum_reduction"] == pytest.approx(1 - abs(Lz[-1]) / abs(Lz[0]), rel=1e-15)
    assert m["duration_s"] == pytest.approx(3.0)


# --------------------------------------------------------------------------- synthetic TSR log
_PLACES = ("a0a1", "a1a2", "b0b1", "b1b2", "c0c1", "c1c2", "front_plane")


def _synthetic_tsr_log(path, n=900, dt_ns=10_000_000, seed=3):
    """A TSR-shaped log: random target motion and tension, controller errors that settle,
    contacts that come and go (a grasp at step 500); small chunks (batches straddle steps)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt_ns * 1e-9
    e = np.stack([0.5 * np.exp(-t / 2.0) * np.cos(3 * t), -0.2 * np.exp(-t) * np.sin(5 * t + 0.3),
                  0.1 * np.exp(-t / 3.0)], axis=1)
    e[rng.integers(0, n, 5), 0] += 0.05  # late excursions
    r = np.cumsum(rng.normal(0, 1e-3, (n, 3)), axis=0)
    yaw = np.cumsum(rng.normal(0.01, 1e-3, n))
    T = rng.uniform(0, 50, n)
    F = rng.normal(0, 1, (n, len(_PLACES), 3)) * (rng.random((n, len(_PLACES), 1)) < 0.3)
    F[:500, :4] = 0.0  # no closing-finger touch before the grasp
    F[500, 0] = (0.3, 0.1, 0.0)
    F[:, 6] = 0.0
    w = LogWriter(path, chunk_size=3000, flush_every_s=0.37)
    w.add_metadata("tsrsim", {"scenario": "synthetic", "system": "tsr", "controller": "x"})
    live = systems.load(systems.get("tsr").metrics)(w.metadata)
    w.tap(live.update, live.wants())
    xi = dict.fromkeys(("l", "alpha", "psi"), 0.0)
    ch = {
        "/tsr/state": w.channel("/tsr/state", "s.S", {}, fields={"t": 0.0, "xi": xi}),
        "/tsr/target": w.channel("/tsr/target", "s.T", {}, fields={"t": 0.0, "r_O": [0.0] * 3, "psi_t": 0.0}),
        "/tsr/command": w.channel("/tsr/command", "s.C", {}, fields={"t": 0.0, "T": 0.0}),
        "/controller/state": w.channel("/controller/state", "s.K", {}, fields={"t": 0.0, "e": [0.0] * 3}),
        "/tsr/contact": w.channel("/tsr/contact", "s.F", {}),
        "/tsr/capture": w.channel("/tsr/capture", "s.P", {}),
    }
    for k in range(n):
        tn, tk = k * dt_ns, float(t[k])
        w.write(ch["/tsr/state"], tn, {"t": tk, "xi": xi})
        w.write(ch["/tsr/target"], tn, {"t": tk, "r_O": r[k], "psi_t": float(yaw[k])})
        w.write(ch["/tsr/command"], tn, {"t": tk, "T": float(T[k])})
        w.write(ch["/controller/state"], tn, {"t": tk, "e": e[k]})
        w.write(ch["/tsr/contact"], tn, {"t": tk, "F_N": dict(zip(_PLACES, F[k].tolist())),
                                         "active": {p: bool(np.any(F[k, i])) for i, p in enumerate(_PLACES)}})
    w.write(ch["/tsr/capture"], (n - 1) * dt_ns, {"t": float(t[-1]), "captured": True, "caged": True, "detail": "ok"})
    w.close()
    return live, t, e, r, yaw, T, F


def _settle(t, err, band):
    outside = ~(np.abs(err) <= band)
    if not outside.any():
        return float(t[0])
    return None if outside[-1] else float(t[np.nonzero(outside)[0][-1] + 1])


def test_tsr_metrics_of_a_synthetic_log_against_whole_array_computation(tmp_path):
    live, t, e, r, yaw, T, F = _synthetic_tsr_log(tmp_path / "s.mcap")
    m = summarize(tmp_path / "s.mcap")
    from tsrsim.analysis.summary import assemble

    assert assemble(read_log(tmp_path / "s.mcap").metadata, live, truncated=False, status=None) == m
    grasp = float(t[500])
    assert m["grasp_time_s"] == grasp
    assert m["duration_s"] == t[-1] - t[0]
    assert m["target_yaw_final_deg"] == pytest.approx(math.degrees(yaw[-1] - yaw[0]), rel=1e-12)
    assert m["target_max_displacement_m"] == np.max(np.linalg.norm(r - r[0], axis=1))
    assert (m["tension_min_N"], m["tension_max_N"]) == (T.min(), T.max())
    bands = (0.01, math.radians(0.01), math.radians(0.01))
    for i, key in enumerate(("length", "alpha", "psi")):
        assert m[f"{key}_settle_time_s"] == _settle(t, e[:, i], bands[i])
        assert m[f"{key}_settle_before_grasp_s"] == _settle(t[:500], e[:500, i], bands[i])
    assert m["psi_error_at_grasp_deg"] == pytest.approx(math.degrees(e[499, 2]), rel=1e-12)
    assert m["length_steady_error_m"] == pytest.approx(np.mean(np.abs(e[t >= t[-1] - 5.0, 0])), rel=1e-12)
    mag = np.linalg.norm(F[:, :, :2], axis=2)
    active = mag > 0
    onsets = active[1:] & ~active[:-1]
    counts = onsets.sum(axis=0) + active[0]
    assert m["contact_count"] == dict(zip(_PLACES, counts.tolist()))
    assert m["contact_count_after_20s"] == dict(zip(_PLACES, onsets[t[1:] >= 20.0].sum(axis=0).tolist()))
    assert m["impact_force_peak_N"] == mag.max()
    total = np.linalg.norm(F[:, :, :2].sum(axis=1), axis=1)
    assert m["force_rms_N"] == pytest.approx(np.sqrt(np.mean(total**2)), rel=1e-12)
    assert m["impulse_total_Ns"] == pytest.approx(np.sum(mag.sum(axis=1) * np.diff(t, append=t[-1])), rel=1e-12)
    assert (m["captured"], m["caged"], m["capture_detail"]) == (True, True, "ok")


def test_a_system_without_metrics_gets_the_common_ones(tmp_path):
    systems.register(systems.SystemPlugin(name="box_no_metrics", summary="a box", config=object, system="x:y"))
    try:
        path = tmp_path / "box.mcap"
        with LogWriter(path, chunk_size=2048, flush_every_s=0.1) as w:
            w.add_metadata("tsrsim", {"scenario": "box", "system": "box_no_metrics", "controller": "none"})
            cid = w.channel("/box_no_metrics/command", "b.C", {}, fields={"t": 0.0, "u": {"thrust": 0.0, "spin": 0.0}})
            u = np.array([[math.sin(k / 7.0), (-1.0) ** k * k / 100] for k in range(250)])
            for k in range(250):
                w.write(cid, k * 10_000_000, {"t": k * 0.01, "u": {"thrust": u[k, 0], "spin": u[k, 1]}})
            w.add_metadata(RUN_END_METADATA, {"status": "interrupted"})
        m = summarize(path)
    finally:
        systems._REGISTRY.pop("box_no_metrics")
    assert m["status"] == "interrupted" and m["truncated"] is False
    assert m["duration_s"] == pytest.approx(2.49, rel=1e-12)
    assert m["command_peak"] == {"thrust": np.max(np.abs(u[:, 0])), "spin": 2.49}
    tv = np.sum(np.abs(np.diff(u, axis=0)), axis=0) / 2.49
    assert m["command_total_variation"]["spin"] == pytest.approx(tv[1], rel=1e-12)
    assert m["command_total_variation"]["thrust"] == pytest.approx(tv[0], rel=1e-12)
