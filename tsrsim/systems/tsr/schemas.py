"""JSON schemas of the tethered space robot's MCAP channels (``/tsr/*``; its ``log_channels``)."""
from __future__ import annotations

from tsrsim.io.schemas import NUM as _NUM, VEC3 as _VEC3

_XI = {"type": "object", "properties": {"l": _NUM, "alpha": _NUM, "psi": _NUM}}

TSR_STATE_SCHEMA = {
    "type": "object",
    "title": "TSR coordinates xi = (l m, alpha rad, psi rad) and rates, finger angles (rad), full q/qd",
    "properties": {
        "t": _NUM, "xi": _XI, "xid": _XI,
        "gamma": {"type": "object", "additionalProperties": _NUM, "description": "finger joint angles by name, rad"},
        # Positional, not named: the chain's ball joints and the free joints have several
        # coordinates each (quaternions in q), and replay compares the whole MuJoCo state.
        "q": {"type": "array", "items": _NUM,
              "description": "MuJoCo qpos in the order of the embedded model (model.mjb), m / rad / quaternion"},
        "qd": {"type": "array", "items": _NUM,
               "description": "MuJoCo qvel in the order of the embedded model (model.mjb), m/s / rad/s"},
    },
}

TSR_TARGET_SCHEMA = {
    "type": "object",
    "title": "target centroid r_O (m), velocity v_O (m/s), MRP sigma, yaw psi_t (rad, unwrapped), "
             "spin omega_z (rad/s), handle axis centre handle_O (m)",
    "properties": {"t": _NUM, "r_O": _VEC3, "v_O": _VEC3, "sigma": _VEC3, "psi_t": _NUM,
                   "omega_z": _NUM, "handle_O": _VEC3},
}

TSR_COMMAND_SCHEMA = {
    "type": "object",
    "title": "reel tension T (N), thrust F_O (N, orbital axes), yaw torque tau_z (N m), finger servo commands (rad)",
    "properties": {"t": _NUM, "T": _NUM, "F_O": {"type": "array", "items": _NUM}, "tau_z": _NUM,
                   "finger_ctrl": {"type": "object"}},
}


def contact_schema(place_names) -> dict:
    """Per contact place: wrench (F_x N, F_y N, M_z N m) of the gripper on the target, orbital
    axes, moment about the capture-area centre; active (1 in contact, 0 not); penetration (m).
    (The channel is protobuf with this layout: numbers only.)"""
    wrench = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
    return {
        "type": "object",
        "title": "contact wrench per place (gripper on target), N / N m",
        "properties": {
            "t": _NUM,
            "F_N": {"type": "object", "properties": {n: wrench for n in place_names}},
            "active": {"type": "object", "properties": {n: _NUM for n in place_names},
                       "description": "1 where the place is in contact, else 0"},
            "penetration_m": {"type": "object", "properties": {n: _NUM for n in place_names}},
        },
    }


CAPTURE_SCHEMA = {
    "type": "object",
    "title": "capture outcome at the end of the run",
    "properties": {"t": _NUM, "captured": {"type": "boolean"}, "caged": {"type": "boolean"},
                   "detail": {"type": "string"}},
}
