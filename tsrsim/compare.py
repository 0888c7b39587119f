"""``tsrsim compare``: run variants of one scenario and put their metrics side by side.

    tsrsim compare vbar_capture --contact analytic,mujoco
    tsrsim compare vbar_capture --controller artc,tc --out-dir runs/compare

Each variant is the scenario with one override (``tsr.contact.model=...`` or
``controller.name=...``); every run is logged, summarised from its log, and the logs are
plotted overlaid (``tsrsim plot``).
"""
from __future__ import annotations

import json
from pathlib import Path

from tsrsim.errors import TsrsimError
from tsrsim.scenario import load_scenario
from tsrsim.sim import Simulation
from tsrsim.summary import summarize


def variants_from_args(args) -> list[tuple[str, list[str]]]:
    out = []
    if args.contact:
        out += [(f"contact={c}", [f"tsr.contact.model={c}"]) for c in args.contact.split(",") if c]
    if args.controller:
        out += [(f"controller={c}", [f"controller.name={c}", "controller.params={}"]) for c in args.controller.split(",") if c]
    if len(out) < 2:
        raise TsrsimError("compare: give at least two variants, e.g. --contact analytic,mujoco or --controller artc,tc")
    return out


def run_variants(scenario: str, variants, out_dir: Path, base_overrides=(), echo=print) -> list[dict]:
    rows = []
    for label, overrides in variants:
        sc = load_scenario(scenario, list(base_overrides) + overrides)
        path = out_dir / f"{sc.name}_{label.replace('=', '_')}.mcap"
        res = Simulation(sc).run(path)
        m = summarize(path)
        m["variant"] = label
        m["status"] = res.status
        m["log"] = str(path)
        echo(f"  {label:<24} {res.status} at t = {res.t_end:.2f} s, {res.wall_time_s:.1f} s wall")
        rows.append(m)
    return rows


def _cell(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}={_cell(x)}" for k, x in v.items())
    return str(v)


def side_by_side(rows: list[dict], keys: list[str] | None = None) -> str:
    """A plain-text table: one row per metric, one column per variant."""
    if keys is None:
        keys = [k for k in rows[0] if k not in ("variant", "log", "scenario", "system")]
    width = max(len(k) for k in keys)
    cols = [r["variant"] for r in rows]
    cw = [max(len(c), *(len(_cell(r.get(k))) for k in keys)) for c, r in zip(cols, rows)]
    lines = [" " * width + "  " + "  ".join(c.ljust(w) for c, w in zip(cols, cw))]
    for k in keys:
        lines.append(k.ljust(width) + "  " + "  ".join(_cell(r.get(k)).ljust(w) for r, w in zip(rows, cw)))
    return "\n".join(lines)


def add_cli(sub) -> None:
    p = sub.add_parser("compare", help="run variants of a scenario and compare their metrics")
    p.add_argument("scenario")
    p.add_argument("--contact", help="comma-separated contact models (analytic,mujoco)")
    p.add_argument("--controller", help="comma-separated controllers (e.g. artc,tc)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override for every variant")
    p.add_argument("--duration", type=float)
    p.add_argument("--out-dir", default="runs/compare", help="logs and overlay figures")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--no-plot", action="store_true")
    p.set_defaults(fn=_cmd)


def _cmd(args) -> int:
    out_dir = Path(args.out_dir)
    base = list(args.set or []) + ([f"duration_s={args.duration}"] if args.duration else [])
    rows = run_variants(args.scenario, variants_from_args(args), out_dir, base)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(side_by_side(rows))
    if not args.no_plot:
        from tsrsim.plotting import plot_logs

        written = plot_logs([r["log"] for r in rows], out_dir / "figures", labels=[r["variant"] for r in rows])
        print(f"figures: {len(written)} in {out_dir / 'figures'}")
    return 0
