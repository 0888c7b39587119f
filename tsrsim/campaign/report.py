"""``tsrsim campaign report DIR``: report.md and figures from results.parquet and campaign.json.

The report gives the success rate with its Wilson 95 % interval (overall, and per value of
every choice or grid dispersion), percentiles of each metric, a histogram of each metric, a
scatter of each metric against each numeric dispersed value, and the worst cases with the
``tsrsim run`` command that reruns exactly that sample."""
from __future__ import annotations

import json
import math
import shlex
from pathlib import Path

from tsrsim.campaign.stats import PERCENTILES, describe, newcombe, prob_greater, wilson
from tsrsim.campaign.store import read_results
from tsrsim.errors import TsrsimError

N_WORST = 10


def _load(out: Path) -> tuple[dict, list[dict]]:
    meta, res = out / "campaign.json", out / "results.parquet"
    for f in (meta, res):
        if not f.exists():
            raise TsrsimError(f"{f}: not found; give the folder of a campaign run (tsrsim campaign run)")
    try:
        info = json.loads(meta.read_text())
        info["campaign"]["dispersions"]
    except (ValueError, KeyError, TypeError) as exc:
        raise TsrsimError(f"{meta}: not a campaign record ({exc})") from None
    return info, read_results(out).to_pylist()


def _yaml_value(v) -> str:
    """A value as ``--set`` reads it back exactly (YAML flow: JSON's repr of floats round-trips)."""
    return json.dumps(v)


def rerun_command(camp: dict, row: dict) -> str:
    """The plain ``tsrsim run`` that reruns sample ``row`` (its base file, fixed overrides,
    dispersed values and seed as ``--set``)."""
    base = row.get("set.scenario") or camp["scenario"]
    sets = dict(camp["overrides"])
    sets.update({k: row[f"set.{k}"] for k in camp["dispersions"] if k != "scenario"})
    sets["seed"] = row["seed"]
    words = ["tsrsim", "run", str(base)]
    for k, v in sets.items():
        words += ["--set", f"{k}={_yaml_value(v)}"]
    return " ".join(shlex.quote(w) for w in words)


def _numeric(rows, col) -> bool:
    vals = [r.get(col) for r in rows if r.get(col) is not None]
    return bool(vals) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _worst_key(camp: dict):
    """Worst first: failures (error, diverged, not a success), then by the first success
    condition's metric in its bad direction."""
    cond = (camp.get("success") or [None])[0]
    sign = 0
    if cond is not None and cond["op"] in (">=", ">"):
        sign = 1   # smaller is worse
    elif cond is not None and cond["op"] in ("<=", "<"):
        sign = -1  # larger is worse

    def key(r):
        rank = {"error": 0, "diverged": 1}.get(r["status"], 2 if not r["success"] else 3)
        x = r.get(f"metric.{cond['metric']}") if cond else None
        x = x if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else math.inf
        return rank, sign * x if sign else 0, r["sample"]
    return key


def write_report(out: str | Path) -> Path:
    """Write ``DIR/report.md`` and ``DIR/figures/*.png``; return the report's path."""
    out = Path(out)
    info, rows = _load(out)
    camp = info["campaign"]
    disp = camp["dispersions"]
    n = len(rows)
    k = sum(bool(r["success"]) for r in rows)
    lo, hi = wilson(k, n)
    metric_cols = [c for c in (rows[0] if rows else {}) if c.startswith("metric.")]
    chosen = [f"metric.{m}" for m in camp.get("metrics") or []] or [c for c in metric_cols if _numeric(rows, c)]
    chosen = [c for c in chosen if _numeric(rows, c)]
    set_num = [f"set.{d}" for d in disp if _numeric(rows, f"set.{d}")]
    grouped = [d for d, spec in disp.items() if spec["dist"] in ("choice", "grid")]
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1

    L = [f"# Campaign {camp['name']}", ""]
    if camp.get("description"):
        L += [camp["description"], ""]
    L += [f"Base scenario `{camp['scenario']}`, {n} of {camp['n_total']} samples "
          f"({camp['sampling']} sampling, seed {camp['seed']}), engine {info.get('engine')}.", ""]
    crit = " and ".join(f"`{c['metric']} {c['op']} {c['value']}`" for c in camp.get("success") or []) or "(none)"
    L += [f"Success: the run completed and {crit}.", "",
          "| successes | samples | rate | Wilson 95 % interval |", "|---|---|---|---|",
          f"| {k} | {n} | {k / n if n else float('nan'):.3f} | [{lo:.3f}, {hi:.3f}] |", "",
          "Status: " + ", ".join(f"{s} {c}" for s, c in sorted(statuses.items())), ""]
    for d in grouped:
        L += [f"## Success by `{d}`", "", "| value | successes | samples | rate | Wilson 95 % interval |",
              "|---|---|---|---|---|"]
        for v in disp[d]["values"]:
            sub = [r for r in rows if _is(r, d, v)]
            kk = sum(bool(r["success"]) for r in sub)
            a, b = wilson(kk, len(sub))
            rate = f"{kk / len(sub):.3f}" if sub else "-"
            L.append(f"| {_shown(d, v)} | {kk} | {len(sub)} | {rate} | [{a:.3f}, {b:.3f}] |")
        L.append("")
    L += _comparisons(rows, disp, grouped)
    L += _grid_table(rows, disp, chosen)
    completed = [r for r in rows if r["status"] == "completed"]
    L += ["## Metrics", "", f"Over the {len(completed)} completed samples (a diverged run's metrics "
          "describe its blow-up).", "", "| metric | n | mean | std | min | " + " | ".join(f"p{q}" for q in PERCENTILES)
          + " | max |", "|---" * (6 + len(PERCENTILES)) + "|"]
    for c in chosen:
        s = describe(r.get(c) for r in completed)
        if s["n"] == 0:
            L.append(f"| {c.removeprefix('metric.')} | 0 |" + " - |" * (4 + len(PERCENTILES) + 1))
            continue
        L.append(f"| {c.removeprefix('metric.')} | {s['n']} | " + " | ".join(
            _fmt(s[x]) for x in ("mean", "std", "min", *[f"p{q}" for q in PERCENTILES], "max")) + " |")
    L.append("")
    figs = _figures(out, completed, chosen, set_num)
    if figs:
        L += ["## Figures", ""] + [f"![{f.stem}](figures/{f.name})" for f in figs] + [""]
    worst = sorted(rows, key=_worst_key(camp))[:N_WORST]
    L += ["## Worst cases", "", "| sample | status | success | " + " | ".join(
        f"`{d}`" for d in disp) + (f" | {chosen[0].removeprefix('metric.')}" if chosen else "") + " |",
          "|---" * (3 + len(disp) + (1 if chosen else 0)) + "|"]
    for r in worst:
        L.append(f"| {r['sample']} | {r['status']} | {'yes' if r['success'] else 'no'} | " + " | ".join(
            _shown(d, r.get(f"set.{d}")) if d == "scenario" else _fmt(r.get(f"set.{d}")) for d in disp)
            + (f" | {_fmt(r.get(chosen[0]))}" if chosen else "") + " |")
    L += ["", "Rerun a sample exactly:", ""]
    for r in worst:
        err = f" ({r['error']})" if r.get("error") else ""
        L += [f"* sample {r['sample']}{err}:", "", "  ```", f"  {rerun_command(camp, r)}", "  ```"]
    L.append("")
    path = out / "report.md"
    path.write_text("\n".join(L))
    return path


def _is(r: dict, d: str, v) -> bool:
    """Whether row ``r`` has value ``v`` of dispersion ``d`` (a column of mixed values is text)."""
    x = r.get(f"set.{d}")
    return x == (str(v) if isinstance(x, str) and not isinstance(v, str) else v)


def _shown(d: str, v) -> str:
    """A dispersed value as the tables show it (a base scenario file by its name)."""
    return Path(str(v)).name if d == "scenario" else str(v)


def _rate(sub) -> tuple[int, int]:
    return sum(bool(r["success"]) for r in sub), len(sub)


def _comparisons(rows, disp, grouped) -> list[str]:
    """For each choice or grid dispersion of two values: the probability that the first
    value's success rate exceeds the second's (uniform priors, exact), and a 95 % interval of
    the difference (Newcombe's, from the two Wilson intervals); overall and within each value
    of every other such dispersion."""
    L = []
    for d in grouped:
        values = disp[d]["values"]
        if len(values) != 2:
            continue
        a, b = values
        L += [f"## `{d}`: {_shown(d, a)} against {_shown(d, b)}", "",
              f"P({_shown(d, a)} > {_shown(d, b)}): the probability that the success rate with `{d}` = "
              f"{_shown(d, a)} exceeds the one with {_shown(d, b)}, given these samples (independent "
              "uniform priors on the two rates); the difference of the rates with its Newcombe 95 % "
              "interval (from the two Wilson intervals).", "",
              f"| within | {_shown(d, a)} | {_shown(d, b)} | P({_shown(d, a)} > {_shown(d, b)}) | "
              "difference | 95 % interval |", "|---|---|---|---|---|---|"]
        subsets = [("all samples", rows)] + [
            (f"`{g}` = {_shown(g, v)}", [r for r in rows if _is(r, g, v)])
            for g in grouped if g != d for v in disp[g]["values"]]
        for label, sub in subsets:
            k1, n1 = _rate([r for r in sub if _is(r, d, a)])
            k2, n2 = _rate([r for r in sub if _is(r, d, b)])
            if not (n1 and n2):
                continue
            lo, hi = newcombe(k1, n1, k2, n2)
            L.append(f"| {label} | {k1}/{n1} | {k2}/{n2} | {prob_greater(k1, n1, k2, n2):.3f} | "
                     f"{k1 / n1 - k2 / n2:+.3f} | [{lo:+.3f}, {hi:+.3f}] |")
        L.append("")
    return L


def _grid_table(rows, disp, chosen) -> list[str]:
    """With two or more grid dispersions: success over the grid, a row per combination of all
    but the last grid key, a column per value of the last (a cell: yes/no and the first
    detailed metric for one sample per point; successes/samples and its median otherwise)."""
    import itertools

    grids = [d for d, spec in disp.items() if spec["dist"] == "grid"]
    if len(grids) < 2:
        return []
    *row_keys, col_key = grids
    metric = chosen[0] if chosen else None
    name = metric.removeprefix("metric.") if metric else None
    L = ["## Success over the grid", "",
         (f"Each cell: success (yes/no) and {name} of the sample at that point; " if name else "Each cell: ")
         + "for several samples per point, successes/samples and the median.", "",
         "| " + " | ".join(f"`{k}`" for k in row_keys) + " | " + " | ".join(
             f"`{col_key}` = {_shown(col_key, v)}" for v in disp[col_key]["values"]) + " |",
         "|---" * (len(row_keys) + len(disp[col_key]["values"])) + "|"]
    for combo in itertools.product(*(disp[k]["values"] for k in row_keys)):
        sub = [r for r in rows if all(_is(r, k, v) for k, v in zip(row_keys, combo))]
        cells = []
        for v in disp[col_key]["values"]:
            cell = [r for r in sub if _is(r, col_key, v)]
            k, n = _rate(cell)
            vals = [r.get(metric) for r in cell if r["status"] == "completed"] if metric else []
            m = describe(vals).get("p50") if vals else None
            tail = f" ({_fmt(m)})" if m is not None else ""
            if n == 1:
                cells.append(("yes" if k else "no") + tail)
            else:
                cells.append(f"{k}/{n}{tail}" if n else "-")
        L.append("| " + " | ".join(_shown(k, v) for k, v in zip(row_keys, combo)) + " | " + " | ".join(cells) + " |")
    L.append("")
    return L


def _figures(out: Path, rows, metrics, set_num) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    written = []
    ok = np.array([bool(r["success"]) for r in rows])
    for c in metrics:
        name = c.removeprefix("metric.")
        y = np.array([r.get(c) if r.get(c) is not None else np.nan for r in rows], dtype=float)
        fin = np.isfinite(y)
        if not fin.any():
            continue
        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.hist(y[fin], bins=max(5, min(40, int(np.sqrt(fin.sum())) + 1)), color="tab:blue", alpha=0.8)
        ax.set_xlabel(name)
        ax.set_ylabel("samples")
        fig.tight_layout()
        p = figdir / f"hist_{_safe(name)}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        written.append(p)
        if set_num:
            fig, axes = plt.subplots(1, len(set_num), figsize=(3.6 * len(set_num), 3.2), squeeze=False)
            for ax, s in zip(axes[0], set_num):
                x = np.array([r.get(s) if r.get(s) is not None else np.nan for r in rows], dtype=float)
                ax.scatter(x[ok & fin], y[ok & fin], s=8, c="tab:green", label="success")
                ax.scatter(x[~ok & fin], y[~ok & fin], s=8, c="tab:red", label="failure")
                ax.set_xlabel(s.removeprefix("set."))
                ax.set_ylabel(name)
            axes[0][0].legend(fontsize=7)
            fig.tight_layout()
            p = figdir / f"scatter_{_safe(name)}.png"
            fig.savefig(p, dpi=90)
            plt.close(fig)
            written.append(p)
    return written


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in name)
