"""Where tsrsim finds its models and scenarios, independent of the working directory.

In a source checkout (``pip install -e .``) they are the repository's ``models/`` and
``scenarios/``; in an installed wheel they are packaged as ``tsrsim/_data/models`` and
``tsrsim/_data/scenarios``.
"""
from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def _data_dir(name: str) -> Path:
    for candidate in (_PKG / "_data" / name, _PKG.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"tsrsim data directory '{name}' not found beside {_PKG}")


def models_dir() -> Path:
    """Directory holding the MJCF models (one sub-directory per model)."""
    return _data_dir("models")


def scenarios_dir() -> Path:
    """Directory holding the bundled scenario YAML files."""
    return _data_dir("scenarios")


def bundled_scenarios() -> dict[str, Path]:
    """Bundled scenario names (file stem) -> path."""
    return {p.stem: p for p in sorted(scenarios_dir().glob("*.yaml"))}


def resolve_scenario(name_or_path: str | Path) -> Path:
    """A path as given if it exists, else a bundled scenario by name (with or without .yaml)."""
    p = Path(name_or_path)
    if p.exists():
        return p
    stem = p.name[:-5] if p.name.endswith(".yaml") else p.name
    bundled = bundled_scenarios()
    if str(name_or_path) in (stem, stem + ".yaml") and stem in bundled:
        return bundled[stem]
    return p  # the loader reports it as missing, naming it
