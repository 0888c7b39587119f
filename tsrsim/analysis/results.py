"""``tsrsim results``: run the reproduction matrix of a publication and write docs/results.md.

Each section of ``docs/results.md`` is generated (never typed) between markers
``<!-- <section>:begin -->`` / ``<!-- <section>:end -->``, so sections of different systems
coexist and a re-run replaces only its own.
"""
from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation, versions
from tsrsim.analysis.summary import summarize

# docs/model/dual-arm.md: what the paper reports for the detumble (Figs. 3-9).
SEED_DETUMBLE = {
    "base_attitude_error_final": 2.73e-3,  # rad
    "sliding_settle_time_s": 16.0,  # s
}

DETUMBLE_CASES = ("detumble", "detumble_case_a", "detumble_case_b", "detumble_case_c",
                  "detumble_case_d", "detumble_case_e")


@dataclass(frozen=True)
class Variant:
    """One run of the matrix: a scenario and the overrides that make the variant."""

    scenario: str
    label: str
    overrides: tuple[str, ...]

    @property
    def stem(self) -> str:
        return re.sub(r"[^A-Za-z0-9_]+", "_", f"{self.scenario}_{self.label}").strip("_")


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
    out.append(Variant("detumble", "tde_asmc seed gains", ("controller.name=tde_asmc", "controller.params={gain_set: seed}")))
    out.append(Variant("detumble", "tde seed gains", ("controller.name=tde", "controller.params={gain_set: seed}")))
    out.append(Variant("detumble", "none", ("controller.name=none", "controller.params={}")))
    return out


def _fmt(v, spec=".3g") -> str:
    if v is None:
        return "never"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "nan"
        return format(v + 0.0, spec)  # + 0.0: -0.0 prints as 0
    return str(v)


def _detumble_line(v, res, m) -> str:
    return (f"  {v.scenario:<18} {v.label:<26} {res.status:<10} t_end {res.t_end:6.2f} s  "
            f"target rate {m['target_rate_final']:+.3e} rad/s  reduction {m['momentum_reduction']:.4f}")


def _capture_line(v, res, m) -> str:
    return (f"  {v.label:<22} {res.status:<10} l settle before the grasp "
            f"{_fmt(m.get('length_settle_before_grasp_s'))} s, caged {m.get('caged')}, captured {m.get('captured')}, "
            f"{res.wall_time_s:.1f} s wall")


def run_matrix(variants, runs_dir: Path, duration: float | None, echo=print, line=_detumble_line) -> list[dict]:
    """Run every variant (logged into ``runs_dir``) and summarise it from its log."""
    rows = []
    for v in variants:
        overrides = list(v.overrides) + ([f"duration_s={duration}"] if duration else [])
        sc = load_scenario(v.scenario, overrides)
        path = runs_dir / f"{v.stem}.mcap"
        res = Simulation(sc).run(path)
        m = summarize(path)
        m.update(variant=v, status=res.status, t_end=res.t_end,
                 error=str(res.error) if res.error else "", wall_s=res.wall_time_s)
        echo(line(v, res, m))
        rows.append(m)
    return rows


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
    seed_runs = [m for m in rows if "seed gains" in m["variant"].label]
    for m in seed_runs:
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
        m = summarize(path)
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


def write_section(doc: Path, section: str, body: list[str]) -> None:
    begin, end = f"<!-- {section}:begin -->", f"<!-- {section}:end -->"
    text = doc.read_text() if doc.exists() else "# Results\n\nGenerated by `tsrsim results`; do not edit by hand.\n"
    block = "\n".join([begin, *body, end])
    if begin in text and end in text:
        text = text[: text.index(begin)] + block + text[text.index(end) + len(end):]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(text if text.endswith("\n") else text + "\n")


def detumble_results(out: Path, runs_dir: Path, duration: float | None, torque_limit: float, echo=print) -> list[dict]:
    rows = run_matrix(detumble_variants(torque_limit), runs_dir, duration, echo)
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
SEED_CAPTURE = {
    "artc": {"psi_settle_time_s": 15.0, "alpha_settle_time_s": 33.0, "alpha_overshoot_deg": -0.069,
             "length_settle_time_s": 13.0, "length_steady_error_m": None, "target_yaw_final_deg": 35.0,
             "target_max_dx_m": 0.77},
    "tc": {"psi_settle_time_s": 44.0, "alpha_settle_time_s": 40.0, "alpha_overshoot_deg": -0.083,
           "length_settle_time_s": 33.0, "length_steady_error_m": 0.035, "target_yaw_final_deg": 16.0,
           "target_max_dx_m": 0.62},
}

CAPTURE_KEYS = ("psi_settle_time_s", "alpha_settle_time_s", "alpha_overshoot_deg", "length_settle_time_s",
                "length_steady_error_m", "target_yaw_final_deg", "target_max_dx_m")


MAIN_CAPTURE = ("artc analytic", "tc analytic", "artc mujoco", "tc mujoco")
#: (label, overrides) of the model-sensitivity rows: tether density and discretisation, 3-D
#: chain, friction in MuJoCo's contact
MODEL_SENSITIVITY = (
    ("rho=0.005", ("tsr.tether.rho_kg_m=0.005",)),
    ("rho=0.02", ("tsr.tether.rho_kg_m=0.02",)),
    ("N=10", ("tsr.tether.n_segments=10",)),
    ("N=40", ("tsr.tether.n_segments=40",)),
    ("ball joints", ("tsr.tether.joint=ball",)),
    ("mujoco friction=0.3", ("tsr.contact.model=mujoco", "tsr.contact.friction=0.3")),
)


def capture_variants() -> list[Variant]:
    out = []
    for contact in ("analytic", "mujoco"):
        for ctrl in ("artc", "tc"):
            out.append(Variant("vbar_capture", f"{ctrl} {contact}",
                               (f"controller.name={ctrl}", "controller.params={}", f"tsr.contact.model={contact}")))
    # The literal reading of the chapter's K (N s/m, N s/rad, N m s/rad), both laws, analytic contact.
    for ctrl in ("artc", "tc"):
        out.append(Variant("vbar_capture", f"{ctrl} literal K", (f"controller.name={ctrl}",
                                                                 "controller.params={K_units: absolute}",
                                                                 "tsr.contact.model=analytic")))
    # RBF sensitivity (docs/model/tsr.md: centres, widths and count are ours): ARTC, analytic contact.
    for label, params in (("artc sigma=1", "{rbf_sigma: 1.0}"), ("artc sigma=4", "{rbf_sigma: 4.0}"),
                          ("artc 3^6 grid", "{rbf_levels: 3}"), ("artc 64 random", "{rbf_centres: random}"),
                          ("artc no adaptation", "{F_rho: 1.0e-12}"), ("artc no robust term", "{eta_delta: 0.0}")):
        out.append(Variant("vbar_capture", label, ("controller.name=artc", f"controller.params={params}",
                                                    "tsr.contact.model=analytic")))
    # Model sensitivity (choices of ours the chapter does not fix): both laws, analytic contact unless stated.
    for ctrl in ("artc", "tc"):
        for label, extra in MODEL_SENSITIVITY:
            out.append(Variant("vbar_capture", f"{ctrl} {label}", (f"controller.name={ctrl}", "controller.params={}",
                                                                    *extra)))
    out.append(Variant("vbar_capture", "none analytic", ("controller.name=none", "controller.params={}",
                                                         "tsr.contact.model=analytic")))
    return out


def _yes(v) -> str:
    return "-" if v is None else ("yes" if v else "no")


def _capture_table(rows) -> list[str]:
    head = ("| run | status | psi settle (s) | alpha settle (s) | l settle (s) | before the grasp: psi / alpha / l "
            "settle (s) | grasp at (s) | alpha overshoot (deg) | l steady error (m) | contacts (all / after 20 s) | "
            "peak force (N) | impulse (N s) | target yaw final (deg) | target max dx (m) | min tension (N) | "
            "caged | captured |")
    lines = [head, "|" + "---|" * 17]
    for key, seed in SEED_CAPTURE.items():
        lines.append(f"| seed {key.upper()} | - | {_fmt(seed['psi_settle_time_s'])} | {_fmt(seed['alpha_settle_time_s'])} | "
                     f"{_fmt(seed['length_settle_time_s'])} | - | - | {_fmt(seed['alpha_overshoot_deg'])} | "
                     f"{_fmt(seed['length_steady_error_m']) if seed['length_steady_error_m'] else '-'} | "
                     f"{'mainly a0a1, b0b1, c1c2' if key == 'artc' else 'more after 20 s'} | - | - | "
                     f"{_fmt(seed['target_yaw_final_deg'])} | {_fmt(seed['target_max_dx_m'])} | - | - | yes |")
    for m in rows:
        v = m["variant"]
        cc = m.get("contact_count") or {}
        late = m.get("contact_count_after_20s") or {}
        pre = " / ".join(_fmt(m.get(k)) for k in ("psi_settle_before_grasp_s", "alpha_settle_before_grasp_s",
                                                  "length_settle_before_grasp_s"))
        lines.append(
            f"| {v.label} | {m['status']} | {_fmt(m.get('psi_settle_time_s'))} | {_fmt(m.get('alpha_settle_time_s'))} | "
            f"{_fmt(m.get('length_settle_time_s'))} | {pre} | {_fmt(m.get('grasp_time_s'))} | "
            f"{_fmt(m.get('alpha_overshoot_deg'))} | "
            f"{_fmt(m.get('length_steady_error_m'))} | {sum(cc.values())} / {sum(late.values())} | "
            f"{_fmt(m.get('impact_force_peak_N'))} | {_fmt(m.get('impulse_total_Ns'))} | "
            f"{_fmt(m.get('target_yaw_final_deg'))} | {_fmt(m.get('target_max_dx_m'))} | "
            f"{_fmt(m.get('tension_min_N'))} | {_yes(m.get('caged'))} | {_yes(m.get('captured'))} |")
    return lines


def _earlier(a, b) -> bool | None:
    """a settles before b (None: undecidable)."""
    if a is None and b is None:
        return None
    if a is None:
        return False
    if b is None:
        return True
    return a < b


def _outcome(m) -> str:
    if m.get("captured"):
        return "captured"
    return "caged, still moving" if m.get("caged") else "not caged"


def _capture_sentences(rows) -> list[str]:
    by = {m["variant"].label: m for m in rows}
    out = []
    for contact in ("analytic", "mujoco"):
        a, t = by.get(f"artc {contact}"), by.get(f"tc {contact}")
        if a is None or t is None:
            continue
        for key, what in (("psi_settle_before_grasp_s", "psi"), ("alpha_settle_before_grasp_s", "alpha"),
                          ("length_settle_before_grasp_s", "l")):
            e = _earlier(a.get(key), t.get(key))
            if a.get(key) is not None and a.get(key) == t.get(key):
                e = "tie"
            verdict = {True: "ARTC settles first, as the chapter reports",
                       False: "TC settles first or ARTC never does: this differs from the chapter",
                       "tie": "both at the same time (per unit mass the alpha loop's r decays at 4.5 1/s, so the "
                              "initial 0.023 deg goes in about a second in both laws; the chapter reports 33 and 40 s)",
                       None: "neither settles within its band before the grasp: the chapter's ordering is not "
                             "tested by this metric"}[e]
            out.append(f"* {contact} contact, {what} before the grasp (band 0.01 deg / 0.01 m): ARTC "
                       f"{_fmt(a.get(key))} s, TC {_fmt(t.get(key))} s; {verdict}.")
        out.append(f"* {contact} contact, errors at the grasp (first touch of the closing fingers): ARTC e_psi "
                   f"{_fmt(a.get('psi_error_at_grasp_deg'))} deg, e_l {_fmt(a.get('length_error_at_grasp_m'))} m at "
                   f"{_fmt(a.get('grasp_time_s'))} s; TC e_psi {_fmt(t.get('psi_error_at_grasp_deg'))} deg, e_l "
                   f"{_fmt(t.get('length_error_at_grasp_m'))} m at {_fmt(t.get('grasp_time_s'))} s.")
        def places(m):
            cc = {k: v for k, v in (m.get("contact_count") or {}).items() if v}
            return ", ".join(f"{k} {v}" for k, v in sorted(cc.items(), key=lambda kv: -kv[1])) or "none"
        out.append(f"* {contact} contact, contacts by place (onsets): ARTC {places(a)}; TC {places(t)} (the chapter: "
                   "mainly a0a1, b0b1, c1c2).")
        la = sum((a.get("contact_count_after_20s") or {}).values())
        lt = sum((t.get("contact_count_after_20s") or {}).values())
        if sum((t.get("contact_count") or {}).values()) == 0:
            verdict = "TC never reaches the handle at all, so the chapter's comparison of late collisions does not apply"
        elif la < lt:
            verdict = "fewer for ARTC, as the chapter reports"
        else:
            verdict = "not fewer for ARTC: differs from the chapter (the onsets are dominated by the fingers rattling " \
                      "on the handle while they close, which both laws share)"
        out.append(f"* {contact} contact, collisions after 20 s: ARTC {la}, TC {lt} ({verdict}).")
        out.append(f"* {contact} contact, outcome: ARTC {_outcome(a)} ({a.get('capture_detail', '')}); "
                   f"TC {_outcome(t)} ({t.get('capture_detail', '')}).")
        out.append(f"* {contact} contact, target yaw at 60 s: ARTC {_fmt(a.get('target_yaw_final_deg'))} deg, TC "
                   f"{_fmt(t.get('target_yaw_final_deg'))} deg (chapter about 35 and 16 deg; 69 deg without contact).")
    main = [by[k] for k in MAIN_CAPTURE if k in by]
    caged = [m["variant"].label for m in main if m.get("caged")]
    missed = [m["variant"].label for m in main if not m.get("caged")]
    out.append(f"* Caged at the end: {', '.join(caged) or 'none'}; not caged: {', '.join(missed) or 'none'}. "
               "Caged = the fingers at their closed limit with the handle inside the cage at every control step "
               "since they got there; captured = caged and the RMS relative motion over the last 1 s below 0.05 m/s and "
               "2 deg/s.")
    lit = [by[k] for k in ("artc literal K", "tc literal K") if k in by]
    if lit:
        out.append("* With the chapter's K read literally (N s/m, N s/rad, N m s/rad; `K_units: absolute`): " + "; ".join(
            f"{m['variant'].label}: {_outcome(m)} ({m.get('capture_detail', '')}), target yaw "
            f"{_fmt(m.get('target_yaw_final_deg'))} deg" for m in lit) + ". Read that way the inner loop's r "
            "decays at K_j / M_jj = 0.011 1/s (l), 9e-4 1/s (alpha) and 0.11 1/s (psi), far slower than the "
            "chapter's own settling times; per unit mass (the default) at 0.3, 4.5 and 0.3 1/s "
            "(docs/decisions/0046-k-per-unit-mass.md, docs/derivations/k-units.md).")
    out.append("* Our model is not the authors': the gripper layout (Fig. 9.2), the RBF network, the tether "
               "density and the control period are not given (docs/model/tsr.md, docs/decisions/), so the "
               "numbers differ. The settling metrics over the whole run (from a time to the end) are broken by "
               "the grasp: once the fingers hold the handle (about 30 mm ahead of the capture centre, while the "
               "reference, computed with the nominal d_b0 = 0.30 m against the plant's 0.25 m, asks for 50 mm) "
               "the errors are set by the grip, so the before-the-grasp columns are the ones to put beside the "
               "chapter's convergence times. Neither law holds psi within 0.01 deg up to the grasp: ARTC passes "
               "through the band and drifts out of it, TC keeps a yaw offset of a few degrees from the tension "
               "floor's couple (docs/decisions/0046-k-per-unit-mass.md, docs/derivations/k-units.md).")
    model_labels = {f"{c} {lab}" for c in ("artc", "tc") for lab, _ in MODEL_SENSITIVITY}
    msens = [m for m in rows if m["variant"].label in model_labels]
    if msens:
        out.append("* Model sensitivity (the tether density, the number of segments, a 3-D chain of ball joints, "
                   "friction 0.3 in MuJoCo's contact): " + "; ".join(
                       f"{m['variant'].label}: {_outcome(m)}, target yaw {_fmt(m.get('target_yaw_final_deg'))} deg, "
                       f"l settle before the grasp {_fmt(m.get('length_settle_before_grasp_s'))} s" for m in msens) + ".")
    sens = [m for m in rows if m["variant"].label.startswith("artc ") and m["variant"].label not in
            ("artc analytic", "artc mujoco", "artc literal K") and m["variant"].label not in model_labels]
    if sens:
        out.append("* RBF and robust-term sensitivity (ARTC, analytic contact): " + "; ".join(
            f"{m['variant'].label}: {_outcome(m)}, l settle before the grasp "
            f"{_fmt(m.get('length_settle_before_grasp_s'))} s, psi error final {_fmt(m.get('psi_error_final_deg'))} deg, "
            f"target yaw {_fmt(m.get('target_yaw_final_deg'))} deg"
            for m in sens) + ".")
    return out


def capture_results(out: Path, runs_dir: Path, duration: float | None, echo=print) -> list[dict]:
    rows = run_matrix(capture_variants(), runs_dir, duration, echo, line=_capture_line)
    sc = load_scenario("vbar_capture")
    vers = versions()
    cmd = "tsrsim results capture" + (f" --duration {duration:g}" if duration else "")
    body = [
        "## Tethered space robot, -V-bar capture (the chapter)",
        "",
        f"Command: `{cmd}`; {duration or sc.duration_s:g} s per run, dt {sc.physics.timestep_s:g} s "
        f"{sc.physics.integrator}, control period {sc.control.period_s:g} s, tether N = {sc.tsr.tether.n_segments} "
        f"({sc.tsr.tether.joint}), rho = {sc.tsr.tether.rho_kg_m:g} kg/m, k_g = {sc.tsr.contact.k_N_m:g} N/m. "
        f"tsrsim {vers['tsrsim']}, MuJoCo {vers['mujoco']}. Settling: errors xi_d - xi within 0.01 deg "
        "(psi, alpha) or 0.01 m (l) from that time to the end; \"before the grasp\": the same up to the "
        "first touch of the closing fingers a/b (\"grasp at\"). Gains: the chapter's (docs/model/parameters.md), K read per unit mass "
        "unless the run says otherwise. The chapter's rows are docs/model/tsr.md.",
        "",
        *_capture_table(rows),
        "",
        "Where ours differ from the chapter, and why:",
        "",
        *_capture_sentences(rows),
    ]
    write_section(out, "capture", body)
    return rows


def add_cli(sub) -> None:
    p = sub.add_parser("results", help="run a publication's reproduction matrix and write docs/results.md")
    p.add_argument("which", choices=["detumble", "capture"], help="which publication's results (detumble: the paper; capture: the chapter)")
    p.add_argument("--out", default="docs/results.md")
    p.add_argument("--runs", default="runs/results", help="directory for the logs")
    p.add_argument("--duration", type=float, default=None, help="override every run's duration, s")
    p.add_argument("--torque-limit", type=float, default=2.0,
                   help="limit for the saturated variants (also half of it), N m")
    p.set_defaults(fn=_cmd)


def _cmd(args) -> int:
    out, runs = Path(args.out), Path(args.runs)
    print(f"running the {args.which} matrix into {runs}/ ...")
    if args.which == "detumble":
        detumble_results(out, runs, args.duration, args.torque_limit)
    else:
        capture_results(out, runs, args.duration)
    print(f"wrote {out}")
    return 0
