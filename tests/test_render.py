"""``tsrsim render`` and ``tsrsim run --video`` (tsrsim.render).

Rendering tests need an OpenGL backend for MuJoCo's offscreen renderer (EGL here); where none
exists they are skipped with the reason. The camera and line-of-action tests need none.
"""
import math
import os
import shutil

import mujoco
import numpy as np
import pytest

from tsrsim import render as R
from tsrsim.cli import main
from tsrsim.core.loop import Simulation
from tsrsim.scenario import load_scenario
from tsrsim.systems import make_system


def _gl_reason():
    try:
        r = mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>"),
                            16, 16)
        r.render()
        r.close()
    except Exception as exc:  # noqa: BLE001 (no backend: several exception kinds)
        return f"no OpenGL backend for MuJoCo's offscreen renderer (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): {exc}"
    return None


GL_REASON = _gl_reason()
needs_gl = pytest.mark.skipif(GL_REASON is not None, reason=GL_REASON or "")

AT_REST = {"dual_arm.initial.base_rate_rad_s": 0.0,
           "dual_arm.initial.arm_a_rate_rad_s": [0.0, 0.0, 0.0], "dual_arm.initial.arm_b_rate_rad_s": [0.0, 0.0, 0.0]}


def _log(path, name, overrides, controller=None):
    sc = load_scenario(name, overrides, controller=controller)
    assert Simulation(sc).run(path).status == "completed"
    return sc


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("render")
    out = {"moving": d / "detumble.mcap", "rest": d / "rest.mcap"}
    out["moving_sc"] = _log(out["moving"], "detumble", {"duration_s": 1.0})
    out["rest_sc"] = _log(out["rest"], "detumble", {"duration_s": 1.0, **AT_REST}, controller="none")
    return out


def _frames(directory):
    return sorted(directory.glob("frame_*.png"))


def _png(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


# --------------------------------------------------------------------- no GL needed
def test_frame_times_closed_form():
    t = R.frame_times(0.0, 2.0, 30.0, 1.0)
    assert len(t) == 61 and t[-1] == pytest.approx(2.0)
    assert len(R.frame_times(0.0, 2.0, 30.0, 2.0)) == 31
    assert len(R.frame_times(1.0, 1.0, 30.0, 1.0)) == 1
    assert np.allclose(np.diff(R.frame_times(3.0, 4.0, 10.0, 0.5)), 0.05)


def _project(model, data, cam, point, width=640, height=480):
    """Pixel (u, v) of a world point in camera ``cam`` (pinhole, fovy), and its depth."""
    R_c = data.cam_xmat[cam].reshape(3, 3)
    p = R_c.T @ (np.asarray(point) - data.cam_xpos[cam])
    depth = -p[2]
    f = (height / 2) / math.tan(math.radians(model.cam_fovy[cam]) / 2)
    return width / 2 + f * p[0] / depth, height / 2 - f * p[1] / depth, depth


@pytest.mark.parametrize("t_frac", [0.0, 1.0])
def test_capture_cameras_frame_the_gripper_and_handle(t_frac):
    """The close-up and the wide view keep the gripper centroid and the handle in the image,
    at the initial state and with the gripper moved to the handle (track mode follows it)."""
    sc = load_scenario("vbar_capture")
    system = make_system(sc)
    system.reset()
    m, d = system.model, system.data
    g = m.body("gripper").id
    handle = d.site_xpos[m.site("handle_center").id].copy()
    if t_frac:  # move the whole chain's end: shift the gripper's hinge frame by editing qpos is
        # not a translation; instead check the camera pose follows the body (track: fixed offset)
        off0 = {c: d.cam_xpos[m.camera(c).id] - d.xpos[g] for c in ("capture_closeup", "capture_wide")}
        d.qpos[m.jnt_qposadr[m.joint("gripper_hinge").id]] += 0.7
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_camlight(m, d)
        for c, off in off0.items():
            assert np.allclose(d.cam_xpos[m.camera(c).id] - d.xpos[g], off, atol=0.3)
    for c in ("capture_closeup", "capture_wide"):
        cam = m.camera(c).id
        for point in (d.xipos[g], handle):
            u, v, depth = _project(m, d, cam, point)
            assert depth > 0 and 0 < u < 640 and 0 < v < 480, (c, u, v)


def test_detumble_camera_frames_the_compound_system():
    system = make_system(load_scenario("detumble"))
    system.reset()
    m, d = system.model, system.data
    cam = m.camera("detumble").id
    assert m.cam_mode[cam] == mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
    for b in range(1, m.nbody):
        u, v, depth = _project(m, d, cam, d.xpos[b])
        assert depth > 0 and 20 < u < 620 and 20 < v < 460, (m.body(b).name, u, v)


def test_force_arrows_lie_on_the_logged_line_of_action():
    """The forces overlay puts each arrow on the line p with (p - c) x F = M_z (the logged
    wrench about the capture centre c), at the point nearest its contact place."""
    sc = load_scenario("vbar_capture")
    system = make_system(sc)
    system.reset()
    spec = R.render_spec(system)
    kinematics = R.kinematics
    kinematics(system.model, system.data)
    w = {"a0a1": [3.0, -4.0, 0.7], "front_plane": [0.0, 2.0, -0.1]}
    samples = {("/tsr/contact", f"F_N.{n}"): np.array(v) for n, v in w.items()}
    arrows = spec.overlays["forces"].draw(R.Frame(0.0, system, samples))
    assert len(arrows) == 2
    c = system.data.site_xpos[system.model.site("capture_center").id]
    for arrow, (name, (fx, fy, mz)) in zip(arrows, w.items()):
        r = np.asarray(arrow.start) - c
        assert r[0] * fy - r[1] * fx == pytest.approx(mz, abs=1e-9)
        assert np.allclose(arrow.vector, [0.05 * fx, 0.05 * fy, 0.0])
        assert arrow.label.startswith(name) and f"{math.hypot(fx, fy):.1f} N" in arrow.label


def test_missing_encoder_is_one_clear_line(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "imageio", None)
    monkeypatch.setitem(sys.modules, "imageio.v2", None)
    with pytest.raises(R.RenderInputError, match=r"tsrsim\[video\]"):
        R.open_writer(tmp_path / "x.mp4", 30, (640, 480))


# --------------------------------------------------------------------- rendering
@needs_gl
def test_frame_count_for_duration_fps_and_speed(logs, tmp_path):
    r = R.render_log(logs["moving"], tmp_path / "a", fps=10, t_from=0.0, t_to=1.0, progress=False)
    assert r["frames"] == 11 == len(_frames(tmp_path / "a"))
    r = R.render_log(logs["moving"], tmp_path / "b", fps=10, speed=2.0, t_from=0.2, t_to=1.0, progress=False)
    assert r["frames"] == 5 == len(_frames(tmp_path / "b"))
    assert r["camera"] == "detumble"


@needs_gl
def test_frames_change_when_the_system_moves_and_not_at_rest(logs, tmp_path):
    for kind in ("moving", "rest"):
        R.render_log(logs[kind], tmp_path / kind, fps=2, overlays=[], progress=False)
    moving = [_png(p) for p in _frames(tmp_path / "moving")]
    rest = [_png(p) for p in _frames(tmp_path / "rest")]
    assert len(moving) == len(rest) == 3
    assert np.abs(moving[0].astype(int) - moving[-1]).sum() > 1000
    assert all(np.array_equal(rest[0], f) for f in rest[1:])


@needs_gl
def test_frame_at_t0_matches_a_direct_render_of_the_initial_state(logs, tmp_path):
    R.render_log(logs["moving"], tmp_path / "f", fps=1, t_to=0.0, progress=False)
    system = make_system(logs["moving_sc"])
    system.reset()
    R.kinematics(system.model, system.data)
    fr = R.FrameRenderer(system, R.render_spec(system), has_log=False)
    direct = fr.render(R.Frame(0.0, system, None))  # time only: the logged momentum is not shown
    fr.close()
    logged = _png(_frames(tmp_path / "f")[0])
    body = (slice(120, None), slice(None))  # below the text overlay (time + momentum)
    assert np.array_equal(direct[body], logged[body])


@needs_gl
def test_overlays_appear(logs, tmp_path):
    R.render_log(logs["rest"], tmp_path / "none", fps=1, t_to=0.0, overlays=[], progress=False)
    R.render_log(logs["rest"], tmp_path / "time", fps=1, t_to=0.0, overlays=["time"], progress=False)
    R.render_log(logs["rest"], tmp_path / "all", fps=1, t_to=0.0, progress=False)
    none, time_, all_ = (_png(_frames(tmp_path / k)[0]) for k in ("none", "time", "all"))
    corner = (slice(0, 60), slice(0, 220))
    assert not np.array_equal(none[corner], time_[corner])
    assert (time_[corner] > 200).any()  # white text
    assert not np.array_equal(time_[corner], all_[corner])  # the momentum line below it
    assert np.array_equal(none[200:], time_[200:])


@needs_gl
@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_video_decodes(logs, tmp_path, suffix):
    iio = pytest.importorskip("imageio.v2", reason="the video extra (imageio) is not installed")
    if suffix == ".mp4":
        pytest.importorskip("imageio_ffmpeg", reason="the video extra (imageio-ffmpeg) is not installed")
    out = tmp_path / f"v{suffix}"
    r = R.render_log(logs["moving"], out, fps=20, t_to=0.5, progress=False)
    frames = [f for f in iio.get_reader(out)]  # (list() asks the FFMPEG reader its length: inf)
    assert len(frames) == r["frames"] == 11
    assert frames[0].shape[:2] == (480, 640)


@needs_gl
def test_free_camera_and_size(logs, tmp_path):
    r = R.render_log(logs["moving"], tmp_path / "free", camera="free", azimuth=30, elevation=-60, distance=6,
                     size="320x240", fps=1, t_to=0.0, progress=False)
    assert r["camera"] == "free"
    assert _png(_frames(tmp_path / "free")[0]).shape == (240, 320, 3)


@needs_gl
def test_truncated_log_renders_to_its_last_complete_chunk(tmp_path):
    full = tmp_path / "full.mcap"
    _log(full, "detumble", {"duration_s": 1.0, "log.chunk_size_bytes": 4096})
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    r = R.render_log(cut, tmp_path / "f", fps=10, progress=False)
    assert r["truncated_log"] and 1 <= r["frames"] < 11
    assert 0 < r["t_to"] < 1.0


@needs_gl
def test_run_video(tmp_path, capsys):
    iio = pytest.importorskip("imageio.v2", reason="the video extra (imageio) is not installed")
    pytest.importorskip("imageio_ffmpeg", reason="the video extra (imageio-ffmpeg) is not installed")
    out = tmp_path / "live.mp4"
    assert main(["run", "detumble", "--duration", "0.5", "--out", str(tmp_path / "r.mcap"), "--quiet",
                 "--video", str(out)]) == 0
    assert "video:" in capsys.readouterr().out
    assert len([f for f in iio.get_reader(out)]) == 15  # frames at 0, 1/30, ... <= 0.495 s (the last control step)
    from tsrsim.analysis.replay import replay

    rep = replay(tmp_path / "r.mcap")  # the run with a video is the run without one, bit for bit
    assert rep["verified"] and rep["max_abs_state_diff"] == 0.0, rep["problems"]


# --------------------------------------------------------------------- bad input
def _no_state_log(src, dst):
    from mcap.writer import Writer

    from tsrsim.io.log import read_log

    log = read_log(src)
    with open(dst, "wb") as f:
        w = Writer(f)
        w.start()
        for name in ("scenario.yaml", "model.xml"):
            w.add_attachment(create_time=0, log_time=0, name=name, media_type="text/plain",
                             data=log.attachments[name])
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/other", "json", sid)
        w.add_message(cid, log_time=0, data=b"{}", publish_time=0)
        w.finish()


@needs_gl
def test_bad_input_is_one_line_and_exit_2(logs, tmp_path, capsys):
    not_log = tmp_path / "x.mcap"
    not_log.write_text("hello")
    no_state = tmp_path / "nostate.mcap"
    _no_state_log(logs["moving"], no_state)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    cases = [
        ([str(not_log), "--out", str(tmp_path / "a.mp4")], "not an MCAP file"),
        ([str(no_state), "--out", str(tmp_path / "a.mp4")], "no '/dual_arm/state' channel"),
        ([str(logs["moving"]), "--out", str(tmp_path / "a.mp4"), "--from", "5"], "outside the log"),
        ([str(logs["moving"]), "--out", str(tmp_path / "a.mp4"), "--to", "-1"], "outside the log"),
        ([str(logs["moving"]), "--out", str(tmp_path / "a.avi")], "expected a .mp4 or .gif"),
        ([str(logs["moving"]), "--out", str(tmp_path / "a.png"), "--to", "0.5"], "one still"),
        ([str(logs["moving"]), "--out", str(tmp_path / "a.mp4"), "--camera", "nope"], "no camera 'nope'"),
        ([str(logs["moving"]), "--out", str(tmp_path / "a.mp4"), "--overlay", "tension"], "unknown tension"),
        ([str(logs["moving"]), "--out", str(tmp_path / "a.mp4"), "--size", "big"], "WIDTHxHEIGHT"),
        ([str(logs["moving"]), "--out", str(tmp_path / "a.mp4"), "--fps", "0"], "--fps"),
    ]
    if os.geteuid() != 0:  # root writes anywhere
        cases.append(([str(logs["moving"]), "--out", str(ro / "sub" / "a.mp4")], "cannot write"))
    try:
        for argv, expected in cases:
            assert main(["render", *argv]) == 2, argv
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and expected in err[0] and "Traceback" not in err[0], (argv, err)
    finally:
        ro.chmod(0o700)
        shutil.rmtree(ro)
