"""Helpers of the hostile-input suite (issue 12)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
EXIT_CODES = (0, 1, 2, 130)  # README: success, simulation failure, bad input, interrupted


def assert_one_line(err: str) -> None:
    """The promise of every refusal: no traceback, one ``tsrsim:`` line (warnings aside)."""
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip() and "warning:" not in line]
    assert len(lines) == 1 and lines[0].startswith("tsrsim: "), err


def tsrsim_process(*argv, cwd=None, env=None, **popen) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tsrsim", *map(str, argv)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV if env is None else env, cwd=cwd, **popen)
