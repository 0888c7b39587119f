"""JSON schemas of tsrsim's shared MCAP channels (Foxglove plots any numeric field by path).

The generic builders (a named state, a named command) and the controller's state; a system's
own channels have their schemas in its folder (``tsrsim/systems/<name>/schemas.py``).
"""
from __future__ import annotations

#: building blocks of the systems' schemas
NUM = {"type": "number"}
VEC3 = {"type": "array", "items": NUM, "minItems": 3, "maxItems": 3}


def _named(names, title):
    return {"type": "object", "title": title, "properties": {n: NUM for n in names}}


def named_state_schema(joint_names) -> dict:
    """{t, q: {joint: value}, qd: {joint: value}} (SI units / rad)."""
    return {
        "type": "object",
        "title": "generalized positions (m or rad) and velocities (m/s or rad/s) by joint name",
        "properties": {"t": NUM, "q": _named(joint_names, "q"), "qd": _named(joint_names, "qd")},
    }


def named_command_schema(actuator_names) -> dict:
    """{t, u: {actuator: value}} (N or N m)."""
    return {
        "type": "object",
        "title": "actuator commands (N m / N) by actuator name, after saturation",
        "properties": {"t": NUM, "u": _named(actuator_names, "u")},
    }


CONTROLLER_STATE_SCHEMA = {
    "type": "object",
    "title": "controller internal state (errors, sliding variables, adaptive gains)",
    "additionalProperties": True,
    "properties": {"t": NUM},
}
