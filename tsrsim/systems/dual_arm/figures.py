r"""Figures of dual-arm detumble runs (system ``dual_arm``), equivalent to the paper's Figs. 3-9.

Registered in :data:`tsrsim.analysis.plotting.FIGURES` when ``tsrsim plot`` meets a dual-arm log
(the plug-in's ``figures``). Drawn from the log alone: ``/dual_arm/state``, ``/dual_arm/command``,
``/dual_arm/momentum``, ``/controller/state`` (``e, e_dot``; tde_asmc adds ``s, k``) and the
``controller_gains`` metadata (``eps``). The paper: Zhang et al. 2017, section 5;
docs/model/dual-arm.md.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from tsrsim.analysis.plotting import (CONTROLLER_TOPIC, Run, controlled_runs, derivative, finish, legend_key,
                                      new_figure, panel, positive, register_figure)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["target_attitude"]

_DA = "dual_arm"
_STATE, _COMMAND, _MOMENTUM, _CTRL = "/dual_arm/state", "/dual_arm/command", "/dual_arm/momentum", CONTROLLER_TOPIC
_Q = ("base_theta", "a1", "a2", "a3", "b1", "b2", "b3")  # order of the controller's vectors
_N = len(_Q)
_BAND_ZOOM = 5.0  # a band wider than this times the peak |s| is left outside the axis
_Q_TEX = (r"\theta_b", "a_1", "a_2", "a_3", "b_1", "b_2", "b_3")


def _controlled(runs: Sequence[Run], notes: list[str], need: str = "e") -> list[Run]:
    """The runs whose ``/controller/state`` has field ``need``; notes the others."""
    return controlled_runs(runs, notes, need, "adaptive gains k (controller tde_asmc)" if need == "k" else None)


def _ctrl(run: Run, key: str) -> tuple[np.ndarray, np.ndarray]:
    return run.series(_CTRL, key, _N)


@register_figure(_DA, "fig3_base.png")
def fig3_base(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Base attitude tracking errors and base torque (the paper's Fig. 3 (a)-(d))."""
    runs = _controlled(runs, notes)
    fig, axes = new_figure(4, 1, "Base tracking errors and base torque (cf. the paper's Fig. 3)")
    ax = axes[:, 0]
    panel(ax[0], "a", "base attitude error", r"$e_{\theta_b}$ (rad)")
    panel(ax[1], "b", "base angular-rate error", r"$\dot e_{\theta_b}$ (rad/s)")
    panel(ax[2], "c", r"base angular-acceleration error (numerical $d/dt$ of $\dot e$)",
           r"$\ddot e_{\theta_b}$ (rad/s$^2$)")
    panel(ax[3], "d", "torque on the base centroid", r"$\tau_b$ (N m)")
    for run in runs:
        t, e = _ctrl(run, "e")
        _, ed = _ctrl(run, "e_dot")
        tu, tau = run.series(_COMMAND, "u.base_torque")
        ax[0].plot(t, e[:, 0], color=run.color)
        ax[1].plot(t, ed[:, 0], color=run.color)
        ax[2].plot(t, derivative(t, ed[:, 0]), color=run.color)
        ax[3].plot(tu, tau, color=run.color)
    return finish(fig, axes, runs)


def target_attitude(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s, theta_t)``: the target's attitude in the orbital frame, rad.

    The target's axes are those of arm a's link 3 and the joint angles are relative
    (docs/model/dual-arm.md), so ``theta_t = base_theta + a1 + a2 + a3``.
    """
    t, theta = run.series(_STATE, "q.base_theta")
    for joint in ("a1", "a2", "a3"):
        theta = theta + run.series(_STATE, f"q.{joint}")[1]
    return t, theta


@register_figure(_DA, "fig4_target.png")
def fig4_target(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Target spin-rate error, spin rate and attitude (the paper's Fig. 4)."""
    fig, axes = new_figure(3, 1, "Motion of the grasped target (cf. the paper's Fig. 4)")
    ax = axes[:, 0]
    panel(ax[0], "a", r"target spin-rate error $|\omega_t - 0|$ (desired: at rest)", r"$|\omega_t|$ (rad/s)")
    panel(ax[1], "b", "target absolute spin rate", r"$\omega_t$ (rad/s)")
    panel(ax[2], "c", r"target attitude $\theta_b + a_1 + a_2 + a_3$", r"$\theta_t$ (rad)")
    ax[0].set_yscale("log")
    for run in runs:
        t, w = run.series(_MOMENTUM, "target_rate")
        ax[0].plot(t, positive(np.abs(w)), color=run.color)
        ax[1].plot(t, w, color=run.color)
        ax[2].plot(*target_attitude(run), color=run.color)
    return finish(fig, axes, runs)


@register_figure(_DA, "fig5_momentum.png")
def fig5_momentum(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Compound-system momentum and kinetic energy (the paper's Fig. 5)."""
    fig, axes = new_figure(3, 1, "Momentum of the compound system (cf. the paper's Fig. 5)")
    ax = axes[:, 0]
    panel(ax[0], "a", "angular momentum about the system CoM, z", r"$L_z$ (kg m$^2$/s)")
    panel(ax[1], "b", "linear momentum magnitude (conserved: no force on the base)", r"$|P|$ (kg m/s)")
    panel(ax[2], "c", "kinetic energy", r"$T$ (J)")
    for run in runs:
        t, Lz = run.series(_MOMENTUM, "L_z")
        _, P = run.series(_MOMENTUM, "P", 3)
        _, ke = run.series(_MOMENTUM, "kinetic_energy")
        ax[0].plot(t, Lz, color=run.color)
        ax[1].plot(t, np.linalg.norm(P, axis=1), color=run.color)
        ax[2].plot(t, ke, color=run.color)
    return finish(fig, axes, runs)


def _arm_figure(runs: Sequence[Run], notes: list[str], arm: str, paper_fig: int) -> Figure:
    """Tracking errors e, e_dot and joint torques of arm ``arm`` ('a' or 'b'): joints in rows."""
    runs = _controlled(runs, notes)
    role = "mission arm a (holds the target)" if arm == "a" else "auxiliary arm b"
    fig, axes = new_figure(3, 3, f"Tracking errors and joint torques of the {role} (cf. the paper's Fig. {paper_fig})",
                        width_in=12.0)
    letters = iter("abcdefghi")
    for row, j in enumerate((1, 2, 3)):
        i = _Q.index(f"{arm}{j}")
        name = _Q_TEX[i]
        panel(axes[row, 0], next(letters), f"joint {arm}{j} angle error", rf"$e_{{{name}}}$ (rad)")
        panel(axes[row, 1], next(letters), f"joint {arm}{j} rate error", rf"$\dot e_{{{name}}}$ (rad/s)")
        panel(axes[row, 2], next(letters), f"joint {arm}{j} torque", rf"$\tau_{{{name}}}$ (N m)")
        for run in runs:
            t, e = _ctrl(run, "e")
            _, ed = _ctrl(run, "e_dot")
            tu, tau = run.series(_COMMAND, f"u.tau_{arm}{j}")
            axes[row, 0].plot(t, e[:, i], color=run.color)
            axes[row, 1].plot(t, ed[:, i], color=run.color)
            axes[row, 2].plot(tu, tau, color=run.color)
    return finish(fig, axes, runs)


@register_figure(_DA, "fig6_arm_a.png")
def fig6_arm_a(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Arm a tracking errors and joint torques (the paper's Fig. 6)."""
    return _arm_figure(runs, notes, "a", 6)


@register_figure(_DA, "fig7_arm_b.png")
def fig7_arm_b(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Arm b tracking errors and joint torques (the paper's Fig. 7)."""
    return _arm_figure(runs, notes, "b", 7)


def _per_coordinate(runs: Sequence[Run], key: str, title: str, ylabel: str, bands: bool) -> Figure:
    """One panel per controlled coordinate of controller vector ``key``; ±eps bands if asked."""
    fig, axes = new_figure(4, 2, title, width_in=11.0)
    axes[-1, -1].set_axis_off()
    eps = {run.label: run.gain("eps") for run in runs} if bands else {}
    eps = {k: v for k, v in eps.items() if v is not None and v.shape == (_N,)}
    shared = len({tuple(v) for v in eps.values()}) == 1
    extra = []
    for i, ax in enumerate(axes.flat[:_N]):
        panel(ax, "abcdefg"[i], _Q[i], ylabel.format(_Q_TEX[i]))
        peak = 0.0
        for run in runs:
            t, v = _ctrl(run, key)
            ax.plot(t, v[:, i], color=run.color)
            if len(t) and np.isfinite(v[:, i]).any():
                peak = max(peak, float(np.nanmax(np.abs(v[:, i]))))
        # One black band when all runs share eps, else one band per run in its colour.
        colors = {"k": next(iter(eps.values()))} if shared else {r.color: eps[r.label] for r in runs if r.label in eps}
        for color, band in colors.items():
            for sign in (1, -1):
                ax.axhline(sign * band[i], color=color, linestyle="--", linewidth=1)
        widest = max((float(band[i]) for band in colors.values()), default=0.0)
        if peak > 0 and widest > _BAND_ZOOM * peak:
            # Far inside the band: a band-scaled axis would flatten s to a line; zoom on s
            # and say where the band is.
            ax.set_ylim(-1.2 * peak, 1.2 * peak)
            ax.text(0.99, 0.95, rf"$\pm\varepsilon$ = {widest:g} rad/s, beyond this axis", transform=ax.transAxes,
                    ha="right", va="top", fontsize="small")
    if eps:
        extra.append(legend_key("k" if shared else "grey", linestyle="--",
                          label=r"$\pm\varepsilon_i$ (adaptive-law band)"))
    # The last cell is empty: its neighbour above is the bottom of its column, so it gets the
    # time ticks and label that sharex hid.
    axes[-2, -1].xaxis.set_tick_params(labelbottom=True)
    axes[-2, -1].set_xlabel("t (s)")
    return finish(fig, axes, runs, extra)


@register_figure(_DA, "fig8_sliding.png")
def fig8_sliding(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Sliding variables s_i with their ±eps_i bands (the paper's Fig. 8)."""
    runs = _controlled(runs, notes, "s")
    for run in runs:
        if run.gain("eps") is None:
            notes.append(f"{run.label}: no eps in its controller gains; no band drawn")
    return _per_coordinate(runs, "s", r"Sliding variables $s_i = \dot e_i + K_{\lambda,i} e_i$ (cf. the paper's Fig. 8)",
                           r"$s_{{{}}}$ (rad/s)", bands=True)


@register_figure(_DA, "fig8b_gains.png")
def fig8b_gains(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Adaptive switching gains k_i (with the paper's Fig. 8: they drive s_i back into the band)."""
    runs = _controlled(runs, notes, "k")
    return _per_coordinate(runs, "k", r"Adaptive switching gains $k_i$ (companion of the paper's Fig. 8)",
                           r"$k_{{{}}}$ (rad/s$^2$)", bands=False)


@register_figure(_DA, "fig9_cases.png", min_runs=2)
def fig9_cases(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Angular momentum and worst normalised sliding variable of every run (the paper's Fig. 9)."""
    fig, axes = new_figure(2, 1, "Robustness: momentum reduction and sliding variables of every run (cf. the paper's Fig. 9)")
    ax = axes[:, 0]
    panel(ax[0], "a", "compound-system angular momentum", r"$L_z$ (kg m$^2$/s)")
    panel(ax[1], "b", r"worst sliding variable relative to its band (< 1: inside every band)",
           r"$\max_i |s_i| / \varepsilon_i$ (-)")
    ax[1].set_yscale("log")
    ax[1].axhline(1.0, color="k", linestyle="--", linewidth=1)
    for run in runs:
        t, Lz = run.series(_MOMENTUM, "L_z")
        ax[0].plot(t, Lz, color=run.color)
    # A run without eps (controller tde) is measured against the band of the others when they
    # all share one, so that tde and tde_asmc compare on the paper's criterion.
    known = [e for e in (r.gain("eps") for r in runs) if e is not None and e.shape == (_N,)]
    common = known[0] if known and all(np.array_equal(e, known[0]) for e in known) else None
    for run in runs:
        if "s" not in run.fields(_CTRL):
            notes.append(f"{run.label}: no sliding variables logged (controller {run.meta.get('controller', '?')}); "
                         "panel (b) leaves it out")
            continue
        eps = run.gain("eps")
        if eps is None or eps.shape != (_N,):
            if common is None:
                notes.append(f"{run.label}: no eps and no common eps of the other runs; panel (b) leaves it out")
                continue
            eps = common
            notes.append(f"{run.label}: no eps of its own; panel (b) uses the other runs' eps {eps.tolist()}")
        t, s = _ctrl(run, "s")
        ax[1].plot(t, positive(np.max(np.abs(s) / eps, axis=1, initial=0.0)), color=run.color)
    edge = legend_key("k", linestyle="--", label=r"band edge $|s_i| = \varepsilon_i$")
    return finish(fig, axes, runs, [edge])
