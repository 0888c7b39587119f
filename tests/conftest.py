"""Shared test set-up: headless MuJoCo, repository paths."""
import os

os.environ.setdefault("MUJOCO_GL", "egl")
