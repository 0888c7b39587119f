"""The box's figure: position, velocity, the off-axis position (zero: left out with a note) and thrust."""
from tsrsim.analysis.plotting import finish, new_figure, panel, register_figure


@register_figure("box", "box_motion")
def box_motion(runs, notes):
    fig, axes = new_figure(4, 1, "Box under its thruster")
    ax = axes[:, 0]
    panel(ax[0], "a", "position along x", "x (m)")
    panel(ax[1], "b", "velocity along x", r"$\dot x$ (m/s)")
    panel(ax[2], "c", "position along y (no force: zero)", "y (m)")
    panel(ax[3], "d", "thrust along x, as applied", "F (N)")
    for run in runs:
        ax[0].plot(*run.series("/box/state", "q.x"), color=run.color)
        ax[1].plot(*run.series("/box/state", "qd.vx"), color=run.color)
        ax[2].plot(*run.series("/box/state", "q.y"), color=run.color)
        ax[3].plot(*run.series("/box/command", "u.thrust_x"), color=run.color, drawstyle="steps-post")
    return finish(fig, axes, runs)
