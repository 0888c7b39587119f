"""What the detumble's videos show (``tsrsim render``; :class:`tsrsim.render.RenderSpec`).

Camera ``detumble`` (models/dual_arm/dual_arm.xml): down the orbit normal, following the compound
system's centre of mass. Markers: the orbital frame's axes at the centre of mass and the
target's spin axis (the orbit normal through its centroid: the motion is planar). Overlay
``momentum``: the logged angular momentum L_z of the compound system.
"""
from __future__ import annotations

import numpy as np

from tsrsim.render import Arrow, Overlay, RenderSpec, Text, frame_axes


def render_spec(system) -> RenderSpec:
    base, target = system.base_id, system.target_id

    def markers(frame):
        d = frame.data
        items = frame_axes(d.subtree_com[base] + np.array([0.0, 0.0, 0.3]), 0.5, 0.02)  # above the bodies
        spin = d.xmat[target].reshape(3, 3)[:, 2]
        items.append(Arrow(d.xipos[target] - 0.5 * spin, 1.0 * spin, (1.0, 0.6, 0.1, 1.0), 0.015, "spin axis"))
        return items

    def momentum(frame):
        L = frame.logged("/dual_arm/momentum", "L_z")
        return [] if L is None else [Text(f"L_z = {float(L):8.4f} N m s")]

    return RenderSpec(
        cameras=("detumble",),
        overlays={"momentum": Overlay(momentum, (("/dual_arm/momentum", "L_z"),),
                                      "compound system's angular momentum about its CoM (logged), N m s")},
        markers=markers,
        lookat_body="base",
    )

