"""JSON schemas of tsrsim's own MCAP channels (Foxglove plots any numeric field by path)."""
from __future__ import annotations

_NUM = {"type": "number"}
_VEC3 = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}


def _named(names, title):
    return {"type": "object", "title": title, "properties": {n: _NUM for n in names}}


def named_state_schema(joint_names) -> dict:
    """{t, q: {joint: value}, qd: {joint: value}} (SI units / rad)."""
    return {
        "type": "object",
        "title": "generalized positions (m or rad) and velocities (m/s or rad/s) by joint name",
        "properties": {"t": _NUM, "q": _named(joint_names, "q"), "qd": _named(joint_names, "qd")},
    }


def named_command_schema(actuator_names) -> dict:
    """{t, u: {actuator: value}} (N or N m)."""
    return {
        "type": "object",
        "title": "actuator commands (N m / N) by actuator name, after saturation",
        "properties": {"t": _NUM, "u": _named(actuator_names, "u")},
    }


MOMENTUM_SCHEMA = {
    "type": "object",
    "title": "compound system momentum about its CoM (orbital-frame axes) and kinetic energy",
    "properties": {
        "t": _NUM,
        "P": {**_VEC3, "description": "linear momentum, kg m/s"},
        "L": {**_VEC3, "description": "angular momentum about the system CoM, kg m^2/s"},
        "L_z": {**_NUM, "description": "L about the orbit normal, kg m^2/s"},
        "kinetic_energy": {**_NUM, "description": "J"},
        "target_rate": {**_NUM, "description": "target absolute spin rate about z, rad/s"},
        "base_attitude_error": {**_NUM, "description": "base attitude minus its initial value, rad"},
        "com": {**_VEC3, "description": "system CoM, m"},
    },
}

CONTROLLER_STATE_SCHEMA = {
    "type": "object",
    "title": "controller internal state (errors, sliding variables, adaptive gains)",
    "additionalProperties": True,
    "properties": {"t": _NUM},
}
