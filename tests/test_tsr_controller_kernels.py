"""The compiled TC / ARTC step (controllers.tc, "Compiled step") against the numpy path it
replaces (``kernel=False``, the reference).

The measurement sequences are closed loops of the numpy controller on the reduced model with
the ACTUAL gripper (not the controller's nominal one), the handle on a spinning, drifting
target, and (``contact``) wrenches on two places per step from step 100. Both paths are then
driven open loop by the same measurements: every command and every value of ``state()``
must be the same bits (stronger than the 1e-12 relative asked for), at every step.
"""
from __future__ import annotations

import copy
import functools
import math
import pickle

import numpy as np
import pytest

import controllers
from controllers.allocator import ACTUATOR_NAMES, Allocator, AllocatorLimits
from controllers.artc import ARTCController, ARTCGains, rbf_from_gains
from controllers.base import TSRMeasurement
from controllers.impedance import ImpedanceFilter, ImpedanceGains
from controllers.tc import COORD_NAMES, TCController, TCGains
from controllers.tsr_reference import reference
from tsrsim.tsr.reduced_model import TSRParams, forward_dynamics, generalized_force

DT = 0.01
H = (0.0, 0.45)
NOMINAL = TSRParams(m=25.0, I_z=0.36, d_b=(0.0, 0.30), w=0.001033, rho=0.01)
ACTUAL = TSRParams(m=20.0, I_z=0.30, d_b=(0.0, 0.25), w=0.001033, rho=0.01)
X0 = np.array([198.25, math.pi / 2, 0.0, 0.0, 0.0, math.radians(5.0)])  # SPEC 1.2
XI_REF, _, _ = reference((0.08, 199.0, 0.0), np.zeros(3), np.zeros(3), NOMINAL.d_b, H)
Y0 = np.concatenate((XI_REF, np.zeros(3)))
N_STEPS = 300
SPIN = math.radians(1.15)  # target yaw rate, rad/s


def make(name: str, kernel: bool, gains=None, **kw):
    if name == "tc":
        return TCController(gains or TCGains(), NOMINAL, H, DT, kernel=kernel, **kw)
    gains = gains or ARTCGains()
    return ARTCController(gains, NOMINAL, H, DT, rbf_from_gains(gains, Y0), kernel=kernel, **kw)


def measurement(k: int, x: np.ndarray, contact: bool) -> TSRMeasurement:
    """Step k: the handle 1 m from the target's centre, which drifts at 0.01 m/s and turns at
    1.15 deg/s (exact velocity and acceleration); random wrenches on two places if ``contact``."""
    t = k * DT
    a = SPIN * t
    centre = np.array((0.0, 200.0 + 0.01 * t))
    arm = np.array((0.08 * math.cos(a) + math.sin(a), 0.08 * math.sin(a) - math.cos(a)))
    W = np.zeros((7, 3))
    if contact and k >= 100:
        rng = np.random.default_rng(k)
        for i in rng.choice(7, size=2, replace=False):
            W[i] = rng.normal(size=3) * (2.0, 2.0, 0.2)
    return TSRMeasurement(
        t=t, xi=x[:3].copy(), xid=x[3:].copy(), r_handle_O=centre + arm,
        v_handle_O=np.array((-SPIN * arm[1], 0.01 + SPIN * arm[0])), a_handle_O=-SPIN * SPIN * arm,
        psi_t=a, psid_t=SPIN, psidd_t=0.0, contact_wrench_O=W)


def _rk4(x, tau, h):
    f = lambda y: np.concatenate((y[3:], forward_dynamics(y[:3], y[3:], tau, ACTUAL)))  # noqa: E731
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@functools.lru_cache(maxsize=None)
def sequence(name: str, contact: bool) -> tuple[TSRMeasurement, ...]:
    """The measurements of a closed loop of the numpy ``name`` controller (command held)."""
    ctrl, x, out = make(name, kernel=False), X0.copy(), []
    for k in range(N_STEPS):
        m = measurement(k, x, contact)
        out.append(m)
        u = ctrl.step(m.t, m)
        tau = generalized_force(x[:3], ACTUAL, u[1:3], u[3], u[0])
        x = _rk4(_rk4(x, tau, 0.5 * DT), tau, 0.5 * DT)
    return tuple(out)


def assert_same_state(a, b, where=""):
    sa, sb = a.state(), b.state()
    assert sa.keys() == sb.keys()
    for key in sb:
        va, vb = np.asarray(sa[key]), np.asarray(sb[key])
        assert type(sa[key]) is type(sb[key]) and va.dtype == vb.dtype, (where, key)
        assert np.array_equal(va, vb), (where, key, va, vb)


def assert_same_internals(a, b):
    assert np.array_equal(a.impedance.e, b.impedance.e)
    assert np.array_equal(a.impedance.e_dot, b.impedance.e_dot)
    assert a.impedance._at_rest == b.impedance._at_rest
    assert np.array_equal(a.allocator.saturated, b.allocator.saturated)
    if isinstance(a, ARTCController):
        assert np.array_equal(a.Theta_hat, b.Theta_hat)


def run_both(a, b, seq):
    for k, m in enumerate(seq):
        ua, ub = a.step(m.t, m), b.step(m.t, m)
        assert np.array_equal(ua, ub), (k, ua, ub)
        assert_same_state(a, b, k)
    assert_same_internals(a, b)


# --------------------------------------------------------------------------- agreement
@pytest.mark.parametrize("contact", [False, True], ids=["free", "contact"])
@pytest.mark.parametrize("name", ["tc", "artc"])
def test_kernel_is_the_numpy_law_bit_for_bit(name, contact):
    seq = sequence(name, contact)
    kern, ref = make(name, kernel=True), make(name, kernel=False)
    assert kern._kargs is not None and ref._kargs is None  # each runs the path it names
    run_both(kern, ref, seq)
    # the sequence exercises what it should: the impedance moved (or not), ARTC adapted
    assert kern.impedance._at_rest is not contact
    if contact:
        assert np.abs(kern.impedance.e).max() > 1e-4
    if name == "artc":
        assert kern.state()["Theta_hat_norm"] > 0.0
    # a second pass after reset() is the same again (reset restores every state)
    kern.reset()
    ref.reset()
    run_both(kern, ref, seq[:50])


def test_switching_paths_mid_run_changes_nothing():
    """Both paths share the state: kernel, numpy, kernel again == numpy throughout."""
    seq = sequence("artc", True)
    mixed, ref = make("artc", kernel=True), make("artc", kernel=False)
    for k, m in enumerate(seq):
        if k in (90, 160):
            mixed.kernel = not mixed.kernel
        assert np.array_equal(mixed.step(m.t, m), ref.step(m.t, m)), k
    assert mixed.kernel and mixed._kargs is not None
    assert_same_state(mixed, ref)
    assert_same_internals(mixed, ref)


@pytest.mark.parametrize("name", ["tc", "artc"])
def test_limits_saturate_identically(name):
    lim = AllocatorLimits(T_min=2.0, T_max=2.5, F_max=0.6, tau_max=0.03)
    seq = sequence(name, True)
    kern = make(name, kernel=True, allocator=Allocator(NOMINAL, lim))
    ref = make(name, kernel=False, allocator=Allocator(NOMINAL, lim))
    flags = np.zeros(3, dtype=bool)
    for k, m in enumerate(seq):
        assert np.array_equal(kern.step(m.t, m), ref.step(m.t, m)), k
        assert np.array_equal(kern.allocator.saturated, ref.allocator.saturated), k
        flags |= kern.allocator.saturated
    assert flags.all()  # every limit acted at some step
    assert_same_state(kern, ref)


def test_allocator_model_other_than_the_nominal():
    """The allocation uses its own model (here an off-axis d_b), not the controller's."""
    alloc = lambda: Allocator(TSRParams(m=25.0, I_z=0.36, d_b=(0.04, 0.31), rho=0.01))  # noqa: E731
    kern, ref = make("tc", True, allocator=alloc()), make("tc", False, allocator=alloc())
    run_both(kern, ref, sequence("tc", True)[:120])


@pytest.mark.parametrize("gains", [
    ARTCGains(rbf_levels=3),
    ARTCGains(rbf_centres="random", rbf_neurons=20, rbf_seed=4, rbf_sigma=1.0),
    ARTCGains(eta_delta=(0.5, 0.0, 0.1), epsilon=(0.01, 0.002, 0.05), F_rho=0.2, k_rho=0.0),
    ARTCGains(k_rho=50.0, F_rho=5.0),
], ids=["grid3", "random", "robust", "leaky"])
def test_other_artc_gains_and_networks(gains):
    seq = sequence("artc", True)[:150]
    run_both(make("artc", True, gains=gains), make("artc", False, gains=gains), seq)


def test_other_impedance_and_tc_gains():
    imp = lambda: ImpedanceFilter(ImpedanceGains(M_d=(2.0, 0.5, 1.0), B_d=(40.0, 2.0, 0.0),  # noqa: E731
                                                 K_d=(200.0, 1.0, 4.0)), DT)
    gains = TCGains(Lambda=(1.0, 2.0, 0.3), K=(5.0, 0.1, 2.0))
    run_both(make("tc", True, gains=gains, impedance=imp()), make("tc", False, gains=gains, impedance=imp()),
             sequence("tc", True))


def test_registry_controllers_run_compiled():
    ctx = controllers.ControllerContext(
        system="tsr", coord_names=COORD_NAMES, actuator_names=ACTUATOR_NAMES, control_dt=DT,
        params={"K_d": 50.0, "T_min": 2.0}, initial=measurement(0, X0, False),
        extra={"nominal": {"m": 25.0, "I_z": 0.36, "d_b": (0, 0.30), "rho": 0.01, "w": 0.001033}, "h": H})
    for name in ("tc", "artc"):
        ctrl = controllers.make(name, ctx)
        assert ctrl.kernel and ctrl._kargs is not None
        ref = controllers.make(name, ctx)
        ref.kernel = False
        run_both(ctrl, ref, sequence(name, True)[:120])


# ------------------------------------------------------------------- errors, fallbacks
def _errors(ctrl, m):
    try:
        ctrl.step(m.t, m)
    except Exception as exc:  # noqa: BLE001 - the type and message are compared
        return type(exc), str(exc)
    return None


@pytest.mark.parametrize("case", ["l_r", "l_zero", "l_negative", "xi_shape", "wrench_shape"])
@pytest.mark.parametrize("name", ["tc", "artc"])
def test_errors_are_the_numpy_paths(name, case):
    """Same exception, same message, same state left behind (the side effects before it)."""
    seq = sequence(name, case != "l_r")  # l_r = 0 exactly needs x_d = the handle: no contact
    kern, ref = make(name, True), make(name, False)
    run_both(kern, ref, seq[:120])
    good = seq[120]
    bad = {
        "l_r": dict(r_handle_O=np.array((0.0, 0.75)), psi_t=0.0, v_handle_O=np.zeros(2)),
        "l_zero": dict(xi=np.array((0.0, 1.5, 0.1))),
        "l_negative": dict(xi=np.array((-3.0, 1.5, 0.1))),
        "xi_shape": dict(xid=np.zeros(2)),
        "wrench_shape": dict(contact_wrench_O=np.ones((6, 3))),
    }[case]
    m = TSRMeasurement(**{**good.__dict__, **bad})
    got, want = _errors(kern, m), _errors(ref, m)
    assert want is not None and got == want
    assert_same_state(kern, ref)
    assert_same_internals(kern, ref)


def test_fallbacks_to_the_numpy_path():
    class Damped(TCController):
        def _add_terms(self, xi, xid, r, Q):
            Q -= 0.1 * xid

    class Filter(ImpedanceFilter):
        pass

    assert Damped(TCGains(), NOMINAL, H, DT)._kargs is None
    assert make("tc", True, impedance=Filter(ImpedanceGains(), DT))._kargs is None
    # measurement fields as sequences run compiled; handle vectors the kernel does not take (a
    # column) go to the numpy path, which decides what they mean (here: an error)
    kern, ref = make("tc", True), make("tc", False)
    seq = sequence("tc", True)
    for k, m in enumerate(seq[:120]):
        if k % 2:
            m = TSRMeasurement(**{**m.__dict__, **{f: getattr(m, f).tolist() for f in (
                "xi", "xid", "r_handle_O", "v_handle_O", "a_handle_O", "contact_wrench_O")}})
        assert np.array_equal(kern.step(m.t, m), ref.step(m.t, m)), k
    assert_same_state(kern, ref)
    m = seq[120]
    m = TSRMeasurement(**{**m.__dict__, "r_handle_O": m.r_handle_O[:, None]})
    got, want = _errors(kern, m), _errors(ref, m)
    assert want is not None and got == want
    assert_same_state(kern, ref)
    assert_same_internals(kern, ref)


def test_assigned_weights_and_filter_state_are_used():
    """Theta_hat and the filters' e, e_dot stay assignable (copied into the kernels' buffers)."""
    seq = sequence("artc", True)
    kern, ref = make("artc", True), make("artc", False)
    run_both(kern, ref, seq[:110])
    W = np.random.default_rng(1).normal(scale=0.01, size=kern.Theta_hat.shape)
    for c in (kern, ref):
        c.Theta_hat = W
        c.impedance.e = 0.01
        c.impedance.e_dot = np.full((7, 3), -0.02)
    assert np.array_equal(kern.Theta_hat, W) and kern.impedance.e[3, 1] == 0.01
    run_both(kern, ref, seq[110:160])


def test_copies_keep_running_identically():
    seq = sequence("artc", True)
    ctrl, ref = make("artc", True), make("artc", False)
    run_both(ctrl, ref, seq[:130])
    for twin in (copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl))):
        assert twin._kargs is not None and twin._S is not ctrl._S
        assert np.shares_memory(twin._x_d, twin._S) and np.shares_memory(twin.impedance.e, twin.impedance._z)
        run_both(twin, copy.deepcopy(ref), seq[130:180])
    run_both(ctrl, ref, seq[130:180])  # the originals were not touched by their copies


def test_simulation_states_identical():
    """In the simulation (real measurements, the command applied): the same trajectory, bit
    for bit (1 s here; the 60 s captures, contact phase included, are too)."""
    from tsrsim.scenario import load_scenario
    from tsrsim.sim import Simulation

    sc = load_scenario("vbar_capture", ["controller.name=artc", "controller.params={}", "duration_s=1"])
    states = []
    for kernel in (True, False):
        sim = Simulation(sc)
        sim.controller.kernel = kernel
        assert (sim.controller._kargs is not None) == kernel
        res = sim.run(None, record_states=True)
        assert res.status == "completed"
        states.append(np.array(res.states))
    assert np.array_equal(states[0], states[1])
