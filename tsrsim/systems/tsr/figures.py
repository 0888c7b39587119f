r"""Figures of tethered-space-robot capture runs (system ``tsr``), equivalent to the chapter's Figs. 9.6-9.24.

Registered in :data:`tsrsim.analysis.plotting.FIGURES` when ``tsrsim plot`` meets a TSR log (the
plug-in's ``figures``). Drawn from the log alone: ``/tsr/state``, ``/tsr/target``,
``/tsr/command``, ``/tsr/contact``, ``/controller/state`` (``xi_d, e, r, Q``; ARTC adds
``rho_hat, Theta_hat_norm``), the ``controller_gains`` metadata and the ``scenario.yaml``
attachment (the plant's ``d_b``). Angles are drawn in degrees.

=============================== ====================== ===============================================
file                            chapter figure         content
=============================== ====================== ===============================================
fig9_6_trajectory.png           9.6                    tether end A (and desired), gripper centroid,
                                                       handle axis in the orbital plane
fig9_7_8_attitude.png           9.7, 9.8               psi and psi_d, e_psi, |e_psi| vs the 0.01 deg band
fig9_9_10_alpha.png             9.9, 9.10              alpha and alpha_d, e_alpha, |e_alpha| (0.01 deg band)
fig9_11_12_length.png           9.11, 9.12             l and l_d, e_l, |e_l| (0.01 m band)
fig9_13_rates.png               9.13                   l', alpha', psi' and the desired rates
fig9_14_error_function.png      9.14                   r = e' + Lambda e, with ARTC's boundary layer
fig9_14b_adaptation.png         (companion of 9.14)    ARTC's rho_hat and |Theta_hat|_F
fig9_15_18_impact_forces.png    9.15-9.18              |F| per contact place, places in contact
fig9_19_20_overall_contact.png  9.19, 9.20             sum over places: F_x, F_y, M_z
fig9_21_control_inputs.png      9.21                   T, F_O (x, y), tau_z
fig9_21b_generalized_force.png  (companion of 9.21)    Q = (Q_l, Q_alpha / l, Q_psi)
fig9_22_target_mrp.png          9.22                   target attitude sigma (MRP)
fig9_23_target_yaw.png          9.23                   target yaw psi_t (Euler angle) and spin rate
fig9_24_target_position.png     9.24                   target position change
=============================== ====================== ===============================================

The error figures (9.7-9.12, 9.14, the companions) need ``/controller/state``: a run without
it (controller ``none``) is left out with a note, and the figure is skipped when no run has it.
In 9.7-9.12 such a run still shows its measured coordinate in panel (a).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from tsrsim.analysis.plotting import (CONTROLLER_TOPIC, Run, SkipFigure, controlled_runs, finish, legend_key,
                                      new_figure, panel, positive, register_figure)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["PLACES", "desired_rates", "gripper_centroid", "tether_end"]

_TSR = "tsr"
_STATE, _TARGET, _COMMAND, _CONTACT = "/tsr/state", "/tsr/target", "/tsr/command", "/tsr/contact"
_CTRL = CONTROLLER_TOPIC
_COORDS = ("l", "alpha", "psi")  # order of the controller's vectors
#: the contact places (tsrsim.systems.tsr.contact.TSR_PLACES, docs/model/tsr.md): 6 finger links and the front plane
PLACES = ("a0a1", "a1a2", "b0b1", "b1b2", "c0c1", "c1c2", "front_plane")
#: the chapter's convergence bands (section 9.3, docs/model/tsr.md; tsrsim.analysis.summary uses the same)
_BAND = {"l": 0.01, "alpha": 0.01, "psi": 0.01}  # m, deg, deg
_DEG = np.degrees(1.0)
_EXCURSION = 5.0  # a start-up peak larger than this times the later peak is left outside the axis
_LATE = 0.05  # "later": after this fraction of the run
_DESIRED = "-."  # line style of desired values (dashed lines are bands)


# --------------------------------------------------------------------------- data helpers
def _controlled(runs: Sequence[Run], notes: list[str], need: str = "e") -> list[Run]:
    """The runs whose ``/controller/state`` has field ``need``; notes the others."""
    return controlled_runs(runs, notes, need, needs_what="rho_hat (controller artc)" if need == "rho_hat" else None)


def _ctrl(run: Run, key: str) -> tuple[np.ndarray, np.ndarray]:
    return run.series(_CTRL, key, 3)


def _xi(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """``(t, xi)``: measured (l m, alpha rad, psi rad) as an (n, 3) array; psi unwrapped."""
    t, l = run.series(_STATE, "xi.l")
    cols = [l] + [run.series(_STATE, f"xi.{c}")[1] for c in _COORDS[1:]]
    xi = np.stack(cols, axis=1) if len(t) else np.zeros((0, 3))
    xi[:, 2] = np.unwrap(xi[:, 2])
    return t, xi


def _xid(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """``(t, xi')``: measured rates (m/s, rad/s, rad/s) as an (n, 3) array."""
    t, ld = run.series(_STATE, "xid.l")
    cols = [ld] + [run.series(_STATE, f"xid.{c}")[1] for c in _COORDS[1:]]
    return t, (np.stack(cols, axis=1) if len(t) else np.zeros((0, 3)))


def tether_end(t_xi: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Point A = l (cos alpha, sin alpha) in the orbital plane, m, from ``(t, xi)`` (any xi: measured or desired)."""
    _, xi = t_xi
    return np.stack([xi[:, 0] * np.cos(xi[:, 1]), xi[:, 0] * np.sin(xi[:, 1])], axis=1)


def _plant_d_b(run: Run) -> np.ndarray | None:
    """The simulated gripper's ``d_b`` (A to centroid, body axes, m) from the log's scenario."""
    cache = run._cache
    if "d_b" not in cache:
        cache["d_b"] = None
        text = run.log.attachments.get("scenario.yaml")
        if text is not None:
            import yaml

            try:
                d_b = np.asarray(yaml.safe_load(text)["tsr"]["gripper"]["d_b_m"], dtype=float)
            except (yaml.YAMLError, KeyError, TypeError, ValueError):
                d_b = None
            if d_b is not None and d_b.shape == (2,) and np.isfinite(d_b).all():
                cache["d_b"] = d_b
    return cache["d_b"]


def gripper_centroid(run: Run) -> np.ndarray | None:
    """Gripper centroid r_b = A + R(psi) d_b (docs/model/tsr.md), m, (n, 2); None without d_b in the log."""
    d_b = _plant_d_b(run)
    if d_b is None:
        return None
    t, xi = _xi(run)
    c, s = np.cos(xi[:, 2]), np.sin(xi[:, 2])
    A = tether_end((t, xi))
    return A + np.stack([c * d_b[0] - s * d_b[1], s * d_b[0] + c * d_b[1]], axis=1)


def desired_rates(run: Run) -> tuple[np.ndarray, np.ndarray] | None:
    r"""``(t, xi_d')`` at the controller's steps: ``xi' + r - Lambda e`` (``r = e' + Lambda e``,
    ``e' = xi_d' - xi'``), with Lambda from the log's gains; None without ``r``, ``e`` or Lambda."""
    if not {"e", "r"} <= set(run.fields(_CTRL)):
        return None
    lam = run.gain("Lambda")
    if lam is None or lam.shape not in ((), (3,)):
        return None
    tc, e = _ctrl(run, "e")
    _, r = _ctrl(run, "r")
    t, xid = _xid(run)
    if len(t) == 0 or len(tc) == 0:
        return None
    measured = np.stack([np.interp(tc, t, xid[:, i]) for i in range(3)], axis=1)
    return tc, measured + r - lam * e


def _contact(run: Run, place: str) -> tuple[np.ndarray, np.ndarray] | None:
    """``(t, (F_x, F_y, M_z))`` of place ``place`` (gripper on target), or None if not logged."""
    if not run.has(_CONTACT) or place not in run.log.messages[_CONTACT][0][1].get("F_N", {}):
        return None
    return run.series(_CONTACT, f"F_N.{place}", 3)


def _places(run: Run, notes: list[str]) -> list[str]:
    """The places of ``PLACES`` the run's log has; notes the missing ones."""
    if not run.has(_CONTACT):
        notes.append(f"{run.label}: no {_CONTACT}; not drawn")
        return []
    have = run.log.messages[_CONTACT][0][1].get("F_N", {})
    missing = [p for p in PLACES if p not in have]
    if missing:
        notes.append(f"{run.label}: no contact place(s) {', '.join(missing)} on {_CONTACT}")
    return [p for p in PLACES if p in have]


def _zoom_past_startup(ax, curves: Sequence[tuple[np.ndarray, np.ndarray]], unit: str,
                       nonnegative: bool = False) -> None:
    """If the curves' peak dwarfs everything after the first few per cent of the run, fit the
    axis to the rest and print the peak (a start-up spike would flatten everything else).
    ``nonnegative``: the curves are magnitudes (the axis starts just below 0)."""
    peak, t_peak, late, t0, t1 = 0.0, 0.0, 0.0, np.inf, -np.inf
    for t, y in curves:
        if len(t):
            t0, t1 = min(t0, float(t[0])), max(t1, float(t[-1]))
    if not np.isfinite(t0) or t1 <= t0:
        return
    cut = t0 + _LATE * (t1 - t0)
    for t, y in curves:
        a = np.abs(np.asarray(y, dtype=float))
        if not len(a) or not np.isfinite(a).any():
            continue
        i = int(np.nanargmax(a))
        if a[i] > peak:
            peak, t_peak = float(a[i]), float(t[i])
        tail = a[t > cut]
        if len(tail) and np.isfinite(tail).any():
            late = max(late, float(np.nanmax(tail)))
    if late > 0 and peak > _EXCURSION * late:
        ax.set_ylim(-0.06 * late if nonnegative else -1.2 * late, 1.2 * late)
        ax.text(0.99, 0.95, f"peak |.| = {peak:.3g} {unit} at t = {t_peak:.2f} s, beyond this axis",
                transform=ax.transAxes, ha="right", va="top", fontsize="small")


def _min_span(ax, half: float) -> None:
    """Widen the y axis to at least +-``half`` about its middle, so that round-off (1e-17 in a
    planar run's out-of-plane components) shows as the flat zero it is, not as a curve."""
    lo, hi = ax.get_ylim()
    if hi - lo < 2 * half:
        mid = 0.5 * (lo + hi)
        ax.set_ylim(mid - half, mid + half)


def _no_offset(ax) -> None:
    """Plain tick labels (198.25, 89.98), not an offset that hides the value."""
    ax.ticklabel_format(axis="y", useOffset=False)


# --------------------------------------------------------------------------- Fig. 9.6
@register_figure(_TSR, "fig9_6_trajectory.png")
def fig9_6_trajectory(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Tether end A (measured and desired), gripper centroid and handle in the orbital plane (the chapter's Fig. 9.6)."""
    from matplotlib.lines import Line2D

    fig, axes = _xy_figure(3, "Trajectories in the orbital plane (cf. the chapter's Fig. 9.6)")
    ax = axes[0]
    panel(ax[0], "a", r"tether end $A = l(\cos\alpha, \sin\alpha)$ and its desired path", "y (m)")
    panel(ax[1], "b", r"gripper centroid $r_b = A + R(\psi) d_b$", "y (m)")
    panel(ax[2], "c", "handle axis (capture component t1t2)", "y (m)")
    desired = False
    for run in runs:
        t, xi = _xi(run)
        if not len(t):
            notes.append(f"{run.label}: no {_STATE}; panels (a), (b) leave it out")
        else:
            _path(ax[0], tether_end((t, xi)), run.color, "-")
            if "xi_d" in run.fields(_CTRL):
                tc, xi_d = _ctrl(run, "xi_d")
                _path(ax[0], tether_end((tc, xi_d)), run.color, _DESIRED)
                desired = True
            else:
                what = f"no xi_d on {_CTRL}" if run.has(_CTRL) else f"no {_CTRL}"
                notes.append(f"{run.label}: {what} (controller {run.meta.get('controller', '?')}); "
                             "panel (a) shows the measured path only")
            rb = gripper_centroid(run)
            if rb is None:
                notes.append(f"{run.label}: no d_b in the log's scenario.yaml; panel (b) leaves it out")
            else:
                _path(ax[1], rb, run.color, "-")
        th, h = run.series(_TARGET, "handle_O", 3)
        if len(th):
            _path(ax[2], h[:, :2], run.color, "-")
        else:
            notes.append(f"{run.label}: no {_TARGET}; panel (c) leaves it out")
    # The paths are cm long at 200 m from the platform: plain tick labels and equal scales.
    for a in ax:
        a.ticklabel_format(useOffset=False)
        a.set_aspect("equal", adjustable="datalim")
        a.tick_params(axis="x", labelrotation=30)
    extra = [legend_key("k", "measured")]
    if desired:
        extra.append(legend_key("k", r"desired, from $\xi_d$", _DESIRED))
    extra += [Line2D([], [], color="k", marker="o", linestyle="none", label="start"),
              Line2D([], [], color="k", marker="s", linestyle="none", label="end")]
    fig = finish(fig, axes, runs, extra)
    for a in ax:
        a.set_xlabel("x (m)")
    return fig


def _xy_figure(ncols: int, title: str):
    """One row of x-y panels with their own axis ranges (:func:`tsrsim.analysis.plotting.new_figure`)."""
    return new_figure(1, ncols, title, width_in=4.4 * ncols, height_in=5.4, sharex=False)


def _path(ax, xy: np.ndarray, color: str, linestyle: str) -> None:
    if not len(xy):
        return
    ax.plot(xy[:, 0], xy[:, 1], color=color, linestyle=linestyle)
    fill = color if linestyle == "-" else "none"
    ax.plot(*xy[0], marker="o", color=color, markerfacecolor=fill, linestyle="none")
    ax.plot(*xy[-1], marker="s", color=color, markerfacecolor=fill, linestyle="none")


# --------------------------------------------------------------------------- Figs. 9.7-9.12
_COORD_TEXT = {
    "psi": (r"\psi", "TSR attitude (gripper yaw)", "deg", ("9.7", "9.8")),
    "alpha": (r"\alpha", "in-plane angle of the tether", "deg", ("9.9", "9.10")),
    "l": ("l", "tether length", "m", ("9.11", "9.12")),
}


def _coordinate_figure(runs: Sequence[Run], notes: list[str], coord: str) -> Figure:
    """A coordinate with its desired value, its tracking error, and |error| against the chapter's band."""
    left_out: list[str] = []
    try:
        controlled = _controlled(runs, left_out, "e")
    except SkipFigure:
        notes.extend(left_out)
        raise
    # Otherwise a run without a controller is drawn in panel (a) and noted below.
    i = _COORDS.index(coord)
    tex, what, unit, (fa, fb) = _COORD_TEXT[coord]
    scale = 1.0 if coord == "l" else _DEG
    band = _BAND[coord]
    fig, axes = new_figure(3, 1, f"{what[0].upper() + what[1:]} ${tex}$ and its tracking error "
                              f"(cf. the chapter's Figs. {fa}, {fb})")
    ax = axes[:, 0]
    panel(ax[0], "a", f"{what}: measured (solid), desired ${tex}_d$ (dash-dot)", f"${tex}$ ({unit})")
    panel(ax[1], "b", rf"tracking error $e_{{{tex}}} = {tex}_d - {tex}$", rf"$e_{{{tex}}}$ ({unit})")
    panel(ax[2], "c", "|tracking error| and the chapter's convergence band", rf"$|e_{{{tex}}}|$ ({unit})")
    _no_offset(ax[0])
    ax[2].set_yscale("log")
    for run in runs:
        t, xi = _xi(run)
        ax[0].plot(t, scale * xi[:, i], color=run.color)
        if run not in controlled:
            ctrl = run.meta.get("controller", "?")
            notes.append(f"{run.label}: no {_CTRL} (controller {ctrl}); measured value only, no desired value or error")
            continue
        tc, xi_d = _ctrl(run, "xi_d")
        _, e = _ctrl(run, "e")
        desired = np.unwrap(xi_d[:, i]) if coord == "psi" else xi_d[:, i]
        ax[0].plot(tc, scale * desired, color=run.color, linestyle=_DESIRED)
        ax[1].plot(tc, scale * e[:, i], color=run.color)
        ax[2].plot(tc, positive(scale * np.abs(e[:, i])), color=run.color)
    for sign in (1, -1):
        ax[1].axhline(sign * band, color="k", linestyle="--", linewidth=1)
    ax[2].axhline(band, color="k", linestyle="--", linewidth=1)
    extra = [legend_key("grey", rf"desired ${tex}_d$ (a)", _DESIRED),
             legend_key("k", rf"the chapter's band $\pm${band:g} {unit} (b, c)", "--")]
    return finish(fig, axes, runs, extra)


@register_figure(_TSR, "fig9_7_8_attitude.png")
def fig9_7_8_attitude(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Attitude psi of the TSR, desired psi_d and tracking error (the chapter's Figs. 9.7, 9.8)."""
    return _coordinate_figure(runs, notes, "psi")


@register_figure(_TSR, "fig9_9_10_alpha.png")
def fig9_9_10_alpha(runs: Sequence[Run], notes: list[str]) -> Figure:
    """In-plane tether angle alpha, alpha_d and tracking error (the chapter's Figs. 9.9, 9.10)."""
    return _coordinate_figure(runs, notes, "alpha")


@register_figure(_TSR, "fig9_11_12_length.png")
def fig9_11_12_length(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Tether length l, l_d and tracking error (the chapter's Figs. 9.11, 9.12)."""
    return _coordinate_figure(runs, notes, "l")


# --------------------------------------------------------------------------- Figs. 9.13, 9.14
@register_figure(_TSR, "fig9_13_rates.png")
def fig9_13_rates(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Rates of attitude, in-plane angle and length, measured and desired (the chapter's Fig. 9.13)."""
    fig, axes = new_figure(3, 1, r"Rates $\dot\psi$, $\dot\alpha$, $\dot l$: measured and desired "
                              "(cf. the chapter's Fig. 9.13)")
    ax = axes[:, 0]
    panel(ax[0], "a", "attitude rate", r"$\dot\psi$ (deg/s)")
    panel(ax[1], "b", "in-plane angular rate of the tether", r"$\dot\alpha$ (deg/s)")
    panel(ax[2], "c", "tether length rate", r"$\dot l$ (m/s)")
    rows = {2: ax[0], 1: ax[1], 0: ax[2]}
    drawn_desired = False
    for run in runs:
        t, xid = _xid(run)
        des = desired_rates(run)
        if des is None:
            why = (f"no {_CTRL} (controller {run.meta.get('controller', '?')})" if not run.has(_CTRL)
                   else "no r, e or Lambda in the log")
            notes.append(f"{run.label}: {why}; measured rates only")
        for i, a in rows.items():
            scale = 1.0 if i == 0 else _DEG
            a.plot(t, scale * xid[:, i], color=run.color)
            if des is not None:
                a.plot(des[0], scale * des[1][:, i], color=run.color, linestyle=_DESIRED)
                drawn_desired = True
    extra = [legend_key("k", r"desired $\dot\xi_d = \dot\xi + r - \Lambda e$", _DESIRED)] if drawn_desired else []
    return finish(fig, axes, runs, extra)


@register_figure(_TSR, "fig9_14_error_function.png")
def fig9_14_error_function(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Error function r = e' + Lambda e, with ARTC's boundary layer +-epsilon (the chapter's Fig. 9.14)."""
    runs = _controlled(runs, notes, "r")
    fig, axes = new_figure(3, 1, r"Error function $r = \dot e + \Lambda e$ (cf. the chapter's Fig. 9.14)")
    ax = axes[:, 0]
    panel(ax[0], "a", r"attitude component", r"$r_\psi$ (deg/s)")
    panel(ax[1], "b", r"in-plane angle component", r"$r_\alpha$ (deg/s)")
    panel(ax[2], "c", r"length component", r"$r_l$ (m/s)")
    rows = {2: ax[0], 1: ax[1], 0: ax[2]}
    eps = {}
    for run in runs:
        tc, r = _ctrl(run, "r")
        for i, a in rows.items():
            a.plot(tc, (1.0 if i == 0 else _DEG) * r[:, i], color=run.color)
        e = run.gain("epsilon")
        if e is not None and e.shape in ((), (3,)):
            eps[run.label] = np.broadcast_to(e, (3,))
    shared = len({tuple(v) for v in eps.values()}) == 1
    colors = {"k": next(iter(eps.values()))} if shared else {r.color: eps[r.label] for r in runs if r.label in eps}
    for i, a in rows.items():
        for color, band in colors.items():
            for sign in (1, -1):
                a.axhline(sign * band[i] * (1.0 if i == 0 else _DEG), color=color, linestyle="--", linewidth=1)
    extra = []
    if eps:
        extra.append(legend_key("k" if shared else "grey", r"$\pm\epsilon$ (boundary layer of ARTC's sat$(r/\epsilon)$)",
                          "--"))
    return finish(fig, axes, runs, extra)


@register_figure(_TSR, "fig9_14b_adaptation.png")
def fig9_14b_adaptation(runs: Sequence[Run], notes: list[str]) -> Figure:
    """ARTC's uncertainty estimate rho_hat and weight norm |Theta_hat|_F (companion of the chapter's Fig. 9.14)."""
    runs = _controlled(runs, notes, "rho_hat")
    fig, axes = new_figure(4, 1, r"ARTC adaptation: RBF estimate $\hat\rho = \hat\Theta^T\Phi$ and "
                              r"$\|\hat\Theta\|_F$ (companion of the chapter's Fig. 9.14)")
    ax = axes[:, 0]
    panel(ax[0], "a", r"estimate, $Q_\psi$ entry", r"$\hat\rho_\psi$ (N m)")
    panel(ax[1], "b", r"estimate, $Q_\alpha / l$ entry", r"$\hat\rho_\alpha$ (N)")
    panel(ax[2], "c", r"estimate, $Q_l$ entry", r"$\hat\rho_l$ (N)")
    panel(ax[3], "d", "norm of the RBF weights", r"$\|\hat\Theta\|_F$ (-)")
    for run in runs:
        tc, rho = _ctrl(run, "rho_hat")
        for a, i in zip(ax[:3], (2, 1, 0)):
            a.plot(tc, rho[:, i], color=run.color)
        if "Theta_hat_norm" in run.fields(_CTRL):
            ax[3].plot(*run.series(_CTRL, "Theta_hat_norm"), color=run.color)
        else:
            notes.append(f"{run.label}: no Theta_hat_norm on {_CTRL}; panel (d) leaves it out")
    return finish(fig, axes, runs)


# --------------------------------------------------------------------------- Figs. 9.15-9.20
_PLACE_TEXT = {
    "a0a1": "finger a, link a0a1", "a1a2": "finger a, link a1a2",
    "b0b1": "finger b, link b0b1", "b1b2": "finger b, link b1b2",
    "c0c1": "finger c, link c0c1", "c1c2": "finger c, link c1c2",
    "front_plane": "front plane (palm)",
}
_PLACE_SEED = {"a": "9.15", "b": "9.16", "c": "9.17", "f": "9.18"}


@register_figure(_TSR, "fig9_15_18_impact_forces.png")
def fig9_15_18_impact_forces(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Impact force magnitude on every contact place, and how many places touch (the chapter's Figs. 9.15-9.18)."""
    fig, axes = new_figure(4, 2, "Impact forces per contact place, |F| in the orbital plane (cf. the chapter's Figs. 9.15-9.18)",
                        width_in=12.0)
    cells = list(axes.flat)
    places = {run.label: _places(run, notes) for run in runs}
    if not any(places.values()):
        raise SkipFigure(f"no log has {_CONTACT}")
    for k, place in enumerate(PLACES):
        a = cells[k]
        panel(a, "abcdefg"[k], f"{_PLACE_TEXT[place]} (the chapter's Fig. {_PLACE_SEED[place[0]]})", r"$|F|$ (N)")
        curves = []
        for run in runs:
            if place in places[run.label]:
                t, F = _contact(run, place)
                curves.append((t, np.hypot(F[:, 0], F[:, 1])))
                a.plot(*curves[-1], color=run.color)
        _zoom_past_startup(a, curves, "N", nonnegative=True)
    a = cells[-1]
    panel(a, "h", "number of places in contact", "places (-)")
    for run in runs:
        if places[run.label] and "active" in run.log.messages[_CONTACT][0][1]:
            act = [run.series(_CONTACT, f"active.{p}")[1] for p in places[run.label]
                   if p in run.log.messages[_CONTACT][0][1]["active"]]
            if act:
                t = run.series(_CONTACT, "t")[0]
                a.step(t, np.sum(np.stack(act, axis=1), axis=1), where="post", color=run.color)
    a.yaxis.get_major_locator().set_params(integer=True)
    return finish(fig, axes, runs)


def _total_wrench(run: Run, places: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(t, sum over places of (F_x, F_y, M_z))``; the moments share the capture-centre reference."""
    t, W = None, None
    for p in places:
        tp, Fp = _contact(run, p)
        t, W = (tp, Fp.copy()) if W is None else (t, W + Fp)
    return t, W


@register_figure(_TSR, "fig9_19_20_overall_contact.png")
def fig9_19_20_overall_contact(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Overall contact force and torque between gripper and target, summed over the places (the chapter's Figs. 9.19, 9.20)."""
    fig, axes = new_figure(3, 1, "Overall contact force and torque of the gripper on the target "
                              "(cf. the chapter's Figs. 9.19, 9.20)")
    ax = axes[:, 0]
    panel(ax[0], "a", "sum over the 7 places, along orbital x (Fig. 9.19); on the gripper: the opposite",
           r"$F_x$ (N)")
    panel(ax[1], "b", "force along orbital y (Fig. 9.19)", r"$F_y$ (N)")
    panel(ax[2], "c", "torque about z at the capture-area centre (Fig. 9.20)", r"$M_z$ (N m)")
    curves = [[], [], []]
    for run in runs:
        places = _places(run, notes)
        if not places:
            continue
        t, W = _total_wrench(run, places)
        for j in range(3):
            ax[j].plot(t, W[:, j], color=run.color)
            curves[j].append((t, W[:, j]))
    if not curves[0]:
        raise SkipFigure(f"no log has {_CONTACT}")
    for a, c, unit in zip(ax, curves, ("N", "N", "N m")):
        _zoom_past_startup(a, c, unit)
    return finish(fig, axes, runs)


# --------------------------------------------------------------------------- Fig. 9.21
@register_figure(_TSR, "fig9_21_control_inputs.png")
def fig9_21_control_inputs(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Reel tension, thrust and torque commanded (after the limits) (the chapter's Fig. 9.21)."""
    runs_cmd = [r for r in runs if r.has(_COMMAND)]
    for run in runs:
        if run not in runs_cmd:
            notes.append(f"{run.label}: no {_COMMAND}; not drawn")
    if not runs_cmd:
        raise SkipFigure(f"no log has {_COMMAND}")
    fig, axes = new_figure(4, 1, "Control inputs of the TSR, as applied (cf. the chapter's Fig. 9.21)")
    ax = axes[:, 0]
    panel(ax[0], "a", "reel tension (pulls A toward the platform)", r"$T$ (N)")
    panel(ax[1], "b", "thrust at the gripper centroid, orbital x", r"$F_{O,x}$ (N)")
    panel(ax[2], "c", "thrust at the gripper centroid, orbital y", r"$F_{O,y}$ (N)")
    panel(ax[3], "d", "torque about z", r"$\tau_z$ (N m)")
    curves = [[], [], [], []]
    for run in runs_cmd:
        t, T = run.series(_COMMAND, "T")
        _, F = run.series(_COMMAND, "F_O", 2)
        _, tau = run.series(_COMMAND, "tau_z")
        for j, y in enumerate((T, F[:, 0], F[:, 1], tau)):
            ax[j].plot(t, y, color=run.color)
            curves[j].append((t, y))
    for a, c, unit in zip(ax, curves, ("N", "N", "N", "N m")):
        _zoom_past_startup(a, c, unit)
    return finish(fig, axes, runs_cmd)


@register_figure(_TSR, "fig9_21b_generalized_force.png")
def fig9_21b_generalized_force(runs: Sequence[Run], notes: list[str]) -> Figure:
    """The controllers' generalized force Q (the chapter's form) before allocation (companion of the chapter's Fig. 9.21)."""
    runs = _controlled(runs, notes, "Q")
    fig, axes = new_figure(3, 1, r"Generalized force $Q = (Q_l, Q_\alpha / l, Q_\psi)$ commanded by the law "
                              "(companion of the chapter's Fig. 9.21)")
    ax = axes[:, 0]
    panel(ax[0], "a", "attitude entry", r"$Q_\psi$ (N m)")
    panel(ax[1], "b", "in-plane angle entry, divided by l", r"$Q_\alpha / l$ (N)")
    panel(ax[2], "c", "length entry", r"$Q_l$ (N)")
    curves = [[], [], []]
    for run in runs:
        tc, Q = _ctrl(run, "Q")
        for j, i in enumerate((2, 1, 0)):
            ax[j].plot(tc, Q[:, i], color=run.color)
            curves[j].append((tc, Q[:, i]))
    for a, c, unit in zip(ax, curves, ("N m", "N", "N")):
        _zoom_past_startup(a, c, unit)
    return finish(fig, axes, runs)


# --------------------------------------------------------------------------- Figs. 9.22-9.24
def _target_runs(runs: Sequence[Run], notes: list[str]) -> list[Run]:
    keep = [r for r in runs if r.has(_TARGET)]
    for run in runs:
        if run not in keep:
            notes.append(f"{run.label}: no {_TARGET}; not drawn")
    if not keep:
        raise SkipFigure(f"no log has {_TARGET}")
    return keep


@register_figure(_TSR, "fig9_22_target_mrp.png")
def fig9_22_target_mrp(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Target attitude as modified Rodrigues parameters (the chapter's Fig. 9.22)."""
    runs = _target_runs(runs, notes)
    fig, axes = new_figure(3, 1, r"Target attitude $\sigma$ (MRP, orbital frame) during capture (cf. the chapter's Fig. 9.22)")
    ax = axes[:, 0]
    for j, name in enumerate("123"):
        panel(ax[j], "abc"[j], f"MRP component {name}" + (" (planar spin: about z)" if j == 2 else ""),
               rf"$\sigma_{name}$ (-)")
    for run in runs:
        t, s = run.series(_TARGET, "sigma", 3)
        for j in range(3):
            ax[j].plot(t, s[:, j], color=run.color)
    for a in ax:
        _min_span(a, 1e-3)  # sigma = tan(angle / 4) e: 1e-3 is 0.23 deg
    return finish(fig, axes, runs)


@register_figure(_TSR, "fig9_23_target_yaw.png")
def fig9_23_target_yaw(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Target yaw (the Euler angle of a planar spin) and spin rate (the chapter's Fig. 9.23)."""
    runs = _target_runs(runs, notes)
    fig, axes = new_figure(2, 1, r"Target Euler angle (yaw $\psi_t$) and spin rate during capture (cf. the chapter's Fig. 9.23)")
    ax = axes[:, 0]
    panel(ax[0], "a", r"target yaw $\psi_t$ about z (for a planar spin the Euler angle; unwrapped)",
           r"$\psi_t$ (deg)")
    panel(ax[1], "b", "target spin rate about z", r"$\omega_{t,z}$ (deg/s)")
    for run in runs:
        t, yaw = run.series(_TARGET, "psi_t")
        _, w = run.series(_TARGET, "omega_z")
        ax[0].plot(t, _DEG * yaw, color=run.color)
        ax[1].plot(t, _DEG * w, color=run.color)
    return finish(fig, axes, runs)


@register_figure(_TSR, "fig9_24_target_position.png")
def fig9_24_target_position(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Change of the target's centroid position from its initial value (the chapter's Fig. 9.24)."""
    runs = _target_runs(runs, notes)
    fig, axes = new_figure(3, 1, "Position change of the target centroid, orbital frame (cf. the chapter's Fig. 9.24)")
    ax = axes[:, 0]
    for j, name in enumerate("xyz"):
        panel(ax[j], "abc"[j], f"along orbital {name}", rf"$\Delta {name}_t$ (m)")
    for run in runs:
        t, r = run.series(_TARGET, "r_O", 3)
        if len(t):
            for j in range(3):
                ax[j].plot(t, r[:, j] - r[0, j], color=run.color)
    for a in ax:
        _min_span(a, 1e-3)
    return finish(fig, axes, runs)
