"""Videos of runs: ``tsrsim render LOG --out F.mp4|F.gif|DIR`` and ``tsrsim run ... --video F.mp4``.

A log embeds its compiled model and its scenario (:func:`tsrsim.analysis.replay.load_embedded`);
the renderer rebuilds the system on that model, sets each frame's generalized coordinates from
the system's logged state (``q``/``qd`` of ``system.state_topic``: a list of the full
``qpos``/``qvel``, or a mapping joint name -> value for one-coordinate joints), interpolated
linearly between the logged control steps (quaternions normalised), runs the kinematics and
renders with MuJoCo's offscreen :class:`mujoco.Renderer` (EGL headless). Frames are encoded as
they come (H.264 MP4 or GIF through imageio, the ``video`` extra; PNG files into a directory):
a long run never holds its frames in memory.

What a video shows is the system's (docs/decisions/0502-render-spec-from-the-plugin.md): its
plug-in's ``render`` names a callable ``f(system) -> RenderSpec`` with its cameras (named in its
model; the first is the default), its markers (always drawn) and its overlays (``--overlay``).
An overlay reads the live state of the rendered system and, through :meth:`Frame.logged`, the
logged channels it declares in ``needs`` (sampled at the frame time: the last message at or
before it). This module names no system.
"""
from __future__ import annotations

import copy
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import mujoco
import numpy as np

from tsrsim.errors import LogError, TsrsimError

__all__ = ["Arrow", "Frame", "Line", "Overlay", "RenderInputError", "RenderSpec", "Text", "FrameRenderer",
           "LiveVideo", "frame_times", "kinematics", "open_writer", "render_log", "render_spec", "frame_axes"]

DEFAULT_SIZE = (640, 480)
#: built-in shape resolution of ``quality="fast"`` (slices round an axis, stacks along it)
FAST_SLICES, FAST_STACKS = 16, 8
VIDEO_EXTRA_HINT = "pip install 'tsrsim[video]' (imageio and imageio-ffmpeg)"


class RenderInputError(TsrsimError):
    """A render option or output the renderer cannot use (exit 2)."""

    exit_code = 2


# --------------------------------------------------------------------------- what is drawn
@dataclass(frozen=True)
class Text:
    """A line of text at the image's top left (in the order given)."""

    text: str


@dataclass(frozen=True)
class Arrow:
    """An arrow from ``start`` along ``vector`` (world frame, m), labelled in the image."""

    start: Sequence[float]
    vector: Sequence[float]
    rgba: Sequence[float] = (1.0, 0.2, 0.1, 1.0)
    width: float = 0.02
    label: str = ""


@dataclass(frozen=True)
class Line:
    """A polyline through ``points`` ((n, 3) world frame, m) drawn as capsules of ``width``."""

    points: Any
    rgba: Sequence[float] = (0.9, 0.9, 0.3, 1.0)
    width: float = 0.02


@dataclass(frozen=True)
class Overlay:
    """One ``--overlay`` of a system: ``draw(frame)`` returns what to draw; ``needs``: the
    logged ``(topic, key)`` it reads through :meth:`Frame.logged` (without a log, e.g. during
    ``run --video``, an overlay whose needs are not met is left out)."""

    draw: Callable[["Frame"], Sequence[Any]]
    needs: tuple[tuple[str, str], ...] = ()
    doc: str = ""


@dataclass(frozen=True)
class RenderSpec:
    """What a system's videos show.

    Attributes:
      cameras: names of cameras in the system's model; the first is the default.
      overlays: name -> :class:`Overlay` (``time`` is common to every system).
      markers: ``markers(frame)`` drawn in every frame (e.g. frame axes), or None.
      lookat_body: the body whose subtree centre of mass ``--camera free`` follows (None: the
        model's centre).
      prepare: ``prepare(model)`` changes the renderer's own copy of the model for the eye
        (e.g. a thin cable drawn thicker: one geom drawn fatter costs nothing, an added marker geom a
        draw call per frame), or None.
    """

    cameras: tuple[str, ...] = ()
    overlays: dict[str, Overlay] = field(default_factory=dict)
    markers: Callable[["Frame"], Sequence[Any]] | None = None
    lookat_body: str | None = None
    prepare: Callable[[mujoco.MjModel], None] | None = None


def frame_axes(origin, length: float, width: float) -> list[Arrow]:
    """The world (orbital) frame's x, y, z axes as red, green, blue arrows at ``origin``
    (unlabelled: MuJoCo draws labels at the arrows' common start)."""
    o = np.asarray(origin, dtype=float)
    rgb = ((0.9, 0.15, 0.15, 1.0), (0.15, 0.8, 0.15, 1.0), (0.2, 0.4, 1.0, 1.0))
    return [Arrow(o, length * np.eye(3)[i], rgb[i], width) for i in range(3)]


def _time_overlay(frame: "Frame") -> list:
    return [Text(f"t = {frame.t:7.2f} s")]


COMMON_OVERLAYS = {"time": Overlay(_time_overlay, doc="simulation time")}


def render_spec(system) -> RenderSpec:
    """The :class:`RenderSpec` of ``system`` from its plug-in (an empty one if it has none),
    with the common overlays added."""
    from tsrsim import systems

    ref = getattr(systems.get(system.name), "render", None)
    spec = systems.load(ref)(system) if ref else RenderSpec()
    return RenderSpec(cameras=spec.cameras, overlays={**COMMON_OVERLAYS, **spec.overlays},
                      markers=spec.markers, lookat_body=spec.lookat_body, prepare=spec.prepare)


class Frame:
    """One frame: time ``t`` (s), the rendered ``system`` with its ``model`` and ``data`` at the
    frame's state (kinematics done), and the logged channels sampled at ``t``."""

    def __init__(self, t: float, system, samples: dict | None = None):
        self.t, self.system, self.model, self.data = t, system, system.model, system.data
        self._samples = samples

    @property
    def has_log(self) -> bool:
        return self._samples is not None

    def logged(self, topic: str, key: str):
        """The last logged value of ``topic``'s field ``key`` at or before ``t`` (None: none)."""
        if self._samples is None:
            return None
        return self._samples.get((topic, key))


# --------------------------------------------------------------------------- the log side
def _state_layout(model: mujoco.MjModel, first: dict, path, topic: str) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(column keys, qpos addresses, dof addresses) of the logged state's q and qd."""
    q, qd = first.get("q"), first.get("qd")
    if isinstance(q, list) and isinstance(qd, list):
        if len(q) != model.nq or len(qd) != model.nv:
            raise LogError(f"{path}: '{topic}' q/qd hold {len(q)}/{len(qd)} values; the embedded model has "
                           f"nq = {model.nq}, nv = {model.nv}")
        return ["q", "qd"], np.arange(model.nq), np.arange(model.nv)
    if isinstance(q, dict) and isinstance(qd, dict):
        qadr, dadr = [], []
        for name in q:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0 or int(model.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise LogError(f"{path}: '{topic}' q.{name} is not a hinge or slide joint of the embedded model")
            qadr.append(model.jnt_qposadr[j])
            dadr.append(model.jnt_dofadr[j])
        if len(set(qadr)) != model.nq:
            raise LogError(f"{path}: '{topic}' names {len(q)} joints; the embedded model has nq = {model.nq} "
                           f"(the renderer needs every generalized coordinate)")
        return [f"q.{n}" for n in q] + [f"qd.{n}" for n in qd], np.array(qadr), np.array(dadr)
    raise LogError(f"{path}: '{topic}' messages have no q and qd (lists or joint mappings) to render from")


def _quat_ranges(model: mujoco.MjModel) -> list[int]:
    """qpos addresses where a unit quaternion starts (free and ball joints)."""
    out = []
    for j in range(model.njnt):
        if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE):
            out.append(int(model.jnt_qposadr[j]) + 3)
        elif int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_BALL):
            out.append(int(model.jnt_qposadr[j]))
    return out


class LoggedStates:
    """The logged states of a run and the overlay channels, read once (one array per field,
    chunk by chunk: numbers of every control step, not frames)."""

    def __init__(self, log, model: mujoco.MjModel, topic: str, needs: Sequence[tuple[str, str]]):
        path = log.path
        if topic not in log.topics:
            raise LogError(f"{path}: no '{topic}' channel (the system's state): not a log this renderer can "
                           f"use; topics: {', '.join(sorted(log.topics)) or 'none'}")
        first = log.first(topic)
        if first is None:
            raise LogError(f"{path}: no messages on '{topic}'")
        keys, qadr, dadr = _state_layout(model, first[1], path, topic)
        try:
            t, cols = log.columns(topic, keys)
        except (KeyError, TypeError, ValueError) as exc:
            raise LogError(f"{path}: '{topic}' messages without numeric q and qd ({exc})") from None
        if keys == ["q", "qd"]:
            q, qd = (np.asarray(c, dtype=float) for c in cols)
        else:
            n = len(qadr)
            q = np.column_stack([np.asarray(c, dtype=float) for c in cols[:n]])
            qd = np.column_stack([np.asarray(c, dtype=float) for c in cols[n:]])
        self.t, self.q, self.qd, self.qadr, self.dadr = t, q, qd, qadr, dadr
        self.quats = _quat_ranges(model)
        self.channels: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
        by_topic: dict[str, list[str]] = {}
        for topic_, key in needs:
            by_topic.setdefault(topic_, []).append(key)
        self.missing: list[str] = []
        for topic_, ks in by_topic.items():
            if topic_ not in log.topics:
                self.missing.extend(f"{topic_}:{k}" for k in ks)
                continue
            try:
                tc, vals = log.columns(topic_, ks)
            except KeyError:
                self.missing.extend(f"{topic_}:{k}" for k in ks)
                continue
            for k, v in zip(ks, vals):
                self.channels[(topic_, k)] = (tc, np.asarray(v))
        self.truncated = log.truncated

    @property
    def span(self) -> tuple[float, float]:
        return float(self.t[0]), float(self.t[-1])

    def set_state(self, data: mujoco.MjData, t: float) -> None:
        """``data.qpos``/``qvel`` at time ``t``: linear between the logged steps around it."""
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        i = min(max(i, 0), len(self.t) - 1)
        if i + 1 < len(self.t) and t > self.t[i]:
            w = (t - self.t[i]) / (self.t[i + 1] - self.t[i])
            q0, q1 = self.q[i], self.q[i + 1].copy()
            for a in self.quats:  # the shorter way round
                if np.dot(q0[a:a + 4], q1[a:a + 4]) < 0:
                    q1[a:a + 4] *= -1
            q = (1 - w) * q0 + w * q1
            qd = (1 - w) * self.qd[i] + w * self.qd[i + 1]
        else:
            q, qd = self.q[i], self.qd[i]
        data.qpos[self.qadr] = q
        data.qvel[self.dadr] = qd
        for a in self.quats:
            n = np.linalg.norm(data.qpos[a:a + 4])
            if n > 0:
                data.qpos[a:a + 4] /= n

    def samples(self, t: float) -> dict:
        """Every channel's last value at or before ``t`` (the first one before the first)."""
        out = {}
        for k, (tc, v) in self.channels.items():
            if len(tc):
                out[k] = v[max(0, int(np.searchsorted(tc, t + 1e-12, side="right")) - 1)]
        return out


# --------------------------------------------------------------------------- rendering
def kinematics(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """What a frame reads of ``data``: poses, centres of mass, cameras and lights, velocities.
    Not mj_forward: no forces are computed (a run's passive callback knows only its own MjData)."""
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_camlight(model, data)
    mujoco.mj_comVel(model, data)


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise RenderInputError(f"--size: expected WIDTHxHEIGHT (e.g. 640x480), got {text!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise RenderInputError(f"--size: expected 16..4096 pixels each way, got {text!r}")
    return w, h


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: the bitmap font
        return ImageFont.load_default()


class FrameRenderer:
    """Renders frames of ``system`` (its ``model`` and ``data``) from a named camera or a free one.

    ``quality="fast"`` (the default) renders without shadows, reflections and multisampling,
    and with coarser built-in shapes: with Mesa's software rasteriser these cost several times
    the frame time (docs/decisions/0501-fast-render-defaults.md).
    """

    def __init__(self, system, spec: RenderSpec, *, width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1],
                 camera: str | None = None, azimuth: float = 90.0, elevation: float = -45.0,
                 distance: float | None = None, lookat=None, overlays: Sequence[str] | None = None,
                 quality: str = "fast", has_log: bool = True):
        self.system, self.spec = system, spec
        m = self.model = system.model
        if quality not in ("fast", "high"):
            raise RenderInputError(f"--quality: expected fast or high, got {quality!r}")
        self.quality = quality
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
        if quality == "fast":
            m.vis.quality.offsamples = 0
            # coarser built-in shapes (MuJoCo: 28 slices, 16 stacks): an arrow costs a quarter
            m.vis.quality.numslices = min(int(m.vis.quality.numslices), FAST_SLICES)
            m.vis.quality.numstacks = min(int(m.vis.quality.numstacks), FAST_STACKS)
        if spec.prepare is not None:
            spec.prepare(m)
        self.width, self.height = width, height
        self.camera = self._camera(camera, azimuth, elevation, distance, lookat)
        names = list(spec.overlays) if overlays is None else list(overlays)
        unknown = [n for n in names if n not in spec.overlays]
        if unknown:
            raise RenderInputError(f"--overlay: unknown {', '.join(unknown)} for system {system.name}; "
                                   f"expected some of: {', '.join(spec.overlays)}")
        self.overlays = [(n, spec.overlays[n]) for n in names]
        self.skipped = [n for n, o in self.overlays if o.needs and not has_log]
        self.overlays = [(n, o) for n, o in self.overlays if n not in self.skipped]
        try:
            self._renderer = mujoco.Renderer(m, height, width)
        except Exception as exc:  # noqa: BLE001 (no GL backend: mujoco raises several kinds)
            raise RenderInputError(f"no OpenGL backend for offscreen rendering (MUJOCO_GL="
                                   f"{os.environ.get('MUJOCO_GL', '')!r}): {exc}") from None
        self._font = _font(max(12, height // 30))

    # ---- camera
    def _camera(self, name, azimuth, elevation, distance, lookat):
        m = self.model
        cams = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(m.ncam)]
        if name is None:
            name = next((c for c in self.spec.cameras if c in cams), "free")
        if name != "free":
            if name not in cams:
                raise RenderInputError(f"--camera: no camera {name!r} in the model; expected one of: "
                                       f"{', '.join([*cams, 'free'])}")
            self.camera_name = name
            return name
        self.camera_name = "free"
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.azimuth, cam.elevation = float(azimuth), float(elevation)
        cam.distance = float(distance) if distance is not None else 1.5 * float(m.stat.extent)
        self._lookat = None if lookat is None else np.asarray(lookat, dtype=float)
        self._lookat_body = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.spec.lookat_body)
                             if self.spec.lookat_body else -1)
        cam.lookat[:] = self._lookat if self._lookat is not None else m.stat.center
        return cam

    def _follow(self, data) -> None:
        if isinstance(self.camera, mujoco.MjvCamera) and self._lookat is None and self._lookat_body >= 0:
            self.camera.lookat[:] = data.subtree_com[self._lookat_body]

    # ---- one frame
    def render(self, frame: Frame) -> np.ndarray:
        """The (height, width, 3) uint8 image of ``frame`` (its data at the frame's state,
        kinematics done)."""
        data = frame.data
        self._follow(data)
        r = self._renderer
        r.update_scene(data, self.camera)
        scene = r.scene
        if self.quality == "fast":
            scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        items = list(self.spec.markers(frame)) if self.spec.markers is not None else []
        for _, overlay in self.overlays:
            items.extend(overlay.draw(frame))
        texts = []
        for item in items:
            if isinstance(item, Text):
                texts.append(item.text)
            elif isinstance(item, Arrow):
                self._arrow(scene, item)
            elif isinstance(item, Line):
                pts = np.asarray(item.points, dtype=float)
                for a, b in zip(pts[:-1], pts[1:]):
                    self._connector(scene, mujoco.mjtGeom.mjGEOM_CAPSULE, item.width, a, b, item.rgba, "")
        image = r.render()
        if texts:
            image = self._text(image, texts)
        return image

    def _connector(self, scene, kind, width, a, b, rgba, label) -> None:
        if scene.ngeom >= scene.maxgeom or np.allclose(a, b):
            return
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.zeros(9), np.asarray(rgba, dtype=np.float32))
        mujoco.mjv_connector(g, kind, width, np.asarray(a, dtype=float), np.asarray(b, dtype=float))
        g.label = label[:99]
        scene.ngeom += 1

    def _arrow(self, scene, arrow: Arrow) -> None:
        a = np.asarray(arrow.start, dtype=float)
        self._connector(scene, mujoco.mjtGeom.mjGEOM_ARROW, arrow.width, a, a + np.asarray(arrow.vector, dtype=float),
                        arrow.rgba, arrow.label)

    def _text(self, image: np.ndarray, lines: list[str]) -> np.ndarray:
        from PIL import Image, ImageDraw

        text = "\n".join(lines)
        pad = max(4, self.height // 120)
        box = ImageDraw.Draw(Image.new("L", (1, 1))).multiline_textbbox((pad, pad), text, font=self._font)
        w, h = min(self.width, box[2] + 2 * pad), min(self.height, box[3] + 2 * pad)
        # Only the text's corner goes through PIL (a whole-frame round trip costs more).
        patch = Image.new("RGB", (w, h), (0, 0, 0))
        ImageDraw.Draw(patch).multiline_text((pad, pad), text, font=self._font, fill=(255, 255, 255))
        out = image if image.flags.writeable else image.copy()
        out[:h, :w] = np.asarray(patch)
        return out

    def close(self) -> None:
        self._renderer.close()


# --------------------------------------------------------------------------- writers
class _PngDir:
    def __init__(self, path: Path):
        self.path, self.n = path, 0

    def append(self, image: np.ndarray) -> None:
        from PIL import Image

        Image.fromarray(image).save(self.path / f"frame_{self.n:06d}.png")
        self.n += 1

    def close(self) -> None:
        pass


class _PngFile:
    """One still (``--out F.png``)."""

    def __init__(self, path: Path):
        self.path = path

    def append(self, image: np.ndarray) -> None:
        from PIL import Image

        Image.fromarray(image).save(self.path)

    def close(self) -> None:
        pass


class _ImageioWriter:
    def __init__(self, writer):
        self._w = writer

    def append(self, image: np.ndarray) -> None:
        self._w.append_data(image)

    def close(self) -> None:
        self._w.close()


def _check_writable(out: Path) -> None:
    """Create ``out`` (and its folder) empty, or say in one line why it cannot be written."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with open(out, "wb"):
            pass
    except OSError as exc:
        raise RenderInputError(f"--out {out}: cannot write there ({exc.strerror})") from None


def _check_target(out: Path, inputs) -> None:
    from tsrsim.paths import check_output_target

    if out.suffix or out.is_symlink() or not out.is_dir():  # (a directory of frames: an existing one is fine)
        check_output_target(out, inputs=inputs)


def open_writer(out, fps: float, size: tuple[int, int], inputs=()):
    """A frame sink for ``out``: ``.mp4`` (H.264), ``.gif``, ``.png`` (one still), or a directory
    of PNG files (a path without a suffix). Checks the output can be written before any frame:
    never through a symbolic link, never over one of ``inputs`` (the log rendered), never a
    device (:func:`tsrsim.paths.check_output_target`; docs/decisions/0301-output-files.md)."""
    out = Path(out)
    suffix = out.suffix.lower()
    _check_target(out, inputs)
    if suffix in (".mp4", ".gif"):
        try:
            import imageio.v2 as imageio
        except ImportError:
            raise RenderInputError(f"--out {out}: writing {suffix} needs imageio: {VIDEO_EXTRA_HINT}") from None
        _check_writable(out)
        if suffix == ".mp4":
            if size[0] % 2 or size[1] % 2:
                raise RenderInputError(f"--size: H.264 needs even width and height, got {size[0]}x{size[1]}")
            try:
                import imageio_ffmpeg  # noqa: F401
            except ImportError:
                raise RenderInputError(f"--out {out}: writing MP4 needs imageio-ffmpeg: {VIDEO_EXTRA_HINT}") from None
            writer = imageio.get_writer(out, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                        pixelformat="yuv420p", quality=7, macro_block_size=1,
                                        ffmpeg_log_level="error", output_params=["-preset", "veryfast"])
        else:
            writer = imageio.get_writer(out, format="GIF", mode="I", duration=1000.0 / fps, loop=0)
        return _ImageioWriter(writer)
    if suffix == ".png":
        _check_writable(out)
        return _PngFile(out)
    if suffix:
        raise RenderInputError(f"--out {out}: expected a .mp4 or .gif file, a .png still, or a directory for PNG frames")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".tsrsim_write_test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise RenderInputError(f"--out {out}: cannot write PNG frames there ({exc.strerror})") from None
    return _PngDir(out)


# --------------------------------------------------------------------------- the commands
def frame_times(t0: float, t1: float, fps: float, speed: float) -> np.ndarray:
    """Simulation times of the frames: one every ``speed / fps`` s from ``t0`` through ``t1``."""
    n = int(math.floor((t1 - t0) * fps / speed + 1e-9)) + 1
    return t0 + np.arange(n) * (speed / fps)


def _progress(total: int, label: str):
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", file=sys.stderr, leave=False, desc=label)


def _check_positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise RenderInputError(f"{name}: expected a number > 0, got {value!r}")
    return float(value)


def render_log(path, out, *, camera: str | None = None, fps: float = 30.0, speed: float = 1.0,
               size: tuple[int, int] | str = DEFAULT_SIZE, t_from: float | None = None, t_to: float | None = None,
               overlays: Sequence[str] | None = None, azimuth: float = 90.0, elevation: float = -45.0,
               distance: float | None = None, lookat=None, quality: str = "fast", progress: bool = True) -> dict:
    """Render the run logged at ``path`` into ``out`` (see :func:`open_writer`; a ``.png`` is
    the one still at ``t_from``).

    Returns ``frames``, ``out``, ``camera``, ``t_from``/``t_to`` (s), ``wall_s``,
    ``frames_per_s`` (rendering and encoding), ``overlays``, ``truncated_log``.

    Raises:
      LogError: not a tsrsim log, no embedded model or scenario, no state channel.
      RenderInputError: a time range outside the log, an unknown camera or overlay, an
        output that cannot be written, no GL backend, the encoder not installed.
    """
    from tsrsim.analysis.replay import load_embedded
    from tsrsim.systems import make_system

    fps, speed = _check_positive("--fps", fps), _check_positive("--speed", speed)
    _check_target(Path(out), (path,))  # (before the log is read: the log is never an output)
    if isinstance(size, str):
        size = _parse_size(size)
    scenario, model, _xml, log, _source = load_embedded(path)
    system = make_system(scenario, model=model)
    spec = render_spec(system)
    names = list(spec.overlays) if overlays is None else list(overlays)
    needs = [n for name in names if name in spec.overlays for n in spec.overlays[name].needs]
    states = LoggedStates(log, model, system.state_topic, needs)
    lo, hi = states.span
    still = Path(out).suffix.lower() == ".png"
    t0 = lo if t_from is None else float(t_from)
    t1 = (t0 if still else hi) if t_to is None else float(t_to)
    if not (lo - 1e-9 <= t0 <= hi + 1e-9):
        raise RenderInputError(f"--from {t0:g}: outside the log ({path} holds t = {lo:g} .. {hi:g} s)")
    if not (lo - 1e-9 <= t1 <= hi + 1e-9):
        raise RenderInputError(f"--to {t1:g}: outside the log ({path} holds t = {lo:g} .. {hi:g} s)")
    if t1 < t0:
        raise RenderInputError(f"--from {t0:g} is after --to {t1:g}")
    renderer = FrameRenderer(system, spec, width=size[0], height=size[1], camera=camera, azimuth=azimuth,
                             elevation=elevation, distance=distance, lookat=lookat, overlays=names,
                             quality=quality, has_log=True)
    times = frame_times(t0, t1, fps, speed)
    if still and len(times) != 1:
        raise RenderInputError(f"--out {out}: a .png is one still; give --from T alone (or --to equal to it), "
                               f"or a directory for {len(times)} frames")
    writer = open_writer(out, fps, size, inputs=(path,))
    bar = _progress(len(times), "render") if progress else None
    start = time.perf_counter()
    m, d = model, system.data
    try:
        for t in times:
            states.set_state(d, float(t))
            kinematics(m, d)
            writer.append(renderer.render(Frame(float(t), system, states.samples(float(t)))))
            if bar is not None:
                bar.update(1)
    finally:
        writer.close()
        renderer.close()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - start
    return {"frames": len(times), "out": str(out), "camera": renderer.camera_name, "t_from": t0, "t_to": t1,
            "wall_s": wall, "frames_per_s": len(times) / wall if wall > 0 else float("inf"),
            "overlays": [n for n, _ in renderer.overlays], "missing_channels": states.missing,
            "truncated_log": bool(states.truncated)}


class LiveVideo:
    """``tsrsim run --video``: frames of a :class:`tsrsim.core.loop.Simulation` as it runs.

    It wraps the controller's ``step`` (the pattern of ``recorded_measurements``): at the first
    control step at or after each frame time (one every ``1 / fps`` s of simulated time) the
    state is copied into a second system on the same model and rendered there, so the run's own
    ``MjData`` is never touched. Overlays that read logged channels are left out (no log to
    read from yet): ``tsrsim render`` of the run's log draws them.
    """

    def __init__(self, sim, out, *, fps: float = 30.0, size=DEFAULT_SIZE, camera: str | None = None,
                 overlays: Sequence[str] | None = None, quality: str = "fast", inputs=()):
        from tsrsim.systems import make_system

        self.fps = _check_positive("--fps", fps)
        if isinstance(size, str):
            size = _parse_size(size)
        self.sim = sim
        # the renderer's own model: its visual options and geom sizes change, the run's do not
        self.system = make_system(sim.scenario, model=copy.deepcopy(sim.model))
        spec = render_spec(self.system)
        self.renderer = FrameRenderer(self.system, spec, width=size[0], height=size[1], camera=camera,
                                      overlays=overlays, quality=quality, has_log=False)
        self.writer = open_writer(out, self.fps, size, inputs=inputs)
        self.out, self.frames, self._next = Path(out), 0, 0.0
        self._original = sim.controller.step
        sim.controller.step = self._step

    @property
    def skipped_overlays(self) -> list[str]:
        return self.renderer.skipped

    def _step(self, t, measurement):
        if t >= self._next - 1e-9:
            src, d = self.sim.data, self.system.data
            d.qpos[:], d.qvel[:], d.time = src.qpos, src.qvel, src.time
            kinematics(self.system.model, d)
            self.writer.append(self.renderer.render(Frame(float(t), self.system, None)))
            self.frames += 1
            self._next = self.frames / self.fps
        return self._original(t, measurement)

    def close(self) -> None:
        self.sim.controller.step = self._original
        self.writer.close()
        self.renderer.close()


# --------------------------------------------------------------------------- command line
def _floats(text: str, n: int, name: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise RenderInputError(f"{name}: expected {n} comma-separated numbers, got {text!r}")
    return values


def cmd_render(args) -> int:
    overlays = None if args.overlay is None else [o.strip() for o in args.overlay.split(",") if o.strip()]
    rep = render_log(args.log, args.out, camera=args.camera, fps=args.fps, speed=args.speed, size=args.size,
                     t_from=args.t_from, t_to=args.t_to, overlays=overlays, azimuth=args.azimuth,
                     elevation=args.elevation, distance=args.distance,
                     lookat=None if args.lookat is None else _floats(args.lookat, 3, "--lookat"),
                     quality=args.quality)
    note = " (truncated log: up to its last complete chunk)" if rep["truncated_log"] else ""
    missing = f"; not in the log: {', '.join(rep['missing_channels'])}" if rep["missing_channels"] else ""
    print(f"{rep['out']}: {rep['frames']} frames, t = {rep['t_from']:g} .. {rep['t_to']:g} s, camera "
          f"{rep['camera']}, overlays {', '.join(rep['overlays']) or 'none'}{missing}; "
          f"{rep['frames_per_s']:.1f} frames/s{note}")
    return 0


def add_cli(sub) -> None:
    """The ``tsrsim render`` command."""
    from tsrsim.cli import COMMANDS

    p = sub.add_parser("render", help=COMMANDS["render"],
                       description="Render a logged run from its embedded model and logged states "
                                   "(interpolated between control steps) into an H.264 MP4, a GIF, or "
                                   "PNG frames in a directory. Cameras and overlays are the system's.")
    p.add_argument("log", help="MCAP log of a tsrsim run")
    p.add_argument("--out", required=True, help="F.mp4, F.gif, F.png (one still, at --from), or a directory "
                                                "for PNG frames")
    p.add_argument("--camera", help="a camera of the model (default: the system's first) or 'free'")
    p.add_argument("--fps", type=float, default=30.0, help="frames per second of video (default 30)")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per second of video (default 1)")
    p.add_argument("--size", default="640x480", help="WIDTHxHEIGHT in pixels (default 640x480)")
    p.add_argument("--from", dest="t_from", type=float, help="start time, s (default: the log's first state)")
    p.add_argument("--to", dest="t_to", type=float, help="end time, s (default: the log's last state)")
    p.add_argument("--overlay", help="comma-separated overlays (default: all of the system's; '' for none), "
                                     "e.g. time,forces,tension,phase")
    p.add_argument("--azimuth", type=float, default=90.0, help="--camera free: azimuth, deg (default 90)")
    p.add_argument("--elevation", type=float, default=-45.0, help="--camera free: elevation, deg (default -45)")
    p.add_argument("--distance", type=float, help="--camera free: distance, m (default 1.5 x the model's extent)")
    p.add_argument("--lookat", help="--camera free: X,Y,Z point looked at, m (default: the system's body)")
    p.add_argument("--quality", choices=("fast", "high"), default="fast",
                   help="fast: no shadows, reflections or multisampling (default); high: MuJoCo's defaults")
    p.set_defaults(fn=cmd_render)
