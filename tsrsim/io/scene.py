"""Foxglove visuals: a frame transform per body and scene primitives for the geoms.

Foxglove does not read MJCF, so each body is a frame ``<body name>`` whose parent is
``world`` (the orbital frame), and each visible geom one scene entity drawn in its body's
frame (``frame_locked``, so it follows ``/tf``). Geoms of the world body are drawn in
``world``.

Which geoms: those MuJoCo draws by default (what ``mjv_updateScene`` lists with a default
``mjvOption``): colour alpha > 0 and geom group shown by the default option (groups 0, 1, 2;
a group outside 0-5 is always shown). The colour is the geom's ``rgba``, or its material's
when the geom has a material and keeps MuJoCo's default rgba (0.5 0.5 0.5 1), as MuJoCo does.

How each MuJoCo type becomes Foxglove primitives (Foxglove has no capsule, ellipsoid or plane):

========== ===================================================================================
box        one cube, size = 2 x half-sizes
sphere     one sphere, diameter 2 r
ellipsoid  one sphere with a non-uniform size (Foxglove's sphere size is per axis)
cylinder   one cylinder along the geom's z, diameter 2 r, length 2 h
capsule    one cylinder (2 r, 2 h) and two spheres (diameter 2 r) centred at +-h on the geom's z
plane      a cube 2 x half-sizes wide and :data:`PLANE_THICKNESS_M` thick, its top face on the
           plane (MuJoCo's plane surface; it collides below). A plane of size 0 (infinite) is
           drawn ``vis.map.zfar * stat.extent`` half-wide (the far clipping distance of
           MuJoCo's free camera)
mesh       a triangle list: the compiled mesh's vertices (in the geom frame) and faces
hfield/sdf not drawn; the entity of each such geom is still written, with no primitive and
           metadata ``omitted`` saying why
========== ===================================================================================

Every entity carries metadata ``geom`` (name or ``geom<id>``), ``type`` (the MuJoCo type name
without ``mjGEOM_``) and ``body``, so a user who clicks a primitive in Foxglove sees which geom
it is (and tests can compare the scene with the model).
"""
from __future__ import annotations

import mujoco
import numpy as np

PLANE_THICKNESS_M = 1e-3
"""Thickness of the cube that stands for a MuJoCo plane (m)."""

_DEFAULT_RGBA = (0.5, 0.5, 0.5, 1.0)
_G = mujoco.mjtGeom


def _name(model, obj, i: int, prefix: str) -> str:
    return mujoco.mj_id2name(model, obj, i) or f"{prefix}{i}"


def geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    """The colour MuJoCo draws geom ``g`` with (geom rgba, or its material's, see module doc)."""
    rgba = model.geom_rgba[g]
    mat = int(model.geom_matid[g])
    if mat >= 0 and tuple(float(c) for c in rgba) == _DEFAULT_RGBA:
        return model.mat_rgba[mat]
    return rgba


def visible_geoms(model: mujoco.MjModel, option: mujoco.MjvOption | None = None) -> list[int]:
    """Ids of the geoms MuJoCo draws under ``option`` (default: MuJoCo's default option)."""
    groups = (option or mujoco.MjvOption()).geomgroup
    out = []
    for g in range(model.ngeom):
        group = int(model.geom_group[g])
        if 0 <= group < len(groups) and not groups[group]:
            continue
        if geom_rgba(model, g)[3] <= 0:
            continue
        out.append(g)
    return out


def _pose(pos, quat_wxyz) -> dict:
    w, x, y, z = (float(v) for v in quat_wxyz)
    return {"position": {"x": float(pos[0]), "y": float(pos[1]), "z": float(pos[2])},
            "orientation": {"x": x, "y": y, "z": z, "w": w}}


def _xyz(a, b, c) -> dict:
    return {"x": float(a), "y": float(b), "z": float(c)}


def _rotate(quat_wxyz, v) -> np.ndarray:
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=float), np.asarray(quat_wxyz, dtype=float))
    return out


def geom_primitives(model: mujoco.MjModel, g: int) -> dict:
    """The Foxglove primitives of geom ``g`` in its body's frame: a dict of primitive lists
    (``cubes``, ``spheres``, ``cylinders``, ``triangles``) and ``omitted`` (a reason, or "")."""
    prims: dict = {"cubes": [], "spheres": [], "cylinders": [], "triangles": [], "omitted": ""}
    gt = _G(int(model.geom_type[g]))  # geom_type is a numpy integer: make it the enum first
    pos, quat = model.geom_pos[g], model.geom_quat[g]
    pose = _pose(pos, quat)
    c = geom_rgba(model, g)
    color = {"r": float(c[0]), "g": float(c[1]), "b": float(c[2]), "a": float(c[3])}
    s = model.geom_size[g]
    if gt == _G.mjGEOM_BOX:
        prims["cubes"].append({"pose": pose, "size": _xyz(2 * s[0], 2 * s[1], 2 * s[2]), "color": color})
    elif gt == _G.mjGEOM_SPHERE:
        prims["spheres"].append({"pose": pose, "size": _xyz(2 * s[0], 2 * s[0], 2 * s[0]), "color": color})
    elif gt == _G.mjGEOM_ELLIPSOID:
        prims["spheres"].append({"pose": pose, "size": _xyz(2 * s[0], 2 * s[1], 2 * s[2]), "color": color})
    elif gt in (_G.mjGEOM_CYLINDER, _G.mjGEOM_CAPSULE):
        r, h = s[0], s[1]
        prims["cylinders"].append({"pose": pose, "size": _xyz(2 * r, 2 * r, 2 * h),
                                   "bottom_scale": 1.0, "top_scale": 1.0, "color": color})
        if gt == _G.mjGEOM_CAPSULE:
            axis = _rotate(quat, (0.0, 0.0, h))
            for sign in (1.0, -1.0):
                prims["spheres"].append({"pose": _pose(pos + sign * axis, quat),
                                         "size": _xyz(2 * r, 2 * r, 2 * r), "color": color})
    elif gt == _G.mjGEOM_PLANE:
        far = float(model.vis.map.zfar * model.stat.extent)
        hx, hy = (float(v) if v > 0 else far for v in s[:2])
        centre = pos + _rotate(quat, (0.0, 0.0, -PLANE_THICKNESS_M / 2))
        prims["cubes"].append({"pose": _pose(centre, quat), "size": _xyz(2 * hx, 2 * hy, PLANE_THICKNESS_M),
                               "color": color})
    elif gt == _G.mjGEOM_MESH:
        mid = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        f0, nf = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        verts = model.mesh_vert[v0:v0 + nv]
        prims["triangles"].append({
            "pose": pose, "points": [_xyz(*v) for v in verts.tolist()], "color": color, "colors": [],
            "indices": model.mesh_face[f0:f0 + nf].ravel().tolist(),
        })
    else:
        prims["omitted"] = f"{gt.name[len('mjGEOM_'):].lower()} geoms are not drawn in Foxglove"
    return prims


class BodyFrames:
    """Builds foxglove.FrameTransforms and a foxglove.SceneUpdate for one model."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        self.ids = np.arange(1, model.nbody)
        self.names = [_name(model, mujoco.mjtObj.mjOBJ_BODY, int(i), "body") for i in self.ids]
        # every body but the world: views of MjData's arrays, made once (each attribute access
        # of MjData builds a new array object)
        self._xpos, self._xquat = data.xpos[1:], data.xquat[1:]

    def transforms(self) -> list[tuple]:
        """``(parent, child, position, quaternion w x y z)`` of every body but the world."""
        return list(zip(["world"] * len(self.names), self.names, self._xpos.tolist(), self._xquat.tolist()))

    def frame_of(self, body_id: int) -> str:
        """The Foxglove frame a body's geoms are drawn in."""
        return "world" if body_id == 0 else self.names[body_id - 1]

    def scene_update(self, t: dict) -> dict:
        """A SceneUpdate with one frame-locked entity per visible geom (see the module doc)."""
        m = self.model
        entities = []
        for g in visible_geoms(m):
            frame = self.frame_of(int(m.geom_bodyid[g]))
            gname = _name(m, mujoco.mjtObj.mjOBJ_GEOM, g, "geom")
            prims = geom_primitives(m, g)
            omitted = prims.pop("omitted")
            metadata = [{"key": "geom", "value": gname},
                        {"key": "type", "value": _G(int(m.geom_type[g])).name[len("mjGEOM_"):].lower()},
                        {"key": "body", "value": frame}]
            if omitted:
                metadata.append({"key": "omitted", "value": omitted})
            entities.append({
                "timestamp": t, "frame_id": frame, "id": f"{frame}/{gname}", "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": True, "metadata": metadata, "arrows": [], **prims,
                "lines": [], "texts": [], "models": [],
            })
        return {"deletions": [], "entities": entities}
