"""The compiled TDE / TDE-ASMC kernels against the numpy reference of the same law.

``TDEController.step`` runs one numba kernel per step; ``_reference_step`` is the numpy
implementation it replaced, kept as the reference (``kernel=False`` makes ``step`` use it).
Each test replays one measurement sequence through a kernel controller and a reference
controller built with the same gains and asserts that commands and ``state()`` agree to
1e-12 relative (in practice they are bit-identical), over a few hundred steps of:

* the measurements of a short closed-loop ``detumble`` run (MuJoCo, tde_asmc, tuned, exact
  accelerations, so that each measurement carries the simulator's qdd), and
* synthetic smooth signals with a short detumble time, so that both branches of the quintic
  desired motion (t < T_d and t >= T_d) and non-quintic ``desired`` objects are exercised;

for both controllers, both gain sets (``seed`` and ``tuned``), both acceleration sources,
without and with a torque-limited ``record_applied``; plus the error paths, reset, and the
mixing of kernel and reference steps on one controller.
"""
from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest

from controllers import JointMeasurement
from controllers.desired_motion import QuinticRateDecay
from controllers.tde import COORD_NAMES, TDEController, TDEGains
from controllers.tde_asmc import TDEASMCController, TDEASMCGains

N = 7
RTOL = 1e-12
CONTROLLERS = ("tde", "tde_asmc")
GAIN_SETS = ("seed", "tuned")
ACCELERATIONS = ("finite_difference", "exact")


def assert_close(actual, expected, what=""):
    """|actual - expected| <= 1e-12 max|expected| (per vector; NaN where NaN)."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape, what
    assert np.array_equal(np.isnan(actual), np.isnan(expected)), what
    ok = ~np.isnan(expected)
    scale = np.max(np.abs(expected[ok]), initial=0.0)
    err = np.max(np.abs(actual[ok] - expected[ok]), initial=0.0)
    assert err <= RTOL * scale, f"{what}: max |difference| {err:.3e} > {RTOL:g} x {scale:.3e}"


def assert_same_state(kernel_ctrl, ref_ctrl, what=""):
    st, ref = kernel_ctrl.state(), ref_ctrl._reference_state()
    assert list(st) == list(ref), what
    for key in ref:
        assert_close(st[key], ref[key], f"{what} state[{key!r}]")


# ------------------------------------------------------------------------ measurements
@pytest.fixture(scope="module")
def sim_run():
    """The (t, measurement) pairs of 1.5 s of ``detumble`` (tde_asmc, tuned, exact qdd, so
    that the measurements carry the simulator's accelerations): 300 steps."""
    from tsrsim.scenario import load_scenario
    from tsrsim.sim import recorded_measurements

    res, seen = recorded_measurements(
        load_scenario("detumble", ["duration_s=1.5", "controller.params.acceleration=exact"]))
    assert res.status == "completed" and len(seen) == 300
    assert all(m.qdd is not None and np.isfinite(m.qdd).all() for _, m in seen)
    return seen


def synthetic_measurements(n_steps=400, L=0.005):
    """Smooth q, qd (qd = dq/dt) and qdd = dqd/dt, (t, JointMeasurement) per step."""
    i = np.arange(N)
    w, a, ph = 0.7 + 0.3 * i, 0.2 + 0.05 * i, 0.4 * i
    out = []
    for k in range(n_steps):
        t = k * L
        q = 0.3 * i - 1.0 + a * np.sin(w * t + ph)
        qd = a * w * np.cos(w * t + ph)
        qdd = -a * w * w * np.sin(w * t + ph)
        out.append((t, JointMeasurement(t, q, qd, qdd, COORD_NAMES)))
    return out


def controller_pair(name, gain_set, acceleration):
    """(kernel, reference) controllers that ``detumble`` builds with these parameters."""
    from tsrsim.scenario import load_scenario
    from tsrsim.sim import Simulation

    sc = load_scenario("detumble", [f"controller.name={name}", f"controller.params.gain_set={gain_set}",
                                    f"controller.params.acceleration={acceleration}"])
    kern = Simulation(sc).controller
    ref = type(kern)(kern.gains, kern.desired, kern.control_dt, kern.n,
                     H_matrix=kern._H if kern._H_full else None, kernel=False)
    assert kern.kernel and not ref.kernel and ref.step == ref._reference_step
    return kern, ref


def replay(kern, ref, seq, limit=None, what=""):
    """Step both through ``seq``; compare every command and state after every step.

    With ``limit`` (N m per axis), both are told the saturated command (``record_applied``).
    Returns the commands (steps, n) and the largest switching gain k seen (0 for TDE).
    """
    kern.reset()
    ref.reset()
    taus, k_max = [], 0.0
    for t, m in seq:
        tau_k, tau_r = kern.step(t, m), ref.step(t, m)
        assert_close(tau_k, tau_r, f"{what} tau at t = {t}")
        assert_same_state(kern, ref, f"{what} t = {t}")
        if limit is not None:  # the plant saturates: tell the law what acted
            kern.record_applied(np.clip(tau_k, -limit, limit))
            ref.record_applied(np.clip(tau_r, -limit, limit))
        taus.append(tau_k)
        k_max = max(k_max, float(np.max(kern.state().get("k", 0.0))))
    return np.array(taus), k_max


def replay_both(kern, ref, seq, limited, what):
    """:func:`replay` without limit; if ``limited``, again with half the largest |command|
    of each axis as torque limit (so that the limit binds on every axis)."""
    taus, k_max = replay(kern, ref, seq, None, what)
    assert np.isfinite(taus).all()
    if limited:
        limit = 0.5 * np.abs(taus).max(axis=0)
        taus_lim, _ = replay(kern, ref, seq, limit, what + " (torque-limited)")
        assert not np.array_equal(taus_lim, taus)  # the applied torque took part
    return k_max


# ------------------------------------------------------------------------------- tests
@pytest.mark.parametrize("limited", [False, True], ids=["unlimited", "torque_limited"])
@pytest.mark.parametrize("acceleration", ACCELERATIONS)
@pytest.mark.parametrize("gain_set", GAIN_SETS)
@pytest.mark.parametrize("name", CONTROLLERS)
def test_kernel_matches_reference_on_detumble_measurements(sim_run, name, gain_set, acceleration, limited):
    seen = sim_run
    kern, ref = controller_pair(name, gain_set, acceleration)
    assert kern._H_full == (gain_set == "tuned")  # seed: diagonal H_bar; tuned: full matrix
    k_max = replay_both(kern, ref, seen, limited, f"{name}/{gain_set}/{acceleration}")
    assert (k_max > 0.0) == (name == "tde_asmc")  # the adaptive term took part


@pytest.mark.parametrize("limited", [False, True], ids=["unlimited", "torque_limited"])
@pytest.mark.parametrize("acceleration", ACCELERATIONS)
@pytest.mark.parametrize("gain_set", GAIN_SETS)
@pytest.mark.parametrize("name", CONTROLLERS)
def test_kernel_matches_reference_on_synthetic_signals(name, gain_set, acceleration, limited):
    """400 steps of 5 ms with T_d = 0.8 s: the quintic's both branches, k through 0."""
    seq = synthetic_measurements()
    cls, gains_cls = {"tde": (TDEController, TDEGains), "tde_asmc": (TDEASMCController, TDEASMCGains)}[name]
    if name == "tde_asmc":
        gains = TDEASMCGains.from_params({"gain_set": gain_set, "acceleration": acceleration,
                                          "k0": np.linspace(0.0, 0.3, N)})
    else:
        gains = gains_cls(acceleration=acceleration, **({"inertia_estimate": "nominal_model", "H_bar_scale": 0.05}
                                                        if gain_set == "tuned" else {}))
    H = None
    if gain_set == "tuned":
        rng = np.random.default_rng(3)
        A = rng.standard_normal((N, N))
        H = 0.05 * (A @ A.T + N * np.eye(N))  # a full, symmetric positive-definite estimate
    t0, m0 = seq[0]
    desired = QuinticRateDecay(m0.q + 0.01, m0.qd - 0.02, 0.8)
    kern = cls(gains, desired, 0.005, H_matrix=H)
    ref = cls(gains, desired, 0.005, H_matrix=H, kernel=False)
    k_max = replay_both(kern, ref, seq, limited, f"synthetic {name}/{gain_set}/{acceleration}")
    assert (k_max > 0.0) == (name == "tde_asmc")
    assert seq[-1][0] > desired.T_d
    np.testing.assert_array_equal(kern.state()["qd_d"], 0.0)  # past T_d


class _EvaluateOnly:
    """A desired motion with ``evaluate`` only (evaluated in Python, then the kernel)."""

    def __init__(self, q0):
        self.q0 = np.asarray(q0, float)

    def evaluate(self, t):
        return self.q0 + 0.1 * np.sin(t), 0.1 * np.cos(t), -0.1 * np.sin(t)


class _SubclassedQuintic(QuinticRateDecay):
    """Not exactly QuinticRateDecay: uses its evaluate_into from Python."""


@pytest.mark.parametrize("desired_kind", ["evaluate_only", "evaluate_into"])
@pytest.mark.parametrize("name", CONTROLLERS)
def test_kernel_with_a_python_desired_motion(name, desired_kind):
    seq = synthetic_measurements(250)
    m0 = seq[0][1]
    desired = _EvaluateOnly(m0.q) if desired_kind == "evaluate_only" else _SubclassedQuintic(m0.q, m0.qd, 0.6)
    cls, gains = (TDEController, TDEGains()) if name == "tde" else (TDEASMCController, TDEASMCGains())
    kern, ref = cls(gains, desired, 0.005), cls(gains, desired, 0.005, kernel=False)
    assert kern._desired_in_python
    replay_both(kern, ref, seq, True, f"{name}/{desired_kind}")


@pytest.mark.parametrize("name", CONTROLLERS)
def test_mixing_kernel_and_reference_steps_and_reset(name):
    """Both paths share one state: alternating them equals the reference alone; reset()
    mid-run and integer times behave as in the reference."""
    seq = synthetic_measurements(120)
    cls, gains = (TDEController, TDEGains()) if name == "tde" else (TDEASMCController, TDEASMCGains())
    desired = QuinticRateDecay(seq[0][1].q, seq[0][1].qd, 0.4)
    mixed, ref = cls(gains, desired, 0.005), cls(gains, desired, 0.005, kernel=False)
    for j, (t, m) in enumerate(seq):
        if j == 70:
            mixed.reset()
            ref.reset()
        t = 0 if t == 0.0 else t  # an int time at the first step
        step = mixed.step if j % 2 else mixed._reference_step
        assert_close(step(t, m), ref.step(t, m), f"step {j}")
        assert_same_state(mixed, ref, f"step {j}")


@pytest.mark.parametrize("name", CONTROLLERS)
def test_copies_keep_the_shared_state(name):
    seq = synthetic_measurements(60)
    cls, gains = (TDEController, TDEGains()) if name == "tde" else (TDEASMCController, TDEASMCGains())
    desired = QuinticRateDecay(seq[0][1].q, seq[0][1].qd, 1.0)
    a = cls(gains, desired, 0.005)
    for t, m in seq[:30]:
        a.step(t, m)
    b, c = copy.deepcopy(a), pickle.loads(pickle.dumps(a))
    for t, m in seq[30:]:
        tau = a.step(t, m)
        np.testing.assert_array_equal(b.step(t, m), tau)
        np.testing.assert_array_equal(c.step(t, m), tau)
    for key, value in a.state().items():
        np.testing.assert_array_equal(b.state()[key], value)
        np.testing.assert_array_equal(c.state()[key], value)


def test_state_returns_independent_copies():
    seq = synthetic_measurements(3)
    c = TDEASMCController(TDEASMCGains(), QuinticRateDecay(seq[0][1].q, seq[0][1].qd, 1.0), 0.005)
    for t, m in seq:
        c.step(t, m)
    st = c.state()
    assert list(st) == ["e", "e_dot", "s", "q_d", "qd_d", "qdd_d", "Gamma_hat", "qdd_prev", "k", "k_dot", "sgn_delta"]
    before = {k: v.copy() for k, v in st.items()}
    for v in st.values():
        v += 1.0
    for k, v in c.state().items():
        np.testing.assert_array_equal(v, before[k])
    assert set(c.log_keys) <= set(st)


def _outcome(fn):
    try:
        return ("ok", fn())
    except Exception as exc:  # noqa: BLE001 - the type and message are compared
        return (type(exc).__name__, str(exc))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_error_paths_match_the_reference(name):
    """Same exception and message, and the same state afterwards, for each rejected step."""
    seq = synthetic_measurements(5)
    L = 0.005
    cls, gcls = (TDEController, TDEGains) if name == "tde" else (TDEASMCController, TDEASMCGains)
    q, qd, qdd = seq[1][1].q, seq[1][1].qd, seq[1][1].qdd
    bad_steps = [
        (L * 0.6, JointMeasurement(L * 0.6, q, qd, qdd)),  # wrong period
        (L, JointMeasurement(L, q, qd, None)),  # exact: no qdd
        (L, JointMeasurement(L, q, qd, qdd[:3])),  # exact: wrong qdd shape
        (L * 0.6, JointMeasurement(L * 0.6, q, qd, None)),  # both: the period is reported
        (L, JointMeasurement(L, q[:6], qd[:6])),  # wrong shape
        (math.nan, JointMeasurement(math.nan, q, qd, qdd)),  # NaN time: the quintic rejects it
    ]
    for acceleration in ACCELERATIONS:
        gains = gcls(acceleration=acceleration)
        for desired in (QuinticRateDecay(q, qd, 1.0), _EvaluateOnly(q)):
            kern, ref = cls(gains, desired, L), cls(gains, desired, L, kernel=False)
            # first step: names are checked, negative time rejected by the quintic
            for t, m in [(0.0, JointMeasurement(0.0, q, qd, None, ("x",) * N)),
                         (-L, JointMeasurement(-L, q, qd, qdd, COORD_NAMES))]:
                rk, rr = _outcome(lambda: kern.step(t, m)), _outcome(lambda: ref.step(t, m))
                if rr[0] == "ok":
                    assert_close(rk[1], rr[1])
                    kern.reset()
                    ref.reset()
                else:
                    assert rk == rr
            t0, m0 = seq[0]
            assert_close(kern.step(t0, m0), ref.step(t0, m0))
            for t, m in bad_steps:
                rk, rr = _outcome(lambda: kern.step(t, m)), _outcome(lambda: ref.step(t, m))
                if rr[0] == "ok":  # (e.g. no qdd in FD mode; NaN time with the Python desired)
                    assert rk[0] == "ok"
                    assert_close(rk[1], rr[1])
                    kern.reset(), ref.reset()
                    kern.step(t0, m0), ref.step(t0, m0)
                    continue
                assert rk == rr, (acceleration, type(desired).__name__, t)
                assert_same_state(kern, ref, f"after {rr}")
            assert_close(kern.step(L, seq[1][1]), ref.step(L, seq[1][1]))  # still usable
            with pytest.raises(ValueError, match="tau_applied"):
                kern.record_applied(np.zeros(3))
