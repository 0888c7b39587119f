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


def resolve_bundled(name_or_path: str | Path, bundled) -> Path:
    """A path as given if it exists, else the bundled file of that name (with or without
    .yaml) from ``bundled()`` (name -> path), else the path as given (its reader reports it
    missing, naming it)."""
    p = Path(name_or_path)
    if p.exists():
        return p
    stem = p.name[:-5] if p.name.endswith(".yaml") else p.name
    files = bundled()
    if str(name_or_path) in (stem, stem + ".yaml") and stem in files:
        return files[stem]
    return p


def resolve_scenario(name_or_path: str | Path) -> Path:
    """A path as given if it exists, else a bundled scenario by name (with or without .yaml)."""
    return resolve_bundled(name_or_path, bundled_scenarios)


#: The folder a scenario file's output paths (``log.path``, the default ``<name>_<controller>``)
#: resolve under, relative to the working directory (docs/decisions/0301-output-files.md).
OUTPUT_DIR = Path("runs")

PARTIAL_SUFFIX = ".partial"
"""A log is written to ``<target>.partial`` and renamed to ``<target>`` when complete."""

LOCK_SUFFIX = ".lock"
"""``<target>.lock``: held (``flock``) by the run writing ``<target>``; it names that run."""


def scenario_output_path(relative: str, output_dir: Path | None = None) -> Path:
    """``relative`` (a path from a scenario file) under ``output_dir`` (default
    :data:`OUTPUT_DIR`); :class:`~tsrsim.errors.OutputError` if it leaves that folder (``..``,
    an absolute path elsewhere, a symbolic link pointing out)."""
    import os

    from tsrsim.errors import OutputError

    base = OUTPUT_DIR if output_dir is None else Path(output_dir)
    if "\x00" in relative:
        raise OutputError(f"log path {relative[:60]!r}: contains a NUL byte")
    candidate = base / relative
    root = Path(os.path.abspath(base)).resolve()
    resolved = Path(os.path.abspath(candidate)).resolve()
    if resolved != root and root not in resolved.parents:
        raise OutputError(f"log path {relative[:80]!r} from the scenario leaves the output folder "
                          f"{base}/ (paths from scenario files stay under it; give --out to write elsewhere)")
    return candidate


def check_output_target(path, inputs=()) -> None:
    """Refuse (:class:`~tsrsim.errors.OutputError`, one line) a log target that is a directory,
    a device or other non-regular file, a symbolic link (not followed for writing), whose parent
    is not a directory, or that is one of ``inputs`` (the scenario files the run reads)."""
    import os
    import stat

    from tsrsim.errors import OutputError

    p = os.fspath(path)
    if "\x00" in p:
        raise OutputError(f"output path {p[:60]!r}: contains a NUL byte")
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputError(f"{p}: cannot write here: {exc.strerror}") from None
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            raise OutputError(f"{p}: is a symbolic link; tsrsim does not write through one "
                              f"(give the path it points to, or another name)")
        if stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{p}: is a directory; give a file name (e.g. {os.path.join(p, 'run.mcap')})")
        if not stat.S_ISREG(st.st_mode):
            raise OutputError(f"{p}: is not a regular file (a device, FIFO or socket); give a file name")
        for q in inputs:
            try:
                if os.path.samefile(p, q):
                    raise OutputError(f"{p}: is an input of this run ({q}); it is never overwritten, "
                                      f"give another --out")
            except OSError:
                pass
    parent = os.path.dirname(os.path.abspath(p))
    while parent and not os.path.lexists(parent):
        parent = os.path.dirname(parent)
    if parent and not os.path.isdir(parent):
        raise OutputError(f"{p}: {parent} is not a directory")
    name = os.path.basename(p)
    if len(os.fsencode(name)) + len(PARTIAL_SUFFIX) > 255:
        raise OutputError(f"{p[:60]}...: file name too long ({len(os.fsencode(name))} bytes; at most "
                          f"{255 - len(PARTIAL_SUFFIX)})")
