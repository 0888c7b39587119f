"""Re-simulate a run from what its log embeds and compare (``tsrsim replay --verify``)."""
from __future__ import annotations

import os
import tempfile

import mujoco
import numpy as np
import yaml

from tsrsim.errors import LogError, ScenarioError
from tsrsim.mcaplog import read_log
from tsrsim.scenario import scenario_from_data


def load_embedded(path):
    """(scenario, model, model_xml, log) rebuilt from a log's attachments."""
    log = read_log(path)
    if "scenario.yaml" not in log.attachments:
        raise LogError(f"{path}: no 'scenario.yaml' attachment; cannot rebuild the run")
    try:
        scenario = scenario_from_data(yaml.safe_load(log.attachments["scenario.yaml"]), f"{path} (embedded scenario)")
    except yaml.YAMLError as exc:
        raise LogError(f"{path}: embedded scenario is not valid YAML: {exc}") from None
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
        finally:
            os.unlink(tmp)
    elif xml is not None:
        model = mujoco.MjModel.from_xml_string(xml.decode())
    else:
        raise LogError(f"{path}: no embedded model (model.mjb / model.xml)")
    return scenario, model, (xml.decode() if xml else None), log


def replay(path) -> dict:
    """Re-run the logged scenario on the logged model; compare with the logged states.

    Returns a dict with ``max_abs_state_diff`` (over every logged q and qd), the step count
    compared, and the run status.
    """
    from tsrsim.sim import Simulation
    from tsrsim.systems import make_system  # noqa: F401  (system registry)

    scenario, model, xml, log = load_embedded(path)
    sim = Simulation(scenario, model=model, model_xml=xml)
    topic = sim.system.state_topic
    logged = log.messages.get(topic, [])
    if not logged:
        raise LogError(f"{path}: no messages on '{topic}' to compare with")
    duration = logged[-1][0] * 1e-9
    result = sim.run(None, duration=duration, record_states=True)
    def flat(v):  # named (dict) or positional (list) state
        return list(v.values()) if isinstance(v, dict) else list(v)

    ref = np.array([flat(m["q"]) + flat(m["qd"]) for _, m in logged], dtype=float)
    n = min(len(ref), len(result.states))
    diff = np.abs(result.states[:n] - ref[:n])
    return {
        "log": str(path),
        "scenario": scenario.name,
        "steps_compared": int(n),
        "steps_logged": int(len(ref)),
        "max_abs_state_diff": float(np.nanmax(diff)) if n else float("nan"),
        "status": result.status,
        "truncated_log": log.truncated,
    }
