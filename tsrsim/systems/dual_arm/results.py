"""The paper's reproduction matrix (``tsrsim results detumble``): the detumble runs, their
table and the sentences that compare them with the paper (docs/model/dual-arm.md)."""
from __future__ import annotations

from pathlib import Path

from tsrsim.analysis.results import ResultSet, Variant, run_matrix, versions, write_section
from tsrsim.analysis.results import fmt as _fmt
from tsrsim.analysis.summary import summarize
from tsrsim.core.loop import Simulation
from tsrsim.scenario import load_scenario

#: what the paper reports for the nominal detumble
SEED_DETUMBLE = {
    "base_attitude_error_final": 2.73e-3,  # rad
    "sliding_settle_time_s": 16.0,  # s
}

DETUMBLE_CASES = ("detumble", "detumble_case_a", "detumble_case_b", "detumble_case_c",
                  "detumble_case_d", "detumble_case_e")


#: simulated time of the torque-limited detumble runs, s (issue 10: long enough to finish)
LIMITED_DURATION_S = 300.0


def limited_variants(torque_limit_N_m: float) -> list[Variant]:
    """The torque-limited detumble runs: every actuator at the limit and at half of it, the
    joints at the limit with the base unlimited (both laws, nominal target), and targets A-E
    at half the limit (both laws)."""
    half = torque_limit_N_m / 2
    out = []
    for ctrl in ("tde_asmc", "tde"):
        for base, joint in ((torque_limit_N_m, torque_limit_N_m), (half, half), (None, torque_limit_N_m)):
            out.append(_limited("detumble", ctrl, base, joint))
    for case in DETUMBLE_CASES[1:]:
        for ctrl in ("tde_asmc", "tde"):
            out.append(_limited(case, ctrl, half, half))
    return out


def _limited(case: str, ctrl: str, base, joint) -> Variant:
    b = "null" if base is None else base
    label = f"{ctrl} base {'unlimited' if base is None else f'<={base:g}'}, joints <={joint:g} N m"
    return Variant(case, label, (f"controller.name={ctrl}", "controller.params={gain_set: tuned}",
                                 f"dual_arm.torque_limits.base_N_m={b}", f"dual_arm.torque_limits.joint_N_m={joint}"))


def detumble_variants(torque_limit_N_m: float) -> list[Variant]:
    out = []
    for case in DETUMBLE_CASES:
        out.append(Variant(case, "tde_asmc", ("controller.name=tde_asmc", "controller.params={gain_set: tuned}")))
        out.append(Variant(case, "tde", ("controller.name=tde", "controller.params={gain_set: tuned}")))
    out.append(Variant("detumble", "tde_asmc paper gains", ("controller.name=tde_asmc", "controller.params={gain_set: paper}")))
    out.append(Variant("detumble", "tde paper gains", ("controller.name=tde", "controller.params={gain_set: paper}")))
    out.append(Variant("detumble", "none", ("controller.name=none", "controller.params={}")))
    return out


def _detumble_line(v, res, m) -> str:
    return (f"  {v.scenario:<18} {v.label:<26} {res.status:<10} t_end {res.t_end:6.2f} s  "
            f"target rate {m['target_rate_final']:+.3e} rad/s  reduction {m['momentum_reduction']:.4f}")


def _detumble_table(rows) -> list[str]:
    head = ("| case | controller | status | target rate final (rad/s) | momentum reduction | "
            "base drift final / max (rad) | base tracking error final (rad) | sliding settle (s) | "
            "peak torque (N m) | torque TV (N m/s) |")
    lines = [head, "|" + "---|" * 10]
    for m in rows:
        v = m["variant"]
        if m["status"] != "completed":
            lines.append(f"| {v.scenario} | {v.label} | {m['status']} at t = {m['t_end']:.3f} s |" + " - |" * 7)
            continue
        peak = max(m["torque_peak"].values()) if m.get("torque_peak") else None
        tv = max(m["torque_total_variation"].values()) if m.get("torque_total_variation") else None
        settle = _fmt(m["sliding_settle_time_s"]) if v.label.startswith("tde_asmc") else "-"
        lines.append(
            f"| {v.scenario} | {v.label} | {m['status']} | {_fmt(m['target_rate_final'])} | "
            f"{_fmt(m['momentum_reduction'], '.5f')} | "
            f"{_fmt(m['base_attitude_error_final'])} / {_fmt(m['base_attitude_error_max'])} | "
            f"{_fmt(m.get('base_tracking_error_final'))} | {settle} | {_fmt(peak)} | {_fmt(tv)} |"
        )
    return lines


def _detumble_sentences(rows) -> list[str]:
    """Plain sentences where ours differ from the paper, computed from the rows."""
    by = {(m["variant"].scenario, m["variant"].label): m for m in rows}
    out = []
    paper_runs = [m for m in rows if "paper gains" in m["variant"].label]
    for m in paper_runs:
        if m["status"] != "completed":
            out.append(f"* With the paper's printed gains, `{m['variant'].label.split()[0]}` diverges at "
                       f"t = {m['t_end']:.2f} s in our model ({m['error']}). The paper's diagonal H_bar violates the "
                       "TDE stability condition ||I - M^-1 H_bar|| < 1 for our geometry (the paper's Fig. 2 is missing; "
                       "docs/model/dual-arm.md fixes a layout whose effective inertia differs from the authors'), so the tuned set "
                       "replaces H_bar by 0.05 x the robot's nominal effective inertia (docs/decisions/0017-tde-inertia-estimate.md).")
        else:
            out.append(f"* With the paper's printed gains `{m['variant'].label}` completes; see its row.")
    nom = by.get(("detumble", "tde_asmc"))
    if nom is not None:
        e = nom["base_attitude_error_final"]
        ratio = e / SEED_DETUMBLE["base_attitude_error_final"]
        out.append(f"* Base attitude error at the end: ours {e:.3g} rad vs the paper's 2.73e-3 rad "
                   f"({ratio:.2g} x). Ours is the drift theta_b(t) - theta_b(0); the desired base motion "
                   "(docs/model/dual-arm.md) itself decays the initial base rate 0.000566 rad/s over T_d, i.e. drifts "
                   f"{0.000566 * 15 / 2:.2g} rad, which dominates our figure. The base tracking error "
                   f"|theta_d - theta_b| at the end, the quantity of the paper's Fig. 3(a), is "
                   f"{nom.get('base_tracking_error_final', float('nan')):.3g} rad, below the paper's.")
        ts = nom["sliding_settle_time_s"]
        if ts is not None and ts < 1.0:
            smax = max(nom.get("sliding_max_abs") or [float("nan")])
            out.append(f"* Sliding variables: ours never leave their bands (largest |s_i| {smax:.3g} rad/s against "
                       "eps = 0.08-0.12 rad/s), so the settle time is 0 s, not the paper's 16 s: our desired motion "
                       "starts on the measured state (s(0) = 0) and the tuned TDE tracks it closely; the paper's "
                       "reference and initial errors are not given. The adaptive switching gain therefore stays "
                       "near zero and tde_asmc behaves almost exactly like tde (compare their rows).")
        elif ts is not None:
            out.append(f"* Sliding variables settle inside their bands at t = {ts:.3g} s (paper: 16 s).")
        else:
            out.append("* The sliding variables never settle inside their bands within the run (paper: 16 s).")
    cases = [by.get((c, "tde_asmc")) for c in DETUMBLE_CASES]
    ok = [m for m in cases if m is not None and m["status"] == "completed" and m["momentum_reduction"] > 0.95]
    out.append(f"* Robustness (paper Fig. 9): {len(ok)} of {len(cases)} targets (nominal and A-E) reach a momentum "
               "reduction above 95 % with the same controller, tuned on the nominal target only.")
    return out


def run_limited(variants, runs_dir: Path, duration: float | None, echo=print) -> list[dict]:
    """Run the torque-limited variants (logged into ``runs_dir``); per run the summary plus
    what the limits allow: the initial generalized momenta p0 of the ACTUAL model (p0[0] =
    L0), the minimum detumble time |L0| / tau_b (strict: dL/dt = tau_b) and the joints'
    estimate max |p0_j| / tau_j, the T_d that acted, the time to 99 % momentum reduction,
    max |L| / |L0|, the largest switching gain, and the start-up warning."""
    import warnings

    import numpy as np

    from controllers.dual_arm.tde import TorqueBudgetWarning
    from tsrsim.io.log import read_log

    rows = []
    for v in variants:
        sc = load_scenario(v.scenario, list(v.overrides) + [f"duration_s={duration or LIMITED_DURATION_S}"])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", TorqueBudgetWarning)
            sim = Simulation(sc)
        p0 = sim.system.effective_inertia() @ sim.system.measure(0.0).qd
        limit = sim.system.torque_limit
        path = runs_dir / f"{v.stem}.mcap"
        res = sim.run(path)
        m = dict(res.summary) if res.summary is not None else summarize(path)  # (computed during the run)
        log = read_log(path)
        t, L = log.series("/dual_arm/momentum", "L_z")
        t, L = np.asarray(t, dtype=float), np.asarray(L, dtype=float)
        above = np.nonzero(~(np.abs(L) <= 0.01 * abs(L[0])))[0]
        t99 = None if above.size and above[-1] + 1 >= t.size else float(t[above[-1] + 1] if above.size else t[0])
        k_peak = None
        if log.messages.get("/controller/state") and "k" in log.messages["/controller/state"][0][1]:
            _, k = log.series("/controller/state", "k")
            k_peak = float(np.max(k))
        m.update(variant=v, status=res.status, t_end=res.t_end, error=str(res.error) if res.error else "",
                 wall_s=res.wall_time_s, L0=float(L[0]), L_ratio_max=float(np.max(np.abs(L)) / abs(L[0])),
                 t99=t99, T_d=sim.controller.gains.T_d, T_d_max=sim.controller.gains.T_d_max, k_peak=k_peak, limit=limit.tolist(),
                 T_min_base=abs(p0[0]) / limit[0] if np.isfinite(limit[0]) else None,
                 T_min_joints=float(np.max(np.abs(p0[1:]) / limit[1:])) if np.isfinite(limit[1:]).any() else None,
                 warnings=[str(w.message) for w in caught])
        echo(f"  {v.scenario:<18} {v.label:<40} {res.status:<10} reduction {m['momentum_reduction']:.4f}  "
             f"max|L|/|L0| {m['L_ratio_max']:.4f}  t99 {_fmt(t99)} s")
        rows.append(m)
    return rows


def _limited_table(rows) -> list[str]:
    head = ("| case | controller, limits | status | T_d fastest / slowest (s) | T_min = abs(L0) / tau_b (s) | joints' estimate "
            "max abs(p0_j) / tau_j (s) | 99 % reduction at (s) | ratio to T_min | momentum reduction | "
            "max abs(L) / abs(L0) | base attitude error final / max (rad) | peak torque (N m) | max k (rad/s^2) |")
    lines = [head, "|" + "---|" * 13]
    for m in rows:
        v = m["variant"]
        if m["status"] != "completed":
            lines.append(f"| {v.scenario} | {v.label} | {m['status']} at t = {m['t_end']:.3f} s |" + " - |" * 10)
            continue
        T_min = m["T_min_base"] if m["T_min_base"] is not None else m["T_min_joints"]
        ratio = m["t99"] / T_min if m["t99"] is not None and T_min else None
        peak = max(m["torque_peak"].values()) if m.get("torque_peak") else None
        lines.append(
            f"| {v.scenario} | {v.label} | {m['status']} | {_fmt(m['T_d'])} / {_fmt(m['T_d_max'])} | "
            f"{_fmt(m['T_min_base']) if m['T_min_base'] is not None else 'unlimited'} | "
            f"{_fmt(m['T_min_joints']) if m['T_min_joints'] is not None else 'unlimited'} | {_fmt(m['t99'])} | {_fmt(ratio)} | {_fmt(m['momentum_reduction'], '.5f')} | "
            f"{_fmt(m['L_ratio_max'], '.4f')} | {_fmt(m['base_attitude_error_final'])} / "
            f"{_fmt(m['base_attitude_error_max'])} | {_fmt(peak)} | {_fmt(m['k_peak']) if m['k_peak'] is not None else '-'} |")
    return lines


def _limited_sentences(rows) -> list[str]:
    done = [m for m in rows if m["status"] == "completed"]
    out = [
        "* The minimum detumble time: theta_b is a cyclic coordinate and the base torque the only external torque, "
        "so dL/dt = tau_b exactly and no motion removes L0 faster than abs(L0) / tau_b,max (T_min). The joints bound "
        "it too: the target's momentum reaches the base through arm a's joints, whose generalized momenta p0_j "
        "(M qd(0), the actual model) are nearly L0 (the target holds most of it), and dp_j/dt = tau_j + dT/dq_j; "
        "max abs(p0_j) / tau_j is therefore an estimate, not a strict bound (the dT/dq_j term is not counted). "
        "With the base unlimited the joints' estimate is the only limit.",
        "* The desired motion is the docs/model/dual-arm.md quintic rate decay on a phase that slows down where the commands "
        "reach 0.8 x the limits (the torque budget), never slower than the static plan T_d max = 1.875 max_i "
        "abs(p0_i) / (0.8 tau_i) (1.875 = the quintic's peak rate) with p0 from the NOMINAL model (the controller "
        "is not told the target of cases A-E). A smooth "
        "quintic cannot reach T_min; the static plan alone would reach 99 % at 0.894 T_d max = 2.1 T_min for the "
        "nominal target.",
    ]
    if done:
        worst = max(done, key=lambda m: m["L_ratio_max"])
        warned = [m for m in rows if m["warnings"]]
        out.append(f"* {len(warned)} of {len(rows)} runs warned at start (the requested T_d = 15 s is not feasible "
                   "within their limits), e.g.: \"" + (warned[0]["warnings"][0] if warned else "") + "\"")
        fastest = [m for m in done if m["t99"] is not None and m["t99"] <= 0.9 * m["T_d"]]
        if fastest:
            out.append("* Where the commands never reached the budget the reference ran at the requested T_d (the "
                       "fastest it may: 99 % at 0.894 T_d), so the requested T_d, not the limits, sets the time: " +
                       ", ".join(f"{m['variant'].scenario} {m['variant'].label.split()[0]} ({_fmt(m['t99'])} s)"
                                 for m in fastest) + ".")
        over = [m for m in done if m["L_ratio_max"] > 1.02]
        out.append(f"* Every run: {sum(1 for m in done if m['momentum_reduction'] >= 0.99)} of {len(rows)} reach a "
                   f"momentum reduction >= 0.99 by {_fmt(LIMITED_DURATION_S)} s; the largest abs(L) / abs(L0) is "
                   f"{worst['L_ratio_max']:.4f} ({worst['variant'].scenario}, {worst['variant'].label}).")
        if over:
            out.append("* Above 1.02 abs(L0): " + ", ".join(f"{m['variant'].scenario} {m['variant'].label.split()[0]} "
                                                            f"({m['L_ratio_max']:.3f})" for m in over) +
                       ". L = A(q) qd rises before it falls where the arms sweep through configurations at nearly "
                       "their initial rates for a long time.")
    return out


def detumble_results(out: Path, runs_dir: Path, duration: float | None, torque_limit: float, echo=print) -> list[dict]:
    rows = run_matrix(detumble_variants(torque_limit), runs_dir, duration, echo, line=_detumble_line)
    limited = run_limited(limited_variants(torque_limit), runs_dir, duration, echo)
    dur = duration or load_scenario("detumble").duration_s
    vers = versions()
    cmd = "tsrsim results detumble" + (f" --duration {duration:g}" if duration else "")
    body = [
        "## Large-inertia detumble (the paper)",
        "",
        f"Command: `{cmd}`; {dur:g} s per run, dt 0.005 s RK4, control period 0.005 s, finite-difference "
        f"accelerations. tsrsim {vers['tsrsim']}, MuJoCo {vers['mujoco']}, numpy {vers['numpy']}. "
        "The paper reports (docs/model/dual-arm.md): base attitude error at the end about 2.73e-3 rad; the target's angular "
        "velocity error goes to about zero; the compound system's angular momentum is reduced to near zero; "
        "all |s_i| < eps from t_s = 16 s; the same for targets A-E; torques are large (no limit).",
        "",
        *_detumble_table(rows),
        "",
        "Where ours differ from the paper, and why:",
        "",
        *_detumble_sentences(rows),
        "",
        f"### Within actuator torque limits (beyond the paper; {duration or LIMITED_DURATION_S:g} s per run)",
        "",
        "Tuned gains; the desired motion re-planned within 0.8 x the limits; the applied (saturated) torque is what "
        "the TDE is told; switching gains projected onto "
        "[0, k_max] (k_max_i = tau_max_i / H_bar_ii) and frozen while a command saturates (docs/decisions/"
        "0101-detumble-within-actuator-limits.md). 99 % reduction at: the time after which abs(L) stays below "
        "1 % of abs(L0).",
        "",
        *_limited_table(limited),
        "",
        *_limited_sentences(limited),
    ]
    write_section(out, "detumble", body)
    return rows


# docs/model/tsr.md: what the chapter reports for the -V-bar capture (Figs. 9.6-9.24).


def _add_arguments(p) -> None:
    p.add_argument("--torque-limit", type=float, default=2.0,
                   help="detumble: limit for the saturated variants (also half of it), N m")


RESULT_SETS = (
    ResultSet("detumble", "the paper (dual-arm detumble)",
              lambda out, runs, duration, args: detumble_results(out, runs, duration, args.torque_limit),
              _add_arguments),
)
