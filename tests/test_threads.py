"""Several simulations in one process (issue 11, requirement 2): the one native passive-force
callback serves each MjData with its own simulation's forces, whatever runs beside it."""
from __future__ import annotations

import math
import threading

import mujoco
import numpy as np
import pytest

import tsrsim
from tsrsim.core import external_forces
from tsrsim.core.external_forces import ExternalForces, OrbitalForces, OrbitSettings

W = 0.001033


def _scenarios():
    return {
        # dual-arm detumble with the orbital forces on (off in the bundled file)
        "detumble": tsrsim.load_scenario("detumble", {"duration_s": 1.0, "orbit.enabled": True}),
        # TSR capture: Hill forces on every body but the target, analytic contact at every stage
        "vbar_capture": tsrsim.load_scenario("vbar_capture", {"duration_s": 1.0}),
    }


def _run(sc, progress=None):
    r = tsrsim.Simulation(sc).run(record_states=True, progress=progress)
    return r.status, r.t_end, r.states


def test_two_scenarios_in_two_threads_match_each_alone():
    scenarios = _scenarios()
    alone = {name: _run(sc) for name, sc in scenarios.items()}
    together, seen, errors = {}, [], []
    # Both runs meet once inside their loops (at their first progress call), so they overlap
    # whatever the machine's load and however long each takes to build.
    inside = threading.Barrier(len(scenarios))

    def work(name, sc):
        met = []

        def progress(t, total):
            if not met:
                met.append(inside.wait(timeout=120))
            # the number of simulations registered with the callback, while this one runs
            seen.append(external_forces._active)

        try:
            together[name] = _run(sc, progress=progress)
        except BaseException as exc:  # reported below: an exception in a thread fails nothing by itself
            errors.append(exc)

    threads = [threading.Thread(target=work, args=item) for item in scenarios.items()]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors, errors
    assert max(seen) == 2, "the two runs never overlapped: the test proved nothing"
    for name in scenarios:
        status, t_end, states = together[name]
        assert status == alone[name][0] == "completed"
        assert t_end == alone[name][1]
        assert states.shape == alone[name][2].shape
        assert np.array_equal(states, alone[name][2]), name  # bit-equal
    # the orbital forces did act: without them the capture's tether state differs
    off = _run(tsrsim.load_scenario("vbar_capture", {"duration_s": 1.0, "orbit.enabled": False}))
    assert not np.array_equal(off[2], alone["vbar_capture"][2])
    assert external_forces._active == 0 and mujoco.get_mjcb_passive() is None


def _physics(sim: tsrsim.Simulation, kick: float):
    """The capture's model and data with a velocity kick on every dof (distinct states)."""
    sim.system.reset()
    sim.data.qvel[:] += kick
    mujoco.mj_forward(sim.model, sim.data)
    return sim.model, sim.data, sim.system.external_context(sim.external)


def test_same_scenario_interleaved_in_one_thread():
    """Two simulations of one scenario stepped in turn, each physics step alternating, give
    the states each gives alone (orbital forces and analytic contact at every RK4 stage)."""
    sc = tsrsim.load_scenario("vbar_capture", {"duration_s": 1.0})
    n = 200
    kicks = (0.0, 1e-3)
    alone = []
    for kick in kicks:
        m, d, forces = _physics(tsrsim.Simulation(sc), kick)
        with forces:
            mujoco.mj_step(m, d, n)
        alone.append(np.concatenate([d.qpos, d.qvel]))
    pairs = [_physics(tsrsim.Simulation(sc), kick) for kick in kicks]
    with pairs[0][2], pairs[1][2]:
        for _ in range(n):
            for m, d, _f in pairs:
                mujoco.mj_step(m, d)
    for (m, d, _f), ref in zip(pairs, alone):
        assert np.array_equal(np.concatenate([d.qpos, d.qvel]), ref)
    assert not np.array_equal(alone[0], alone[1])


def _free_body_model():
    spec = mujoco.MjSpec()
    spec.option.gravity = [0, 0, 0]
    spec.option.timestep = 1.0
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    body = spec.worldbody.add_body(name="probe")
    body.add_freejoint()
    body.mass = 1.0
    body.inertia = [1e-3, 2e-3, 3e-3]
    body.explicitinertial = True
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0], contype=0, conaffinity=0)
    return spec.compile()


def test_rollout_threads_on_registered_datas():
    """``mujoco.rollout`` steps registered MjDatas on its own native threads (no GIL): each
    rollout equals the same steps with ``mj_step`` on one MjData."""
    from mujoco import rollout

    m = _free_body_model()
    nstep, nbatch = 600, 4
    d0 = mujoco.MjData(m)
    nstate = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    initial = np.zeros((nbatch, nstate))
    for i in range(nbatch):
        d0.qpos[:3] = (10.0 * (i + 1), 5.0, -3.0 * i)
        d0.qpos[3:7] = (math.cos(0.3 * i), math.sin(0.3 * i), 0.0, 0.0)
        d0.qvel[:] = (0.01, -0.02 * i, 0.003, 0.01 * i, 0.02, -0.01)
        mujoco.mj_getState(m, d0, initial[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    settings = OrbitSettings("exact", W)
    datas = [mujoco.MjData(m) for _ in range(2)]
    forces = [ExternalForces(m, d, OrbitalForces(m, d, settings)) for d in datas]
    with forces[0], forces[1]:
        state, _ = rollout.rollout(m, datas, initial, np.zeros((nbatch, nstep, 0)))
        ref = np.empty_like(state)
        d = datas[0]
        for i in range(nbatch):
            mujoco.mj_setState(m, d, initial[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
            for k in range(nstep):
                mujoco.mj_step(m, d)
                mujoco.mj_getState(m, d, ref[i, k], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    assert np.array_equal(state, ref)
    # and the forces acted: a force-free rollout drifts elsewhere
    free, _ = rollout.rollout(m, mujoco.MjData(m), initial, np.zeros((nbatch, nstep, 0)))
    assert np.abs(free[:, -1, 1:4] - state[:, -1, 1:4]).max() > 1e-3


def test_unregistered_data_gets_no_force_while_another_runs():
    m = _free_body_model()
    d_on, d_off, d_ref = mujoco.MjData(m), mujoco.MjData(m), mujoco.MjData(m)
    for d in (d_on, d_off, d_ref):
        d.qpos[:3] = (10.0, 5.0, 3.0)
    with ExternalForces(m, d_on, OrbitalForces(m, d_on, OrbitSettings("hill", W))):
        mujoco.mj_step(m, d_on, 100)
        mujoco.mj_step(m, d_off, 100)
    mujoco.mj_step(m, d_ref, 100)  # no callback at all
    assert np.array_equal(d_off.qpos, d_ref.qpos)
    assert not np.array_equal(d_on.qpos, d_ref.qpos)


def test_python_callback_refuses_to_share():
    m = _free_body_model()
    d1, d2 = mujoco.MjData(m), mujoco.MjData(m)
    with ExternalForces(m, d1, OrbitalForces(m, d1, OrbitSettings("hill", W))):
        with pytest.raises(RuntimeError, match="another passive-force callback"):
            with ExternalForces(m, d2, OrbitalForces(m, d2, OrbitSettings("hill", W)), native=False):
                pass
