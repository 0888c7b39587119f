"""Size of the package against issue 11's target, and where the lines are.

    python3 benchmarks/bench_size.py

The count is the issue's own: every line of every ``*.py`` file under ``tsrsim/`` and
``controllers/`` (``find tsrsim controllers -name "*.py" | xargs cat | wc -l``). Beside it, per
part of the tree, how many of those lines are code, docstrings, comments and blank lines
(Python's tokenizer: a docstring is a string statement that opens a module, class or function).
"""
from __future__ import annotations

import ast
import io
import sys
import tokenize
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_LINES = 8000


def _docstring_lines(source: str) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                lines.update(range(body[0].lineno, body[0].end_lineno + 1))
    return lines


def classify(source: str) -> dict[str, int]:
    """Lines of ``source`` by kind: code, docstring, comment, blank (each line counted once)."""
    doc = _docstring_lines(source)
    code: set[int] = set()
    comment: set[int] = set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comment.add(tok.start[0])
        elif tok.type not in (tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
                              tokenize.ENDMARKER):
            for n in range(tok.start[0], tok.end[0] + 1):
                if n not in doc:
                    code.add(n)
    out = {"code": 0, "docstring": 0, "comment": 0, "blank": 0}
    for n, text in enumerate(source.splitlines(), 1):
        if n in doc:
            out["docstring"] += 1
        elif n in code:
            out["code"] += 1
        elif n in comment:
            out["comment"] += 1
        else:
            out["blank"] += 1
    return out


def part(path: Path) -> str:
    rel = path.relative_to(ROOT).parts
    if rel[0] == "controllers":
        return "controllers/" + (rel[1] if len(rel) > 2 else "(shared)")
    if len(rel) > 2 and rel[1] == "systems":
        return "tsrsim/systems/" + (rel[2] if len(rel) > 3 else "(registry)")
    return "tsrsim/" + (rel[1] if len(rel) > 2 else Path(rel[1]).stem)


def main() -> int:
    files = sorted(p for d in ("tsrsim", "controllers") for p in (ROOT / d).rglob("*.py"))
    totals: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    n_lines = 0
    for p in files:
        text = p.read_text()
        n_lines += text.count("\n") + (0 if text.endswith("\n") or not text else 1)
        for kind, n in classify(text).items():
            totals[part(p)][kind] += n
    kinds = ("code", "docstring", "comment", "blank")
    print(f"{'part':<34} {'lines':>7} " + " ".join(f"{k:>9}" for k in kinds))
    for name, row in sorted(totals.items(), key=lambda kv: -sum(kv[1].values())):
        print(f"{name:<34} {sum(row.values()):>7} " + " ".join(f"{row[k]:>9}" for k in kinds))
    all_ = {k: sum(r[k] for r in totals.values()) for k in kinds}
    print(f"{'all (' + str(len(files)) + ' files)':<34} {sum(all_.values()):>7} "
          + " ".join(f"{all_[k]:>9}" for k in kinds))
    print(f"target (issue 11): <= {TARGET_LINES} lines (find tsrsim controllers -name '*.py' | xargs cat | "
          f"wc -l): measured {n_lines}  {'met' if n_lines <= TARGET_LINES else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
