"""Shared code never names a system (issue 11, requirement 3): the code of the shared modules
(everything outside ``tsrsim/systems/<name>/`` and ``controllers/<name>/``; docstrings and
comments excluded: they may give examples) holds no word of a registered system's name, nor
of the scenarios its plug-in declares (``SystemPlugin.gym``). What must stay is in ALLOWED."""
from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: (path, word) -> why it stays; a path alone (word None): the whole file, for now
ALLOWED = {
    ("tsrsim/systems/__init__.py", "dual_arm"): "BUILTIN, the list of bundled plug-ins (found without installing)",
    ("tsrsim/systems/__init__.py", "tsr"): "BUILTIN, the list of bundled plug-ins (found without installing)",
    ("tsrsim/cli.py", "capture"): "the program's one-line description (tsrsim --help)",
    ("tsrsim/cli.py", "detumble"): "the program's one-line description (tsrsim --help)",
    ("tsrsim/analysis/summary.py", None): "being rewritten into metrics computed during the run (another "
                                          "package); its per-system metrics go to the systems' folders",
}


def shared_files() -> list[Path]:
    system_dirs = {p.parent for p in (ROOT / "tsrsim" / "systems").glob("*/__init__.py")}
    law_dirs = {p.parent for p in (ROOT / "controllers").glob("*/__init__.py")}
    out = []
    for top in ("tsrsim", "controllers"):
        for p in sorted((ROOT / top).rglob("*.py")):
            if not any(d in p.parents for d in system_dirs | law_dirs):
                out.append(p)
    return out


_CAMEL = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


def words(text: str) -> list[str]:
    """The lower-case words of an identifier or a string: split at non-letters and at camel case."""
    return [w.lower() for part in re.split(r"[^A-Za-z0-9]+", text) for w in _CAMEL.findall(part)]


def code_tokens(source: str):
    """(line, text) of every NAME and STRING token that is neither a comment nor a docstring."""
    docstrings = {(n.lineno, n.col_offset) for n in ast.walk(ast.parse(source))
                  if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant) and isinstance(n.value.value, str)}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.NAME or (tok.type == tokenize.STRING and tok.start not in docstrings):
            yield tok.start[0], tok.string
        elif tok.type == getattr(tokenize, "FSTRING_MIDDLE", -1):
            yield tok.start[0], tok.string


def forbidden_words() -> dict[tuple[str, ...], str]:
    """Word sequences -> the system they name: each system's name and its plug-in's scenarios."""
    from tsrsim.systems import available, get

    out = {}
    for name in available():
        out[tuple(words(name))] = name
        for _, scenario, _ in get(name).gym:
            for w in words(scenario):
                out[(w,)] = name
    return out


def violations(path: Path, source: str, forbidden) -> list[str]:
    rel = path.relative_to(ROOT).as_posix()
    if (rel, None) in ALLOWED:
        return []
    found = []
    for line, text in code_tokens(source):
        ws = words(text)
        for seq, system in forbidden.items():
            n = len(seq)
            if any(tuple(ws[i:i + n]) == seq for i in range(len(ws) - n + 1)) and (rel, "_".join(seq)) not in ALLOWED:
                found.append(f"{rel}:{line}: {text.strip()[:60]!r} names {system!r} ({'_'.join(seq)})")
    return found


def test_shared_modules_name_no_system():
    forbidden = forbidden_words()
    assert ("tsr",) in forbidden and ("dual", "arm") in forbidden  # the bundled systems are registered
    found = [v for p in shared_files() for v in violations(p, p.read_text(), forbidden)]
    assert not found, "shared code names a system (move it to the system's folder or its plug-in):\n" + "\n".join(found)


def test_the_check_can_fail():
    """It finds a system's name in code, in a string and in camel case, not in a docstring or a
    comment, nor inside a longer word (``tsrsim``)."""
    forbidden = forbidden_words()
    src = ('"""tsr and dual_arm in a docstring."""\n'
           "import tsrsim  # tsr in a comment\n"
           "x = TSRMeasurement\n"
           "y = 'tsrsim.systems.dual_arm'\n"
           "def f():\n"
           "    '''detumble'''\n"
           "    return 'detumble'\n")
    found = violations(ROOT / "tsrsim" / "example.py", src, forbidden)
    assert [v.split(":")[1] for v in found] == ["3", "4", "7"], found


@pytest.mark.parametrize("entry", sorted(ALLOWED, key=str))
def test_every_allowed_entry_is_still_needed(entry):
    path, word = entry
    p = ROOT / path
    assert p.exists(), f"ALLOWED names a file that is gone: {path}"
    if word is None:
        return
    why = ALLOWED.pop(entry)
    try:
        found = violations(p, p.read_text(), forbidden_words())
    finally:
        ALLOWED[entry] = why
    assert any(v.endswith(f"({word})") for v in found), f"ALLOWED entry not needed: {entry}"
