"""The Foxglove view of a run: the scene, the schemas, the layouts.

* ``/scene`` holds every geom MuJoCo itself draws by default, with its type, size, pose and
  colour. The reference is MuJoCo's own abstract visualisation (``mjv_updateScene`` with a
  default ``mjvOption``), which shares no code with :mod:`tsrsim.io.scene`: its geom list, each
  geom's world pose, size and rgba. Checked for every bundled scenario (from a short real run)
  and for a hand-built model with every geom type.
* Every message of a real log validates against the JSON schema the log embeds for its channel,
  and ``/tf``, ``/scene`` against Foxglove's official schemas (the ``foxglove-schemas-protobuf`` package: tests/foxglove_official.py).
* ``foxglove/<system>.json`` layouts name topics, fields and frames that a real log has.
"""
from __future__ import annotations

import collections
import json
from functools import lru_cache
from pathlib import Path

import jsonschema
import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader

from foxglove_official import official_errors
from tsrsim.io.log import read_log
from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation
from tsrsim.io.scene import PLANE_THICKNESS_M, BodyFrames

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted(p.stem for p in (ROOT / "scenarios").glob("*.yaml"))
LAYOUTS = ROOT / "foxglove"
TOL = 2e-6  # mjvGeom holds float32 values (relative 6e-8); poses here are within a few metres
RUN_S = 0.05  # a real run of a few control steps: the scene is written at t = 0


def _validator(schema: dict) -> jsonschema.protocols.Validator:
    cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
    cls.check_schema(schema)
    return cls(schema)


@lru_cache(maxsize=None)
def _run(name: str, tmp: str) -> Path:
    path = Path(tmp) / f"{name}.mcap"
    result = Simulation(load_scenario(name)).run(path, duration=RUN_S)
    assert result.status == "completed", result.status
    return path


@pytest.fixture(scope="module")
def logdir(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("foxglove_logs"))


# --------------------------------------------------------------------------- MuJoCo's own view
def _mjv_geoms(model: mujoco.MjModel, data: mujoco.MjData) -> dict[int, mujoco.MjvGeom]:
    """The geoms MuJoCo draws by default, by geom id (its abstract scene, all categories)."""
    scn = mujoco.MjvScene(model, maxgeom=model.ngeom + 1000)
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), mujoco.MjvPerturb(), mujoco.MjvCamera(),
                           mujoco.mjtCatBit.mjCAT_ALL, scn)
    out = {}
    for i in range(scn.ngeom):
        g = scn.geoms[i]
        if g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
            out[int(g.objid)] = g
    return out


def _quat_to_mat(q_xyzw) -> np.ndarray:
    x, y, z, w = q_xyzw
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.array([w, x, y, z], dtype=float))
    return R.reshape(3, 3)


def _world(frames: dict[str, tuple[np.ndarray, np.ndarray]], frame_id: str, pose: dict):
    """World position and rotation matrix of a primitive ``pose`` in frame ``frame_id``."""
    p_b, R_b = frames[frame_id]
    p = np.array([pose["position"][k] for k in "xyz"])
    R = _quat_to_mat([pose["orientation"][k] for k in "xyzw"])
    return p_b + R_b @ p, R_b @ R


def _frames_from_tf(tf_message: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    frames = {"world": (np.zeros(3), np.eye(3))}
    for t in tf_message["transforms"]:
        assert t["parent_frame_id"] == "world"
        frames[t["child_frame_id"]] = (np.array([t["translation"][k] for k in "xyz"]),
                                       _quat_to_mat([t["rotation"][k] for k in "xyzw"]))
    return frames


def _vec(d: dict) -> np.ndarray:
    return np.array([d[k] for k in "xyz"])


def _assert_pose(prim, frames, frame_id, pos, mat, what):
    p, R = _world(frames, frame_id, prim["pose"])
    np.testing.assert_allclose(p, pos, atol=TOL, err_msg=f"{what}: position")
    np.testing.assert_allclose(R, mat, atol=TOL, err_msg=f"{what}: orientation")


def assert_scene_matches_mujoco(model, data, scene: dict, frames) -> collections.Counter:
    """Each geom MuJoCo draws is one entity of ``scene``, in its body's frame, of the right
    primitives, world pose, size and colour; nothing else is in the scene. Returns the
    (body, type) counts."""
    ref = _mjv_geoms(model, data)
    by_geom = {}
    for e in scene["entities"]:
        meta = {kv["key"]: kv["value"] for kv in e["metadata"]}
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, meta["geom"])
        if gid < 0:
            gid = int(meta["geom"].removeprefix("geom"))
        assert gid not in by_geom, f"geom {meta['geom']} twice in the scene"
        by_geom[gid] = (e, meta)
    names = {g: mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}" for g in range(model.ngeom)}
    assert sorted(by_geom) == sorted(ref), (
        f"scene geoms {sorted(names[g] for g in by_geom)} != drawn by MuJoCo {sorted(names[g] for g in ref)}")

    counts = collections.Counter()
    for gid, g in ref.items():
        e, meta = by_geom[gid]
        what = f"geom {names[gid]}"
        body = int(model.geom_bodyid[gid])
        frame = "world" if body == 0 else (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or f"body{body}")
        assert e["frame_id"] == frame and e["frame_locked"], what
        gtype = mujoco.mjtGeom(int(g.type)).name.removeprefix("mjGEOM_").lower()
        assert meta["type"] == gtype, what
        counts[frame, gtype] += 1
        pos, mat, size = np.array(g.pos, float), np.array(g.mat, float).reshape(3, 3), np.array(g.size, float)
        kinds = {k: len(e[k]) for k in ("cubes", "spheres", "cylinders", "triangles", "arrows", "lines", "texts", "models")}
        expected_kinds = {
            "box": {"cubes": 1}, "plane": {"cubes": 1}, "sphere": {"spheres": 1}, "ellipsoid": {"spheres": 1},
            "cylinder": {"cylinders": 1}, "capsule": {"cylinders": 1, "spheres": 2}, "mesh": {"triangles": 1},
        }.get(gtype, {})
        assert kinds == {k: expected_kinds.get(k, 0) for k in kinds}, (what, kinds)
        if not expected_kinds:
            assert meta["omitted"], what  # a type tsrsim does not draw says so
            continue
        prims = [p for k in ("cubes", "spheres", "cylinders", "triangles") for p in e[k]]
        for p in prims:
            np.testing.assert_allclose([p["color"][k] for k in "rgba"], g.rgba, atol=1e-7, err_msg=what)
        if gtype == "box":
            _assert_pose(e["cubes"][0], frames, frame, pos, mat, what)
            np.testing.assert_allclose(_vec(e["cubes"][0]["size"]), 2 * size, atol=TOL, err_msg=what)
        elif gtype in ("sphere", "ellipsoid"):
            _assert_pose(e["spheres"][0], frames, frame, pos, mat, what)
            np.testing.assert_allclose(_vec(e["spheres"][0]["size"]), 2 * size, atol=TOL, err_msg=what)
        elif gtype in ("cylinder", "capsule"):
            r, h = size[0], size[2]
            c = e["cylinders"][0]
            _assert_pose(c, frames, frame, pos, mat, what)
            np.testing.assert_allclose(_vec(c["size"]), [2 * r, 2 * r, 2 * h], atol=TOL, err_msg=what)
            assert c["bottom_scale"] == c["top_scale"] == 1.0
            if gtype == "capsule":  # the caps: spheres of the capsule's radius on its axis ends
                ends = sorted(_world(frames, frame, s["pose"])[0].tolist() for s in e["spheres"])
                want = sorted([(pos + mat[:, 2] * h).tolist(), (pos - mat[:, 2] * h).tolist()])
                np.testing.assert_allclose(ends, want, atol=TOL, err_msg=what)
                for s in e["spheres"]:
                    np.testing.assert_allclose(_vec(s["size"]), [2 * r] * 3, atol=TOL, err_msg=what)
        elif gtype == "plane":
            cube = e["cubes"][0]
            p, R = _world(frames, frame, cube["pose"])
            np.testing.assert_allclose(R, mat, atol=TOL, err_msg=what)
            np.testing.assert_allclose(p, pos - mat[:, 2] * PLANE_THICKNESS_M / 2, atol=TOL, err_msg=what)
            sz = _vec(cube["size"])
            assert sz[2] == PLANE_THICKNESS_M
            far = model.vis.map.zfar * model.stat.extent
            np.testing.assert_allclose(sz[:2], [2 * s if s > 0 else 2 * far for s in size[:2]], rtol=1e-6,
                                       err_msg=what)
        elif gtype == "mesh":
            tri = e["triangles"][0]
            p, R = _world(frames, frame, tri["pose"])
            np.testing.assert_allclose(p, pos, atol=TOL, err_msg=what)
            np.testing.assert_allclose(R, mat, atol=TOL, err_msg=what)
            mid = int(g.dataid)
            faces = model.mesh_face[model.mesh_faceadr[mid]:model.mesh_faceadr[mid] + model.mesh_facenum[mid]]
            verts = model.mesh_vert[model.mesh_vertadr[mid]:model.mesh_vertadr[mid] + model.mesh_vertnum[mid]]
            points = np.array([_vec(q) for q in tri["points"]])
            idx = np.array(tri["indices"]).reshape(-1, 3)
            assert len(idx) == len(faces), what
            np.testing.assert_allclose(points[idx], verts[faces], atol=1e-7, err_msg=what)
    return counts


# --------------------------------------------------------------------------- bundled scenarios
@pytest.mark.parametrize("name", SCENARIOS)
def test_scene_has_every_geom_mujoco_draws(name, logdir):
    """The logged /scene of a real run against MuJoCo's own drawing of the compiled model at t = 0."""
    log = read_log(_run(name, logdir))
    (t_scene, scene), = log.messages["/scene"]
    t_tf, tf = log.messages["/tf"][0]
    assert t_scene == t_tf == 0
    sim = Simulation(load_scenario(name))  # the same scenario compiled afresh, at its initial state
    model, data = sim.model, sim.data
    mujoco.mj_forward(model, data)
    frames = _frames_from_tf(tf)
    for b in range(1, model.nbody):  # the logged frames are this model's bodies at t = 0
        p, R = frames[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)]
        np.testing.assert_allclose(p, data.xpos[b], atol=1e-12)
        np.testing.assert_allclose(R, data.xmat[b].reshape(3, 3), atol=1e-12)
    counts = assert_scene_matches_mujoco(model, data, scene, frames)
    assert sum(counts.values()) == len(_mjv_geoms(model, data)) > 0
    if sim.scenario.system == "tsr":  # what the issue saw missing: tether, fingers, handle
        n_seg = sim.scenario.tsr.tether.n_segments
        assert sum(n for (body, _), n in counts.items() if body.startswith("tether_")) >= n_seg
        assert {"a0a1", "a1a2", "b0b1", "b1b2", "c0c1", "c1c2"} <= {body for body, _ in counts}
        assert counts["target", "capsule"] + counts["target", "cylinder"] >= 1  # the handle


# --------------------------------------------------------------------------- every geom type
_ALL_TYPES_XML = """
<mujoco>
  <asset>
    <material name="red" rgba="1 0 0 1"/>
    <mesh name="tet" vertex="0 0 0  0.3 0 0  0 0.2 0  0 0 0.1"/>
    <hfield name="bumps" nrow="3" ncol="3" size="1 1 0.1 0.1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.1" rgba="0.2 0.3 0.4 1"/>
    <geom name="pad" type="plane" size="2 3 0.1" pos="0 0 -1" euler="10 0 0"/>
    <geom name="terrain" type="hfield" hfield="bumps" pos="5 0 0"/>
    <body name="b" pos="0.1 0.2 1" euler="5 15 25">
      <freejoint/>
      <geom name="cap" type="capsule" size="0.1 0.3" pos="0.1 0 0" euler="10 20 30"/>
      <geom name="cap_fromto" type="capsule" fromto="0 0 0 0.5 0.5 0.2" size="0.05"/>
      <geom name="ell" type="ellipsoid" size="0.1 0.2 0.3" euler="0 40 0"/>
      <geom name="cyl_mat" type="cylinder" size="0.1 0.2" material="red"/>
      <geom name="cyl_own" type="cylinder" size="0.1 0.2" material="red" rgba="0 1 0 0.5"/>
      <geom name="ball" type="sphere" size="0.07" pos="0 0.3 0"/>
      <geom name="brick" type="box" size="0.1 0.2 0.3" pos="0 0 0.4" euler="30 0 0"/>
      <geom name="tet" type="mesh" mesh="tet" pos="1 0 0"/>
      <geom name="hidden3" type="sphere" size="0.1" group="3"/>
      <geom name="hidden5" type="box" size="0.1 0.2 0.3" group="5"/>
      <geom name="clear" type="sphere" size="0.1" rgba="1 1 1 0"/>
      <body pos="0 0 -0.5">
        <joint type="hinge"/>
        <geom type="box" size="0.05 0.05 0.05" group="2"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_every_geom_type_against_mujoco():
    model = mujoco.MjModel.from_xml_string(_ALL_TYPES_XML)
    data = mujoco.MjData(model)
    data.qpos[7] = 0.4
    mujoco.mj_forward(model, data)
    bf = BodyFrames(model, data)
    frames = {"world": (np.zeros(3), np.eye(3))}
    for _, child, p, q in bf.transforms():
        frames[child] = (np.array(p), _quat_to_mat([q[1], q[2], q[3], q[0]]))
    scene = bf.scene_update({"sec": 1, "nsec": 0})
    counts = assert_scene_matches_mujoco(model, data, scene, frames)
    assert counts == {("world", "plane"): 2, ("world", "hfield"): 1, ("b", "capsule"): 2,
                      ("b", "ellipsoid"): 1, ("b", "cylinder"): 2, ("b", "sphere"): 1, ("b", "box"): 1,
                      ("b", "mesh"): 1, ("body2", "box"): 1}
    assert official_errors("foxglove.SceneUpdate", scene) == []


# --------------------------------------------------------------------------- schemas
def _tsrsim_json_schemas(name: str) -> dict:
    """The JSON schemas tsrsim documents its protobuf channels with, by topic."""
    from tsrsim.io import schemas
    from tsrsim.systems.dual_arm import schemas as dual_arm_schemas
    from tsrsim.systems.dual_arm.system import ACTUATOR_NAMES, ALL_JOINTS
    from tsrsim.systems.tsr import schemas as tsr_schemas
    from tsrsim.systems.tsr.system import PLACE_NAMES

    return {"/dual_arm/state": schemas.named_state_schema(ALL_JOINTS),
            "/dual_arm/command": schemas.named_command_schema(ACTUATOR_NAMES),
            "/dual_arm/momentum": dual_arm_schemas.MOMENTUM_SCHEMA,
            "/controller/state": schemas.CONTROLLER_STATE_SCHEMA,
            "/tsr/state": tsr_schemas.TSR_STATE_SCHEMA, "/tsr/target": tsr_schemas.TSR_TARGET_SCHEMA,
            "/tsr/command": tsr_schemas.TSR_COMMAND_SCHEMA, "/tsr/contact": tsr_schemas.contact_schema(PLACE_NAMES)}


@pytest.mark.parametrize("name", ["detumble", "vbar_capture"])
def test_every_message_validates_against_the_schema_the_log_embeds(name, logdir):
    path = _run(name, logdir)
    seen = collections.Counter()
    validators = {}
    log = read_log(path)
    schemas = {}
    with open(path, "rb") as f:  # the JSON schema of each channel: the file's own, or (protobuf) tsrsim's
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.topic not in schemas:
                assert (schema.encoding, channel.message_encoding) in (("jsonschema", "json"), ("protobuf", "protobuf"))
                schemas[channel.topic] = schema.encoding
                if schema.encoding == "jsonschema":
                    validators[channel.topic] = _validator(json.loads(schema.data))
    json_schemas = _tsrsim_json_schemas(name)
    for topic, encoding in schemas.items():
        if encoding == "protobuf":
            validators[topic] = _validator(json_schemas[topic])
    for topic in schemas:
        for t_ns, message in log.iter_messages(topic):
            errors = list(validators[topic].iter_errors(message))
            assert not errors, (topic, t_ns, [e.message for e in errors[:3]])
            seen[topic] += 1
    assert seen == {k: len(v) for k, v in log.messages.items()} and len(seen) >= 5


@pytest.mark.parametrize("name", ["detumble", "vbar_capture"])
def test_tf_and_scene_validate_against_official_foxglove_schemas(name, logdir):
    log = read_log(_run(name, logdir))
    assert log.topics["/tf"] == "foxglove.FrameTransforms" and log.topics["/scene"] == "foxglove.SceneUpdate"
    for topic in ("/tf", "/scene"):
        assert log.messages[topic]
        for t_ns, m in log.messages[topic]:
            errors = official_errors(log.topics[topic], m)
            assert not errors, (topic, t_ns, errors[:3])


def test_official_schemas_are_strict_enough_to_fail():
    """The checks above can fail: the official schema rejects what the old scene omitted."""
    entity = {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "b", "id": "b", "lifetime": {"sec": 0, "nsec": 0},
              "frame_locked": True, "metadata": [], "arrows": [], "cubes": [], "spheres": [],
              "cylinders": [], "lines": [], "texts": [], "models": []}  # no "triangles"
    assert official_errors("foxglove.SceneUpdate", {"deletions": [], "entities": [entity]})
    full = {**entity, "triangles": []}
    assert official_errors("foxglove.SceneUpdate", {"deletions": [], "entities": [full]}) == []
    assert official_errors("foxglove.SceneUpdate", {"deletions": [], "entities": [{**full, "frame_locked": "yes"}]})
    assert official_errors("foxglove.SceneUpdate", {"deletions": [], "entities": [{**full, "colour": 1}]})
    assert official_errors("foxglove.FrameTransforms", {"transforms": [{"timestamp": {"sec": 0, "nsec": 2e9}}]})


# --------------------------------------------------------------------------- layouts
def _layout_panels(layout: dict) -> dict[str, dict]:
    """Panel configs by id, for the ids the layout tree places (each must have a config)."""
    placed = []

    def walk(node):
        if isinstance(node, str):
            placed.append(node)
        else:
            assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
            walk(node["first"])
            walk(node["second"])

    walk(layout["layout"])
    assert len(placed) == len(set(placed)) and set(placed) == set(layout["configById"])
    return {p: layout["configById"][p] for p in placed}


def _foxglove_path(path: str) -> tuple[str, str]:
    """'/topic.a.b[2]' -> ('/topic', 'a.b.2') (the message-path subset the layouts use)."""
    topic, _, field = path.partition(".")
    return topic, field.replace("[", ".").replace("]", "")


@pytest.mark.parametrize("system, scenario", [("dual_arm", "detumble"), ("tsr", "vbar_capture")])
def test_layout_names_what_the_log_has(system, scenario, logdir):
    layout = json.loads((LAYOUTS / f"{system}.json").read_text())
    panels = _layout_panels(layout)
    log = read_log(_run(scenario, logdir))
    frames = {t["child_frame_id"] for t in log.messages["/tf"][0][1]["transforms"]} | {"world"}
    three_d = [c for p, c in panels.items() if p.startswith("3D!")]
    plots = [c for p, c in panels.items() if p.startswith("Plot!")]
    assert three_d and plots
    for c in three_d:
        assert c["followTf"] in frames and c["followMode"] in ("follow-pose", "follow-position", "follow-heading")
        assert c.get("fixedFrame", "world") in frames
        assert c["topics"]["/scene"]["visible"] is True
        assert set(c["topics"]) <= set(log.topics)
    n_series = 0
    for c in plots:
        for s in c["paths"]:
            topic, field = _foxglove_path(s["value"])
            assert topic in log.topics, s["value"]
            t, v = log.series(topic, field)  # KeyError if the field is not in the messages
            assert len(t) and np.issubdtype(np.asarray(v).dtype, np.number) and np.asarray(v).ndim == 1, s["value"]
            n_series += 1
    assert n_series >= 4
