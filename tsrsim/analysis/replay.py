"""Re-simulate a run from what its log embeds and compare (``tsrsim replay --verify``).

A replay checks two things (docs/decisions/0103-replay-verify.md):

* the embedded scenario, compiled again by its system's builder, gives the embedded model
  (every numeric array of the MjModel and its options, exactly: the binary model of the same
  MuJoCo version is exact, and an XML-only log is compared XML-compiled against XML-compiled);
* the re-simulated states (every q and qd of every logged step) equal the logged ones within
  a tolerance, by default :data:`DEFAULT_TOLERANCE` = 0: on the same build a run is
  deterministic and its log holds the states exactly (JSON doubles round-trip).

An environment's episode (:mod:`tsrsim.envs`) has no law to recompute its commands when the
agent chose them (controller ``agent``), and a residual episode's command is the law's plus the
agent's. Its log carries the :data:`EPISODE_METADATA` record and, on :data:`COMMAND_TOPIC`, the
command of every control step as it entered the actuators (the action, plus the law's in
residual mode; before the scenario's actuator models and the system's limits): the replay feeds
those commands back, through the same actuator models (the episode's generator stream, its
number) and the system's ``apply``, so the states are verified bit-exactly as for a run
(docs/decisions/0415-agent-episode-replay.md).
"""
from __future__ import annotations

import os
import tempfile

import mujoco
import numpy as np
import yaml

from tsrsim.scenario.typed import to_data
from tsrsim.errors import LogError, ScenarioError
from tsrsim.io.log import read_log
from tsrsim import systems
from tsrsim.scenario import DuplicateKeyError, load_yaml, scenario_from_data

#: default of ``--tolerance``: largest accepted |replayed - logged| over every state, in the
#: state's units (rad, rad/s, m, m/s). Bit-exact on the same build; give a tolerance to compare
#: across machines or MuJoCo versions.
DEFAULT_TOLERANCE = 0.0

#: an environment episode's log: the channel of the commands it fed to the actuators, and
#: its metadata record (``mode`` agent | residual, ``episode`` number, ``actuators``)
COMMAND_TOPIC = "/episode/command"
EPISODE_METADATA = "episode"

_COMMAND_SCHEMA = {
    "type": "object",
    "title": "the command of an environment's control step as it entered the actuators (the agent's action, "
             "plus the bundled law's in residual mode), before the actuator models and limits; the "
             "system's actuator order (metadata 'episode'.actuators), N, N m",
    "properties": {"t": {"type": "number"}, "u": {"type": "array", "items": {"type": "number"}}},
}


class CommandLog:
    """Writes an environment episode's commands to its log (``log``: the episode's LogWriter)
    for :func:`replay`: the :data:`EPISODE_METADATA` record at once, then ``write(t_ns, command)``
    at each control step (one fixed-layout row of exact doubles)."""

    def __init__(self, log, actuator_names, *, mode: str, episode: int):
        names = list(actuator_names)
        log.add_metadata(EPISODE_METADATA, {"mode": mode, "episode": str(int(episode)),
                                            "actuators": ",".join(names), "command_topic": COMMAND_TOPIC})
        self._log = log
        self._ch = log.channel(COMMAND_TOPIC, "tsrsim.EpisodeCommand", _COMMAND_SCHEMA,
                               fields={"t": 0.0, "u": [0.0] * len(names)})
        self._row = np.zeros(1 + len(names))

    def write(self, t_ns: int, command) -> None:
        row = self._row
        row[0] = t_ns / 1e9
        row[1:] = command
        self._log.write_row(self._ch, t_ns, row)


class _LoggedCommands:
    """The replay's 'controller' of an episode: the logged command of each control step, through
    the scenario's actuator models started as the episode started them (``actuators``: the
    models, or None). ``gains``: the bundled law's (the system's forward-pass choice follows it)."""

    name = "logged commands"

    def __init__(self, t_s, commands, actuators, seed: int, stream: int, gains=None):
        self.t_s, self.commands = t_s, commands
        self.actuators, self.seed, self.stream = actuators, seed, stream
        self.gains = gains
        self.k = 0

    def reset(self):
        self.k = 0
        if self.actuators is not None:
            self.actuators.start(self.seed, self.stream)

    def step(self, t, m):
        k = self.k
        if k >= len(self.commands):
            raise LookupError(f"the log has commands up to t = {self.t_s[-1] if len(self.t_s) else 0:.9g} s only")
        if abs(self.t_s[k] - t) > 1e-9:
            raise LookupError(f"the log's command {k} is at t = {self.t_s[k]:.9g} s, not {t:.9g} s")
        self.k = k + 1
        u = self.commands[k]
        return self.actuators(u) if self.actuators is not None else u.copy()

    def state(self):
        return {}


def _episode_simulation(path, scenario, model, xml, log):
    """The Simulation of an environment's episode with its logged commands as the controller,
    or None for a run's log. The scenario's sensor and actuator models are left out of the
    Simulation (the sensors do not change a logged command; the actuator models act in the
    feeder, on the episode's stream)."""
    import dataclasses

    from tsrsim.core.loop import Simulation
    from tsrsim.core.sensors import ErrorModels

    meta = log.metadata.get(EPISODE_METADATA)
    if meta is None:
        return None
    if COMMAND_TOPIC not in log.topics:
        raise LogError(f"{path}: an environment episode ({EPISODE_METADATA!r} metadata) without its "
                       f"'{COMMAND_TOPIC}' commands")
    try:
        episode = int(meta.get("episode", "0"))
        t_cmd, (cmd,) = log.columns(COMMAND_TOPIC, ["u"])
        cmd = np.asarray(cmd, dtype=float)
        t_cmd = np.asarray(t_cmd, dtype=float)
    except (KeyError, TypeError, ValueError) as exc:
        raise LogError(f"{path}: '{COMMAND_TOPIC}' messages without numeric u ({exc})") from None
    if cmd.ndim != 2:
        cmd = cmd.reshape(len(t_cmd), -1)
    law = scenario.controller
    plain = dataclasses.replace(
        scenario, sensors={}, actuators=type(scenario.actuators)(),
        controller=law if law.name != "agent" else dataclasses.replace(law, name="none", params={}))
    sim = Simulation(plain, model=model, model_xml=xml)
    n = len(sim.system.actuator_names)
    if cmd.shape[1:] != (n,):
        raise LogError(f"{path}: '{COMMAND_TOPIC}' commands of {cmd.shape[1:]} values; the system has {n} actuators")
    acts = None
    if scenario.actuators != type(scenario.actuators)():
        acts = ErrorModels(scenario, sim.system.measure(0.0), n).actuators
    sim.controller = _LoggedCommands(t_cmd, cmd, acts, scenario.seed, episode,
                                     getattr(sim.controller, "gains", None))
    return sim

# Array-name prefix of an MjModel field -> the object type its rows belong to.
_ROW_OBJECTS = {
    "body_": "BODY", "jnt_": "JOINT", "geom_": "GEOM", "site_": "SITE", "cam_": "CAMERA",
    "light_": "LIGHT", "mesh_": "MESH", "mat_": "MATERIAL", "pair_": "PAIR", "eq_": "EQUALITY",
    "tendon_": "TENDON", "actuator_": "ACTUATOR", "sensor_": "SENSOR", "tex_": "TEXTURE",
    "key_": "KEY", "hfield_": "HFIELD", "numeric_": "NUMERIC", "tuple_": "TUPLE", "skin_": "SKIN",
    "flex_": "FLEX", "exclude_": "EXCLUDE",
}
# Reported first: the arrays a scenario sets directly (the others are derived from them).
_PRIMARY = ("opt.", "body_mass", "body_inertia", "body_pos", "body_ipos", "body_quat", "geom_size",
            "geom_pos", "jnt_range", "actuator_ctrlrange", "actuator_gear", "dof_damping")


def _order(name: str) -> tuple:
    for i, prefix in enumerate(_PRIMARY):
        if name.startswith(prefix):
            return (i, name)
    return (len(_PRIMARY), name)


def _strip_other_system(data, path: str):
    """Logs written before the other system's section was left out of ``scenario.yaml`` hold
    both sections; the inactive one (all defaults there) is dropped. One that differs from the
    defaults is kept, so the scenario check reports it."""
    names = systems.available()
    if not isinstance(data, dict) or data.get("system") not in names:
        return data
    others = [n for n in names if n != data["system"] and n in data]
    defaults = {n: to_data(systems.get(n).config()) for n in others}
    return {k: v for k, v in data.items() if not (k in defaults and v == defaults[k])}


def load_embedded(path):
    """(scenario, model, model_xml, log, model_source) rebuilt from a log's attachments;
    ``model_source`` is ``"mjb"`` or ``"xml"``."""
    log = read_log(path)
    if "scenario.yaml" not in log.attachments:
        raise LogError(f"{path}: no 'scenario.yaml' attachment; cannot rebuild the run")
    from tsrsim.scenario.loader import MAX_SCENARIO_BYTES

    if len(log.attachments["scenario.yaml"]) > MAX_SCENARIO_BYTES:  # (bounded as a scenario file is)
        raise LogError(f"{path}: embedded scenario of {len(log.attachments['scenario.yaml'])} bytes; "
                       f"a scenario is at most {MAX_SCENARIO_BYTES} bytes")
    try:
        data = load_yaml(log.attachments["scenario.yaml"].decode())
    except DuplicateKeyError as exc:
        raise ScenarioError(f"{path} (embedded scenario)", exc.key, f"duplicate key at line {exc.line}") from None
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: embedded scenario is not valid YAML: {str(exc).splitlines()[0][:120]}") from None
    scenario = scenario_from_data(_strip_other_system(data, str(path)), f"{path} (embedded scenario)")
    xml = log.attachments.get("model.xml")
    mjb = log.attachments.get("model.mjb")
    same_version = log.metadata.get("tsrsim", {}).get("version.mujoco") == mujoco.__version__
    if mjb is not None and same_version:
        # The binary model is exact; it loads only in the MuJoCo version that wrote it.
        fd, tmp = tempfile.mkstemp(suffix=".mjb")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(mjb)
            model = mujoco.MjModel.from_binary_path(tmp)
        except Exception as exc:  # noqa: BLE001 (MuJoCo raises plain exceptions)
            raise LogError(f"{path}: embedded model.mjb does not load: {exc}") from None
        finally:
            os.unlink(tmp)
        source = "mjb"
    elif xml is not None:
        try:
            model = mujoco.MjModel.from_xml_string(xml.decode())
        except Exception as exc:  # noqa: BLE001
            raise LogError(f"{path}: embedded model.xml does not compile: {exc}") from None
        source = "xml"
    else:
        raise LogError(f"{path}: no embedded model (model.mjb / model.xml)")
    return scenario, model, (xml.decode() if xml else None), log, source


def _model_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    out = {}
    for name in dir(model):
        if name.startswith("_"):
            continue
        try:
            value = getattr(model, name)
        except Exception:  # noqa: BLE001 (a few attributes raise on some models)
            continue
        if isinstance(value, np.ndarray):
            out[name] = value
    for name in dir(model.opt):
        if not name.startswith("_"):
            value = getattr(model.opt, name)
            if isinstance(value, (int, float, np.ndarray)) and not callable(value):
                out[f"opt.{name}"] = np.asarray(value)
    return out


def _row_name(model, array: str, index: tuple) -> str:
    if array.startswith("dof_") and index:
        j = int(model.dof_jntid[index[0]])
        return f" of joint '{mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)}'"
    for prefix, obj in _ROW_OBJECTS.items():
        if array.startswith(prefix) and index:
            name = mujoco.mj_id2name(model, getattr(mujoco.mjtObj, f"mjOBJ_{obj}"), int(index[0]))
            return f" of {obj.lower()} '{name}'" if name else f" of {obj.lower()} {index[0]}"
    return ""


def _fmt(v) -> str:
    return repr(float(v)) if isinstance(v, (float, np.floating)) else str(v)  # shortest exact form


def model_differences(rebuilt: mujoco.MjModel, embedded: mujoco.MjModel) -> list[str]:
    """One line per MjModel array (or option) that differs, the scenario's arrays first:
    ``body_mass of body 'target' [0]: the embedded scenario gives 150, the embedded model has 200``."""
    a, b = _model_arrays(rebuilt), _model_arrays(embedded)
    lines = []
    for name in sorted(set(a) | set(b), key=_order):
        x, y = a.get(name), b.get(name)
        if x is None or y is None or x.shape != y.shape:
            shapes = tuple(None if v is None else v.shape for v in (x, y))
            lines.append(f"{name}: the embedded scenario gives shape {shapes[0]}, the embedded model {shapes[1]}")
            continue
        same = np.array_equal(x, y, equal_nan=True) if x.dtype.kind in "fc" else np.array_equal(x, y)
        if same:
            continue
        bad = np.argwhere(~((x == y) | (np.isnan(x) & np.isnan(y)) if x.dtype.kind in "fc" else x == y))
        index = tuple(int(i) for i in bad[0]) if bad.size else ()
        where = _row_name(embedded, name, index)
        lines.append(f"{name}{where} {list(index)}: the embedded scenario gives {_fmt(x[index])}, "
                     f"the embedded model has {_fmt(y[index])}")
    return lines


def check_model(scenario, model: mujoco.MjModel, source: str) -> list[str]:
    """Differences between ``model`` and the model the scenario compiles to (empty: none)."""
    from tsrsim.systems import make_system

    rebuilt_system = make_system(scenario)
    rebuilt = rebuilt_system.model
    if source == "xml":  # compare like with like: the rebuilt model through its XML as well
        rebuilt = mujoco.MjModel.from_xml_string(rebuilt_system.model_xml)
    return model_differences(rebuilt, model)


def _state_diff(ref: np.ndarray, got: np.ndarray) -> np.ndarray:
    """|got - ref|, 0 where both are NaN, inf where only one is not finite or they differ in sign
    of infinity."""
    with np.errstate(invalid="ignore"):
        d = np.abs(got - ref)
    both_nan = np.isnan(got) & np.isnan(ref)
    same_inf = np.isinf(got) & (got == ref)
    d[both_nan | same_inf] = 0.0
    d[np.isnan(d)] = np.inf
    return d


def replay(path, tolerance: float | None = None) -> dict:
    """Re-run the logged scenario on the logged model; compare with the logged states and the
    scenario's model with the logged one.

    Returns a dict: ``max_abs_state_diff`` (over every logged q and qd) with its time
    ``max_diff_t_s`` and state ``max_diff_state``, the step counts, the run status,
    ``model_differences`` (lines; empty if the scenario gives the logged model), the
    ``tolerance`` used, and ``problems``: why the log does not verify (empty: it does).
    """
    from tsrsim.core.loop import Simulation

    tol = DEFAULT_TOLERANCE if tolerance is None else float(tolerance)
    if not tol >= 0.0:
        raise ScenarioError("--tolerance", "", f"expected a number >= 0, got {tolerance!r}")
    scenario, model, xml, log, source = load_embedded(path)
    model_diff = check_model(scenario, model, source)
    sim = _episode_simulation(path, scenario, model, xml, log) or Simulation(scenario, model=model, model_xml=xml)
    topic = sim.system.state_topic
    first = log.first(topic) if topic in log.topics else None
    if first is None:
        raise LogError(f"{path}: no messages on '{topic}' to compare with")
    first = first[1]
    named = isinstance(first.get("q"), dict) and isinstance(first.get("qd"), dict)
    keys = ([f"q.{k}" for k in first["q"]] + [f"qd.{k}" for k in first["qd"]]) if named else ["q", "qd"]
    try:  # streamed, one array per field
        t_logged, cols = log.columns(topic, keys)
        ref = np.column_stack([np.asarray(c, dtype=float) for c in cols])
    except (KeyError, TypeError, ValueError) as exc:
        raise LogError(f"{path}: '{topic}' messages without numeric q and qd ({exc})") from None
    duration = float(t_logged[-1])
    result = sim.run(None, duration=duration, record_states=True)
    names = keys if named else list(sim._state_names())
    states = np.asarray(result.states if result.states is not None else np.zeros((0, ref.shape[1])), dtype=float)
    n = min(len(ref), len(states))
    problems = []
    if model_diff:
        problems.append(f"the embedded scenario does not compile to the embedded model: {model_diff[0]}"
                        + (f" (and {len(model_diff) - 1} more model arrays)" if len(model_diff) > 1 else ""))
    if states.shape[1:] != ref.shape[1:]:
        raise LogError(f"{path}: '{topic}' holds {ref.shape[1]} states per step; the replay has {states.shape[1]}")
    worst, t_worst, name_worst = float("nan"), None, None
    if n:
        diff = _state_diff(ref[:n], states[:n])
        i, j = np.unravel_index(int(np.argmax(diff)), diff.shape)
        worst, t_worst, name_worst = float(diff[i, j]), float(t_logged[i]), names[j]
        if not worst <= tol:
            problems.append(f"replay differs by {worst:.6g} in {name_worst} at t = {t_worst:.6g} s "
                            f"(> tolerance {tol:g})")
    if len(states) != len(ref):
        problems.append(f"the replay gave {len(states)} steps ({result.status} at t = {result.t_end:.6g} s); "
                        f"the log has {len(ref)}")
    return {
        "log": str(path),
        "scenario": scenario.name,
        "steps_compared": int(n),
        "steps_logged": int(len(ref)),
        "max_abs_state_diff": worst,
        "max_diff_t_s": t_worst,
        "max_diff_state": name_worst,
        "tolerance": tol,
        "model_source": source,
        "model_differences": model_diff,
        "status": result.status,
        "truncated_log": log.truncated,
        "problems": problems,
        "verified": not problems,
    }
