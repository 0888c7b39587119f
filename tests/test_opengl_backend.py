"""The CLI's OpenGL backend choice (docs/decisions/0281-opengl-backend.md): MUJOCO_GL unset,
a command that never renders imports MuJoCo without OpenGL; ``run --video`` and ``render``
get headless EGL; a MUJOCO_GL of the user's is kept."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_PROBE = ("import os, sys; from tsrsim.cli import main; sys.argv = ['tsrsim'] + sys.argv[1:]; code = main(); "
          "import mujoco; print(os.environ['MUJOCO_GL'], hasattr(mujoco, 'GLContext')); sys.exit(code)")


def _run(args, tmp_path, gl=None):
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    env["PYTHONPATH"] = str(REPO)
    if gl is not None:
        env["MUJOCO_GL"] = gl
    out = subprocess.run([sys.executable, "-c", _PROBE, *args], env=env, cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip().splitlines()[-1]


@pytest.mark.parametrize("args", [["validate", "detumble"], ["run", "detumble", "--duration", "0.05", "--out",
                                                                   "runs/d.mcap"]])
def test_a_command_that_never_renders_has_no_opengl(tmp_path, args):
    assert _run(args, tmp_path) == "disable False"


def test_run_video_and_a_users_choice_get_opengl(tmp_path):
    assert _run(["run", "detumble", "--duration", "0.1", "--out", "runs/d.mcap", "--video", "runs/d.gif",
                 "--size", "64x48"], tmp_path) == "egl True"
    assert (tmp_path / "runs" / "d.gif").stat().st_size > 0
    assert _run(["validate", "detumble"], tmp_path, gl="egl") == "egl True"
