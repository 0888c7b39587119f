"""What the capture's videos show (``tsrsim render``; :class:`tsrsim.render.RenderSpec`).

Cameras (``tsrsim.systems.tsr.model.CAMERAS``): ``capture_closeup`` (default) above the gripper
and the handle; ``capture_wide`` from beyond the target, back along the tether toward the
platform. Markers: the orbital frame's axes and the target's spin axis at the target, and an arrow
from the gripper toward the platform; the tether is drawn 2 cm thick (its 3 mm capsules are below
a pixel in any view that shows it). Overlays: ``forces`` (the logged per-place wrenches of
``/tsr/contact`` as arrows on their lines of action), ``tension`` (the logged reel command),
``phase`` (approach / closing / caged / captured, from the state: the system's own cage test).
"""
from __future__ import annotations

import collections
import math

import mujoco
import numpy as np

from tsrsim.render import Arrow, Overlay, RenderSpec, Text, frame_axes
from tsrsim.systems.tsr import model as tm
from tsrsim.systems.tsr.system import CAPTURE_WINDOW_S, PLACE_NAMES

#: contact force arrow length per newton, m/N
FORCE_SCALE_M_N = 0.05
#: the tether's radius as drawn (the renderer's copy of the model only), m
TETHER_DRAWN_RADIUS_M = 0.02


def render_spec(system) -> RenderSpec:
    m = system.model
    tether_bodies = [b for b in range(m.nbody) if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "")
                     .startswith("tether_")]
    attach = m.site("attach").id
    capture = m.site("capture_center").id
    gripper, target, platform = m.body("gripper").id, m.body("target").id, m.body("platform").id
    place_geoms = [m.geom(p.geom).id for p in _places()]

    def markers(frame):
        d = frame.data
        items = frame_axes(d.xipos[target] + np.array([-1.2, 0.0, 0.0]), 0.8, 0.03)
        spin = d.xmat[target].reshape(3, 3)[:, 2]
        items.append(Arrow(d.xipos[target] - 0.9 * spin, 1.8 * spin, (1.0, 0.6, 0.1, 1.0), 0.03, "spin axis"))
        to_platform = d.xpos[platform] - d.xipos[gripper]
        n = np.linalg.norm(to_platform)
        if n > 1.0:
            start = d.site_xpos[attach]
            items.append(Arrow(start, 1.5 * to_platform / n, (0.6, 0.6, 0.6, 1.0), 0.03, "to platform"))
        return items

    def prepare(model):
        # the tether's 3 mm capsules are below a pixel in any view that shows it: 2 cm, yellow
        for g in range(model.ngeom):
            if int(model.geom_bodyid[g]) in tether_bodies:
                model.geom_size[g, 0] = max(model.geom_size[g, 0], TETHER_DRAWN_RADIUS_M)
                model.geom_rgba[g] = (0.95, 0.85, 0.25, 1.0)

    def forces(frame):
        d = frame.data
        c = d.site_xpos[capture]
        items = []
        for name, g in zip(PLACE_NAMES, place_geoms):
            w = frame.logged("/tsr/contact", f"F_N.{name}")
            if w is None:
                continue
            fx, fy, mz = (float(v) for v in w)
            f2 = fx * fx + fy * fy
            if f2 < 1e-4:  # below 0.01 N: no arrow
                continue
            # the line of action: p0 + s F with (p0 - c) x F = M_z; the point on it nearest the place
            F = np.array([fx, fy, 0.0])
            p0 = c + mz * np.array([fy, -fx, 0.0]) / f2
            p = p0 + F * np.dot(d.geom_xpos[g] - p0, F) / f2
            items.append(Arrow(p, FORCE_SCALE_M_N * F, (1.0, 0.15, 0.1, 1.0), 0.015,
                               f"{name} {math.sqrt(f2):.1f} N"))
        return items

    def tension(frame):
        T = frame.logged("/tsr/command", "T")
        return [] if T is None else [Text(f"T = {float(T):6.2f} N (reel)")]

    history = collections.deque()
    cage = {"since": None, "t": -math.inf}

    def phase(frame):
        t = frame.t
        if t < cage["t"]:  # rendering from the start again
            history.clear()
            cage["since"] = None
        cage["t"] = t
        closed, _, inside = system._cage_geometry()
        if t < system.scenario.tsr.fingers.start_s:
            name = "approach"
        elif not closed:
            name = "closing"
        elif not inside:
            name = "closed, handle outside the cage"
        else:
            name = "caged"
        if name == "caged":
            if cage["since"] is None:
                cage["since"] = t
                history.clear()
            history.append((t, *system._relative_motion()))
            while history and history[0][0] < t - CAPTURE_WINDOW_S:
                history.popleft()
            dv, dw = np.sqrt(np.mean(np.square([h[1:] for h in history]), axis=0))
            if t - cage["since"] >= CAPTURE_WINDOW_S and dv < 0.05 and dw < math.radians(2.0):
                name = "captured"
        else:
            cage["since"] = None
        return [Text(f"phase: {name}")]

    return RenderSpec(
        cameras=tuple(tm.CAMERAS),
        overlays={
            "forces": Overlay(forces, tuple(("/tsr/contact", f"F_N.{n}") for n in PLACE_NAMES),
                              "contact force per place (logged), arrows 0.05 m/N"),
            "tension": Overlay(tension, (("/tsr/command", "T"),), "reel tension command (logged), N"),
            "phase": Overlay(phase, (), "approach / closing / caged / captured (the system's cage test, "
                                        "RMS relative motion over the frames of the last second)"),
        },
        markers=markers,
        lookat_body="gripper",
        prepare=prepare,
    )


def _places():
    from tsrsim.systems.tsr.contact import TSR_PLACES

    return TSR_PLACES
