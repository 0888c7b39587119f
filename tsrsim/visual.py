"""Foxglove visuals: a frame transform per body and scene primitives for the geoms.

Foxglove does not read MJCF, so each body is a frame ``<body name>`` whose parent is
``world`` (the orbital frame), and each geom a primitive drawn in its body's frame.
"""
from __future__ import annotations

import mujoco
import numpy as np


class BodyFrames:
    """Builds foxglove.FrameTransforms and a foxglove.SceneUpdate for one model."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        self.ids = np.arange(1, model.nbody)
        self.names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(i)) for i in self.ids]

    def transforms(self) -> list[tuple]:
        d = self.data
        pos = d.xpos[self.ids].tolist()
        quat = d.xquat[self.ids].tolist()
        return [("world", n, p, q) for n, p, q in zip(self.names, pos, quat)]

    def scene_update(self, t: dict) -> dict:
        """A SceneUpdate with one entity per body (its geoms as primitives), frame locked."""
        m = self.model
        entities = []
        for bid, bname in zip(self.ids, self.names):
            cubes, cylinders, spheres = [], [], []
            for g in range(m.ngeom):
                if m.geom_bodyid[g] != bid:
                    continue
                pos = m.geom_pos[g]
                q = m.geom_quat[g]
                pose = {
                    "position": {"x": float(pos[0]), "y": float(pos[1]), "z": float(pos[2])},
                    "orientation": {"x": float(q[1]), "y": float(q[2]), "z": float(q[3]), "w": float(q[0])},
                }
                rgba = m.geom_rgba[g]
                color = {"r": float(rgba[0]), "g": float(rgba[1]), "b": float(rgba[2]), "a": float(rgba[3])}
                s = m.geom_size[g]
                gt = m.geom_type[g]
                if gt == mujoco.mjtGeom.mjGEOM_BOX:
                    cubes.append({"pose": pose, "size": {"x": 2 * s[0], "y": 2 * s[1], "z": 2 * s[2]}, "color": color})
                elif gt in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
                    # Capsules drawn as cylinders of the full length (caps omitted).
                    length = 2 * s[1] + (2 * s[0] if gt == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0)
                    cylinders.append({"pose": pose, "size": {"x": 2 * s[0], "y": 2 * s[0], "z": length},
                                      "bottom_scale": 1.0, "top_scale": 1.0, "color": color})
                elif gt == mujoco.mjtGeom.mjGEOM_SPHERE:
                    spheres.append({"pose": pose, "size": {"x": 2 * s[0], "y": 2 * s[0], "z": 2 * s[0]}, "color": color})
            if not (cubes or cylinders or spheres):
                continue
            entities.append({
                "timestamp": t, "frame_id": bname, "id": bname, "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": True, "metadata": [], "arrows": [], "cubes": cubes, "spheres": spheres,
                "cylinders": cylinders, "lines": [], "triangles": [], "texts": [], "models": [],
            })
        return {"deletions": [], "entities": entities}
