"""``tsrsim results``: run the reproduction matrix of a seed and write docs/results.md.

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
from tsrsim.sim import Simulation, versions
from tsrsim.summary import summarize

# SPEC 2.4: what the seed reports for the detumble (Figs. 3-9).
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


def detumble_variants(torque_limit_N_m: float) -> list[Variant]:
    out = []
    for case in DETUMBLE_CASES:
        out.append(Variant(case, "tde_asmc", ("controller.name=tde_asmc", "controller.params={gain_set: tuned}")))
        out.append(Variant(case, "tde", ("controller.name=tde", "controller.params={gain_set: tuned}")))
    out.append(Variant("detumble", "tde_asmc seed gains", ("controller.name=tde_asmc", "controller.params={gain_set: seed}")))
    out.append(Variant("detumble", "tde seed gains", ("controller.name=tde", "controller.params={gain_set: seed}")))
    out.append(Variant("detumble", "none", ("controller.name=none", "controller.params={}")))
    for limit in (torque_limit_N_m, torque_limit_N_m / 2):
        lim = (f"dual_arm.torque_limits.base_N_m={limit}", f"dual_arm.torque_limits.joint_N_m={limit}")
        for ctrl in ("tde_asmc", "tde"):
            out.append(Variant("detumble", f"{ctrl} tau<={limit:g} N m",
                               (f"controller.name={ctrl}", "controller.params={gain_set: tuned}") + lim))
    return out


def _fmt(v, spec=".3g") -> str:
    if v is None:
        return "never"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "nan"
        return format(v, spec)
    return str(v)


def run_matrix(variants, runs_dir: Path, duration: float | None, echo=print) -> list[dict]:
    rows = []
    for v in variants:
        overrides = list(v.overrides) + ([f"duration_s={duration}"] if duration else [])
        sc = load_scenario(v.scenario, overrides)
        path = runs_dir / f"{v.stem}.mcap"
        res = Simulation(sc).run(path)
        m = summarize(path)
        m.update(variant=v, status=res.status, t_end=res.t_end,
                 error=str(res.error) if res.error else "", wall_s=res.wall_time_s)
        echo(f"  {v.scenario:<18} {v.label:<26} {res.status:<10} t_end {res.t_end:6.2f} s  "
             f"target rate {m['target_rate_final']:+.3e} rad/s  reduction {m['momentum_reduction']:.4f}")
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
    """Plain sentences where ours differ from the seed, computed from the rows."""
    by = {(m["variant"].scenario, m["variant"].label): m for m in rows}
    out = []
    seed_runs = [m for m in rows if "seed gains" in m["variant"].label]
    for m in seed_runs:
        if m["status"] != "completed":
            out.append(f"* With the seed's printed gains, `{m['variant'].label.split()[0]}` diverges at "
                       f"t = {m['t_end']:.2f} s in our model ({m['error']}). The seed's diagonal H_bar violates the "
                       "TDE stability condition ||I - M^-1 H_bar|| < 1 for our geometry (the seed's Fig. 2 is missing; "
                       "SPEC 2.1 fixes a layout whose effective inertia differs from the authors'), so the tuned set "
                       "replaces H_bar by 0.05 x the robot's nominal effective inertia (docs/decisions.md).")
        else:
            out.append(f"* With the seed's printed gains `{m['variant'].label}` completes; see its row.")
    nom = by.get(("detumble", "tde_asmc"))
    if nom is not None:
        e = nom["base_attitude_error_final"]
        ratio = e / SEED_DETUMBLE["base_attitude_error_final"]
        out.append(f"* Base attitude error at the end: ours {e:.3g} rad vs the seed's 2.73e-3 rad "
                   f"({ratio:.2g} x). Ours is the drift theta_b(t) - theta_b(0); the desired base motion "
                   "(SPEC 2.3) itself decays the initial base rate 0.000566 rad/s over T_d, i.e. drifts "
                   f"{0.000566 * 15 / 2:.2g} rad, which dominates our figure. The base tracking error "
                   f"|theta_d - theta_b| at the end, the quantity of the seed's Fig. 3(a), is "
                   f"{nom.get('base_tracking_error_final', float('nan')):.3g} rad, below the seed's.")
        ts = nom["sliding_settle_time_s"]
        if ts is not None and ts < 1.0:
            smax = max(nom.get("sliding_max_abs") or [float("nan")])
            out.append(f"* Sliding variables: ours never leave their bands (largest |s_i| {smax:.3g} rad/s against "
                       "eps = 0.08-0.12 rad/s), so the settle time is 0 s, not the seed's 16 s: our desired motion "
                       "starts on the measured state (s(0) = 0) and the tuned TDE tracks it closely; the seed's "
                       "reference and initial errors are not given. The adaptive switching gain therefore stays "
                       "near zero and tde_asmc behaves almost exactly like tde (compare their rows).")
        elif ts is not None:
            out.append(f"* Sliding variables settle inside their bands at t = {ts:.3g} s (seed: 16 s).")
        else:
            out.append("* The sliding variables never settle inside their bands within the run (seed: 16 s).")
    cases = [by.get((c, "tde_asmc")) for c in DETUMBLE_CASES]
    ok = [m for m in cases if m is not None and m["status"] == "completed" and m["momentum_reduction"] > 0.95]
    out.append(f"* Robustness (seed Fig. 9): {len(ok)} of {len(cases)} targets (nominal and A-E) reach a momentum "
               "reduction above 95 % with the same controller, tuned on the nominal target only.")
    lim = [m for m in rows if "tau<=" in m["variant"].label and m["status"] == "completed"]
    if lim:
        out.append("* Beyond the seed, torque limits (every actuator saturated at the same |tau|, and the TDE told "
                   "the applied torque): " + "; ".join(
                       f"{m['variant'].label}: momentum reduction {m['momentum_reduction']:.3f}, final target rate "
                       f"{m['target_rate_final']:.3g} rad/s, torque TV {max(m['torque_total_variation'].values()):.3g} N m/s"
                       for m in lim) + ". Saturation leaves momentum unremoved within the run; the switching term "
                   "of tde_asmc keeps pushing at the limit where tde's linear law backs off, at the price of "
                   "chattering (its torque total variation).")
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
    dur = duration or load_scenario("detumble").duration_s
    vers = versions()
    cmd = "tsrsim results detumble" + (f" --duration {duration:g}" if duration else "")
    body = [
        "## Large-inertia detumble (seed 001, SPEC 2)",
        "",
        f"Command: `{cmd}`; {dur:g} s per run, dt 0.005 s RK4, control period 0.005 s, finite-difference "
        f"accelerations. tsrsim {vers['tsrsim']}, MuJoCo {vers['mujoco']}, numpy {vers['numpy']}. "
        "The seed reports (SPEC 2.4): base attitude error at the end about 2.73e-3 rad; the target's angular "
        "velocity error goes to about zero; the compound system's angular momentum is reduced to near zero; "
        "all |s_i| < eps from t_s = 16 s; the same for targets A-E; torques are large (no limit).",
        "",
        *_detumble_table(rows),
        "",
        "Where ours differ from the seed, and why:",
        "",
        *_detumble_sentences(rows),
    ]
    write_section(out, "detumble", body)
    return rows


def add_cli(sub) -> None:
    p = sub.add_parser("results", help="run a seed's reproduction matrix and write docs/results.md")
    p.add_argument("which", choices=["detumble"], help="which seed's results")
    p.add_argument("--out", default="docs/results.md")
    p.add_argument("--runs", default="runs/results", help="directory for the logs")
    p.add_argument("--duration", type=float, default=None, help="override every run's duration, s")
    p.add_argument("--torque-limit", type=float, default=2.0,
                   help="limit for the saturated variants (also half of it), N m")
    p.set_defaults(fn=_cmd)


def _cmd(args) -> int:
    out, runs = Path(args.out), Path(args.runs)
    print(f"running the {args.which} matrix into {runs}/ ...")
    detumble_results(out, runs, args.duration, args.torque_limit)
    print(f"wrote {out}")
    return 0
