"""Reading scenario files: YAML, ``extends`` chains, overrides, validation.

A file may start from another with ``extends: other.yaml`` (path relative to the file); the
mappings are merged key by key, the extending file winning. :func:`load_scenario` applies its
inputs in :data:`OPTION_ORDER`; :func:`scenario_from_data` validates plain data against the
common schema (:class:`tsrsim.scenario.schema.Scenario`) and the block of the scenario's system
(its dataclass from the system registry, :mod:`tsrsim.systems`).
"""
from __future__ import annotations

import copy
import os
import re
import stat
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from tsrsim.errors import ScenarioError
from tsrsim.paths import resolve_scenario
from tsrsim.scenario.schema import ControllerConfig, Scenario
from tsrsim.scenario.typed import excerpt, from_data

#: Inputs are bounded (docs/decisions/0302-bounded-inputs.md): a scenario file is a regular
#: file of at most MAX_SCENARIO_BYTES; a YAML document (a file, a ``--set`` value, a log's
#: embedded scenario) has at most MAX_YAML_NODES nodes with its aliases expanded ("billion
#: laughs" is refused before anything is built) and at most MAX_YAML_DEPTH levels of nesting.
MAX_SCENARIO_BYTES = 1_000_000
MAX_YAML_NODES = 100_000
MAX_YAML_DEPTH = 64


class YAMLBoundError(yaml.YAMLError):
    """A document beyond :data:`MAX_YAML_NODES` (aliases expanded) or :data:`MAX_YAML_DEPTH`."""


class _ScenarioLoader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 exponent floats (``1e6``, ``2.5E-3``: numbers, not
    the strings YAML 1.1 makes of them). Duplicate keys are found by :func:`_duplicate_key`;
    nesting beyond MAX_YAML_DEPTH is refused while the document is composed."""

    _depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise YAMLBoundError(f"nesting deeper than {MAX_YAML_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


# A copy of the resolver table (add_implicit_resolver would otherwise change SafeLoader's).
_ScenarioLoader.yaml_implicit_resolvers = {k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_ScenarioLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def _check_bounds(root) -> None:
    """Refuse a node graph whose expanded tree is too large or too deep, or that is recursive
    (an alias inside its own anchor). Counted on the nodes (shared by aliases): nothing is
    expanded."""
    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(node, depth: int) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if depth > MAX_YAML_DEPTH:
            raise YAMLBoundError(f"nesting deeper than {MAX_YAML_DEPTH} levels")
        if key in active:
            raise YAMLBoundError("a recursive alias (an alias inside its own anchor)")
        n = 1
        if isinstance(node, (yaml.SequenceNode, yaml.MappingNode)):
            active.add(key)
            children = node.value if isinstance(node, yaml.SequenceNode) else [c for kv in node.value for c in kv]
            for child in children:
                n += size(child, depth + 1)
                if n > MAX_YAML_NODES:
                    raise YAMLBoundError(f"more than {MAX_YAML_NODES} values once its aliases are "
                                         f"expanded (an alias bomb?)")
            active.discard(key)
        sizes[key] = n
        return n

    size(root, 0)


class DuplicateKeyError(yaml.YAMLError):
    def __init__(self, key: str, line: int, first_line: int):
        self.key, self.line, self.first_line = key, line, first_line
        super().__init__(f"duplicate key '{key}' at line {line} (first at line {first_line})")


def _duplicate_key(node, path: str = "") -> None:
    """Raise DuplicateKeyError for the first mapping key given twice under ``node``."""
    if isinstance(node, yaml.MappingNode):
        seen: dict = {}
        for knode, vnode in node.value:
            if knode.tag == "tag:yaml.org,2002:merge":
                continue
            ident = (knode.tag, knode.value) if isinstance(knode, yaml.ScalarNode) else id(knode)
            name = knode.value if isinstance(knode, yaml.ScalarNode) else "?"
            key = f"{path}.{name}" if path else str(name)
            if ident in seen:
                raise DuplicateKeyError(key, knode.start_mark.line + 1, seen[ident])
            seen[ident] = knode.start_mark.line + 1
            _duplicate_key(vnode, key)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _duplicate_key(item, f"{path}[{i}]")


_FLOW_TOKENS = re.compile(r"""'(?:[^']|'')*'|"(?:[^"\\]|\\.)*"|#[^\n]*|[\[\]{}]""")


def _flow_depth(text: str) -> int:
    """The deepest nesting of flow collections (``[``, ``{``) in ``text``, outside quoted
    strings and comments (an estimate; PyYAML's scanner is quadratic in it, so it is checked
    before the text reaches the scanner)."""
    depth = deepest = 0
    for m in _FLOW_TOKENS.finditer(text):
        c = m.group()
        if c in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif c in "]}":
            depth = max(0, depth - 1)
    return deepest


def load_yaml(text: str):
    """YAML text -> data, as scenario files are read: YAML 1.2 exponent floats, and a
    :class:`DuplicateKeyError` (a ``yaml.YAMLError``) for a key given twice in one mapping."""
    if ("[" in text or "{" in text) and _flow_depth(text) > MAX_YAML_DEPTH:
        raise YAMLBoundError(f"nesting deeper than {MAX_YAML_DEPTH} levels")
    loader = _ScenarioLoader(text)
    try:
        try:
            node = loader.get_single_node()
        except RecursionError:
            raise YAMLBoundError(f"nesting deeper than {MAX_YAML_DEPTH} levels") from None
        if node is None:
            return None
        _check_bounds(node)
        _duplicate_key(node)
        return loader.construct_document(node)
    finally:
        loader.dispose()


def _read_text(path: Path) -> str:
    """The text of scenario file ``path``: a regular file of at most MAX_SCENARIO_BYTES (a FIFO
    or a device is refused without blocking on it)."""
    src = str(path)
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ScenarioError(src, "", "is a directory; give a scenario file")
        if not stat.S_ISREG(st.st_mode):
            raise ScenarioError(src, "", "not a regular file (a FIFO, device or socket); give a scenario file")
        if st.st_size > MAX_SCENARIO_BYTES:
            raise ScenarioError(src, "", f"file of {st.st_size} bytes; a scenario file is at most "
                                         f"{MAX_SCENARIO_BYTES} bytes")
        with os.fdopen(os.dup(fd), "rb") as f:
            data = f.read(MAX_SCENARIO_BYTES + 1)
        if len(data) > MAX_SCENARIO_BYTES:
            raise ScenarioError(src, "", f"a scenario file is at most {MAX_SCENARIO_BYTES} bytes")
        return data.decode("utf-8")
    finally:
        os.close(fd)


def _deep_merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _read_yaml(path: Path, chain: tuple[Path, ...] = (), files: list | None = None) -> dict:
    src = str(path)
    if not path.exists():
        raise ScenarioError(src, "", "file not found (give a path or a bundled scenario name, see 'tsrsim list')")
    if files is not None:
        files.append(path)
    try:
        data = load_yaml(_read_text(path))
    except DuplicateKeyError as exc:
        raise ScenarioError(src, exc.key, f"duplicate key at line {exc.line} (first given at line "
                                          f"{exc.first_line}); give each key once") from None
    except YAMLBoundError as exc:
        raise ScenarioError(src, "", f"refused: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError(src, "", f"malformed YAML{at}: {problem}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(src, "", f"cannot read file: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(src, "(top level)", f"expected a mapping of keys, got {type(data).__name__}")
    parent = data.pop("extends", None)
    if parent is not None:
        if not isinstance(parent, str):
            raise ScenarioError(src, "extends", f"expected a file name, got {excerpt(parent)}")
        ppath = (path.parent / parent).resolve()
        if ppath in chain or ppath == path.resolve():
            raise ScenarioError(src, "extends", f"circular 'extends' through {parent}")
        data = _deep_merge(_read_yaml(ppath, chain + (path.resolve(),), files), data)
    return data


def scenario_files(name_or_path: str | Path) -> list[Path]:
    """The files a scenario reads: the file and its ``extends`` chain (never an output)."""
    files: list[Path] = []
    _read_yaml(Path(resolve_scenario(name_or_path)), files=files)
    return files


_KEY_PART = re.compile(r"^([^\[\]]+)((?:\[[0-9]+\])*)$")
_KEY_INDEX = re.compile(r"\[([0-9]+)\]")
_KEY_EXPECTED = ("expected a dotted key path like orbit.enabled (one element of a list: "
                 "name[i], e.g. block.key[2])")


def split_key(key: str, source: str = "--set") -> list:
    """A dotted key path as its steps: mapping keys (str) and list indices (int), e.g.
    ``'tsr.target.inertia_kg_m2[2]'`` -> ``['tsr', 'target', 'inertia_kg_m2', 2]``."""
    steps: list = []
    for part in str(key).strip().split("."):
        m = _KEY_PART.match(part.strip()) if part.strip() == part else None
        if m is None:
            raise ScenarioError(source, str(key), _KEY_EXPECTED)
        steps.append(m.group(1))
        steps.extend(int(i) for i in _KEY_INDEX.findall(m.group(2)))
    return steps


def key_text(steps) -> str:
    """The dotted key path of ``steps`` (the inverse of :func:`split_key`)."""
    out = ""
    for s in steps:
        out += f"[{s}]" if isinstance(s, int) else (f".{s}" if out else s)
    return out


def get_key(data, steps, missing=None):
    """The value at ``steps`` (from :func:`split_key`) in plain data, or ``missing``."""
    node = data
    for s in steps:
        if isinstance(s, int):
            if not isinstance(node, (list, tuple)) or s >= len(node):
                return missing
            node = node[s]
        else:
            if not isinstance(node, dict) or s not in node:
                return missing
            node = node[s]
    return node


def parse_override(text: str) -> tuple[list, Any]:
    """'a.b.c=value' -> (['a','b','c'], YAML-parsed value); 'a.b[2]=value' -> (['a','b',2], value)."""
    if "=" not in text:
        raise ScenarioError("--set", text, "expected key.path=value")
    key, raw = text.split("=", 1)
    parts = split_key(key, "--set")
    try:
        value = load_yaml(raw) if raw.strip() else None
    except DuplicateKeyError as exc:
        raise ScenarioError("--set", key, f"value {excerpt(raw)} gives key '{exc.key}' twice") from None
    except YAMLBoundError as exc:
        raise ScenarioError("--set", key, f"value {excerpt(raw)} refused: {exc}") from None
    except yaml.YAMLError:
        raise ScenarioError("--set", key, f"value {excerpt(raw)} is not valid YAML") from None
    return parts, value


def apply_overrides(data: dict, overrides, defaults=None) -> dict:
    """``data`` with ``overrides`` applied in order: ``"key.path=value"`` strings (the value
    parsed as YAML), or a mapping of dotted key paths to Python values. A step ``name[i]``
    sets element ``i`` of a list (``tsr.target.inertia_kg_m2[2]``); ``defaults(data)``, if
    given, returns the validated data with every default, for a list the file does not give."""
    out = copy.deepcopy(data)
    if isinstance(overrides, Mapping):
        source = "overrides"
        items = [(split_key(key, source), copy.deepcopy(value)) for key, value in overrides.items()]
    else:
        source = "--set"
        items = [parse_override(text) for text in overrides]
    for parts, value in items:
        node = out
        for i, p in enumerate(parts[:-1]):
            nxt = parts[i + 1]
            if isinstance(p, int):
                child = node[p]
            else:
                child = node.get(p)
                if child is None and isinstance(nxt, int) and defaults is not None:
                    # one element of a list the file does not give: the list starts as its default
                    child = get_key(defaults(out), parts[:i + 1])
                    if isinstance(child, (list, tuple)):
                        node[p] = child = list(child)
                if child is None:
                    child = node[p] = {} if not isinstance(nxt, int) else None
            where = key_text(parts[:i + 1])
            if isinstance(nxt, int):
                if isinstance(child, tuple):
                    node[p] = child = list(child)
                if not isinstance(child, list):
                    raise ScenarioError(source, key_text(parts), f"'{where}' is not a list "
                                                                 f"(got {excerpt(child)}); [{nxt}] indexes a list")
                if nxt >= len(child):
                    raise ScenarioError(source, key_text(parts), f"index {nxt} out of range: '{where}' has "
                                                                 f"{len(child)} elements (0 to {len(child) - 1})")
            elif not isinstance(child, dict):
                raise ScenarioError(source, key_text(parts), f"'{where}' is not a mapping")
            node = child
        node[parts[-1]] = value
    return out


def _first_key(prefix: str, value) -> str:
    """The dotted path of the first leaf key under ``value`` (``prefix`` if none)."""
    while isinstance(value, dict) and value:
        k, value = next(iter(value.items()))
        prefix = f"{prefix}.{k}"
    return prefix


def scenario_from_data(data: dict, source: str = "") -> Scenario:
    """Validate ``data``: the common keys, and the block named after its ``system`` with that
    system's dataclass. A block of another registered system (``tsr.*`` in a dual-arm
    scenario) is an error naming its first key: it would change nothing."""
    from tsrsim import systems

    if not isinstance(data, dict):
        return from_data(Scenario, data, source)  # (its message: expected a mapping)
    names = systems.available()
    system = data.get("system")
    if system is None or not isinstance(system, str):
        return from_data(Scenario, {k: v for k, v in data.items() if k not in names}, source, also=tuple(names))
    if system not in names:
        raise ScenarioError(source, "system", f"unknown system {excerpt(system)}; expected one of: {', '.join(names)}")
    for other in names:
        if other != system and other in data:
            raise ScenarioError(source, _first_key(other, data[other]),
                                f"applies to system '{other}' only; this scenario's system is "
                                f"'{system}', where the key would change nothing")
    rest = {k: v for k, v in data.items() if k != system}
    block_data = data.get(system)
    if system in data and block_data is None:
        raise ScenarioError(source, system, "expected a mapping of keys, got nothing (null); "
                                            "leave the key out to keep its defaults")
    block = from_data(systems.get(system).config, block_data or {}, source, system)
    return from_data(Scenario, rest, source, given={"config": block}, also=(system,))


#: The order in which :func:`load_scenario` (and the command line) applies its inputs.
OPTION_ORDER = (
    "1. the scenario file (merged over its 'extends' chain);\n"
    "2. --controller NAME: sets controller.name; if NAME is not the file's controller, the file's "
    "controller.params (another law's parameters) are dropped;\n"
    "3. --duration S: sets duration_s;\n"
    "4. every --set KEY=VALUE, in the order given (a later one wins over an earlier one and over "
    "steps 1-3; --set never drops anything else); KEY[i] sets element i of a list "
    "(--set block.key[2]=50)."
)


def load_scenario(name_or_path: str | Path, overrides: Mapping[str, Any] | Sequence[str] | None = None, *,
                  controller: str | None = None, duration: float | None = None) -> Scenario:
    """Load, merge (``extends``), override and validate a scenario, in :data:`OPTION_ORDER`:
    the file, then ``controller`` (a different law drops the file's controller params), then
    ``duration`` (s), then ``overrides`` in order: a mapping of dotted keys to values
    (``{"duration_s": 5, "dual_arm.target.mass_kg": 150}``) or ``"key.path=value"`` strings
    (the command line's ``--set``, values parsed as YAML)."""
    path = resolve_scenario(name_or_path)
    data = _read_yaml(Path(path))
    src = str(path)
    given = []
    if controller is not None:
        given.append(f"--controller {controller}")
        ctrl = data.get("controller")
        if not isinstance(ctrl, dict):
            ctrl = {}  # (a malformed 'controller' is reported by the validation below)
        if ctrl.get("name", ControllerConfig.name) != controller:
            ctrl = {}  # another law: the file's params are not its params
        data = {**data, "controller": {**ctrl, "name": controller}}
    if duration is not None:
        given.append(f"--duration {duration:g}")
        data = {**data, "duration_s": duration}
    if overrides:
        def defaults(d, _src=src):
            try:
                return scenario_from_data(d, _src).to_data()
            except ScenarioError:
                return {}  # (the list is then "not a list": set the whole list)

        data = apply_overrides(data, overrides, defaults)
        shown = ((f"{k}={excerpt(v)}" for k, v in overrides.items()) if isinstance(overrides, Mapping)
                 else (o if len(o) <= 80 else o[:77] + "..." for o in overrides))
        given.append(f"--set {', '.join(shown)}")
    if given:
        src = f"{path} (with {'; '.join(given)})"
    return scenario_from_data(data, src)


def with_changes(sc: Scenario, **changes) -> Scenario:
    """A copy of ``sc`` with top-level fields replaced (validated again)."""
    return scenario_from_data(replace(sc, **changes).to_data(), sc.name)
