"""``tsrsim compare``: run variants of one scenario and put their metrics side by side.

    tsrsim compare vbar_capture --controller artc,tc --out-dir runs/compare
    tsrsim compare detumble --vary dual_arm.target.mass_kg=150,200,250
    tsrsim compare vbar_capture --contact analytic,mujoco     # a system's shorthand of --vary

Each variant is the scenario with one override (``--vary KEY=a,b``: ``KEY=a``, ``KEY=b``; or
``controller.name=...``); every run is logged, summarised from its log, and the logs are
plotted overlaid (``tsrsim plot``). A system's plug-in may name shorthands of ``--vary`` for
its keys (``SystemPlugin.compare``: the TSR's ``--contact`` varies its contact model).
"""
from __future__ import annotations

import json
from pathlib import Path

from tsrsim.errors import ScenarioError, TsrsimError
from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation
from tsrsim.analysis.summary import summarize


def _shorthands() -> list[tuple[str, str, str, str]]:
    """(option, key, help, system) of every registered system's ``tsrsim compare`` shorthand."""
    from tsrsim import systems

    out, seen = [], set()
    for name in systems.available():
        for option, key, help_ in systems.get(name).compare:
            if option not in seen:
                seen.add(option)
                out.append((option, key, help_, name))
    return out


def _vary(text: str) -> tuple[str, list[str]]:
    key, sep, values = text.partition("=")
    vals = [v for v in values.split(",") if v]
    if not sep or not key or not vals:
        raise TsrsimError(f"compare --vary: expected KEY=a,b (a scenario key, one run per value), got {text!r}")
    return key, vals


def variants_from_args(args) -> list[tuple[str, str | None, list[str]]]:
    """(label, controller or None, overrides) of each variant."""
    out = []
    for option, key, _, _ in _shorthands():
        given = getattr(args, option.replace("-", "_"), None)
        if given:
            out += [(f"{option}={v}", None, [f"{key}={v}"]) for v in given.split(",") if v]
    for text in getattr(args, "vary", None) or []:
        key, vals = _vary(text)
        out += [(f"{key}={v}", None, [f"{key}={v}"]) for v in vals]
    if args.controller:
        out += [(f"controller={c}", c, []) for c in args.controller.split(",") if c]
    if len(out) < 2:
        raise TsrsimError("compare: give at least two variants, e.g. --controller A,B or --vary KEY=a,b")
    return out


def load_variants(scenario: str, variants, base_overrides=(), duration: float | None = None) -> list:
    """(label, Scenario) of every variant, all validated before any runs. Each variant's
    options apply as on the command line (tsrsim.scenario.OPTION_ORDER): its controller, then
    ``duration``, then ``base_overrides`` (the --set of every variant), then its own override."""
    short = {option: (key, system) for option, key, _, system in _shorthands()}
    out = []
    for label, controller, overrides in variants:
        try:
            sc = load_scenario(scenario, list(base_overrides) + list(overrides), controller=controller,
                               duration=duration)
        except ScenarioError as exc:
            option = label.partition("=")[0]
            if option in short and exc.key.startswith(f"{short[option][1]}."):
                key, system = short[option]
                raise TsrsimError(f"compare --{option}: {exc.source}: --{option} varies {key}, a key of system "
                                  f"'{system}', and this scenario's system is not '{system}'; there is nothing "
                                  f"to compare") from None
            raise
        out.append((label, sc))
    return out


def run_variants(scenario: str, variants, out_dir: Path, base_overrides=(), echo=print,
                 duration: float | None = None) -> list[dict]:
    rows = []
    for label, sc in load_variants(scenario, variants, base_overrides, duration):
        path = out_dir / f"{sc.name}_{label.replace('=', '_')}.mcap"
        res = Simulation(sc).run(path)
        m = dict(res.summary) if res.summary is not None else summarize(path)  # (computed during the run)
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
    p.add_argument("--controller", help="comma-separated controllers (tsrsim list)")
    p.add_argument("--vary", action="append", metavar="KEY=a,b",
                   help="variants of one scenario key, one run per value (repeatable)")
    for option, key, help_, system in _shorthands():
        p.add_argument(f"--{option}", help=f"{help_}: --vary {key}=... (system {system})")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override for every variant")
    p.add_argument("--duration", type=float)
    p.add_argument("--out-dir", default="runs/compare", help="logs and overlay figures")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--no-plot", action="store_true")
    p.set_defaults(fn=_cmd)


def _cmd(args) -> int:
    out_dir = Path(args.out_dir)
    rows = run_variants(args.scenario, variants_from_args(args), out_dir, list(args.set or []),
                        duration=args.duration)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(side_by_side(rows))
    if not args.no_plot:
        from tsrsim.analysis.plotting import plot_logs

        written = plot_logs([r["log"] for r in rows], out_dir / "figures", labels=[r["variant"] for r in rows])
        print(f"figures: {len(written)} in {out_dir / 'figures'}")
    return 0
