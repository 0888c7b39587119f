"""The chapter's reproduction matrix (``tsrsim results capture``): the -V-bar capture runs, their
table and the sentences that compare them with the chapter (docs/model/tsr.md)."""
from __future__ import annotations

from pathlib import Path

from tsrsim.analysis.results import ResultSet, Variant, run_matrix, versions, write_section
from tsrsim.analysis.results import fmt as _fmt
from tsrsim.scenario import load_scenario

def _capture_line(v, res, m) -> str:
    return (f"  {v.label:<22} {res.status:<10} l settle before the grasp "
            f"{_fmt(m.get('length_settle_before_grasp_s'))} s, caged {m.get('caged')}, captured {m.get('captured')}, "
            f"{res.wall_time_s:.1f} s wall")


#: what the chapter reports for the capture, per law (its rows "chapter ARTC" / "chapter TC")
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
    for key, ref in SEED_CAPTURE.items():  # the chapter's reported values, one row per law
        lines.append(f"| chapter {key.upper()} | - | {_fmt(ref['psi_settle_time_s'])} | {_fmt(ref['alpha_settle_time_s'])} | "
                     f"{_fmt(ref['length_settle_time_s'])} | - | - | {_fmt(ref['alpha_overshoot_deg'])} | "
                     f"{_fmt(ref['length_steady_error_m']) if ref['length_steady_error_m'] else '-'} | "
                     f"{'mainly a0a1, b0b1, c1c2' if key == 'artc' else 'more after 20 s'} | - | - | "
                     f"{_fmt(ref['target_yaw_final_deg'])} | {_fmt(ref['target_max_dx_m'])} | - | - | yes |")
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
               "density and the control period are not given (docs/model/tsr.md, docs/decisions/0037-capture-step-and-control-period.md), so the "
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




RESULT_SETS = (
    ResultSet("capture", "the chapter (tethered-space-robot capture)",
              lambda out, runs, duration, args: capture_results(out, runs, duration)),
)
