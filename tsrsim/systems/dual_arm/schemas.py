"""JSON schemas of the dual-arm robot's MCAP channels (``/dual_arm/*``; its ``log_channels``).

Its state and command use the generic named schemas, re-exported here.
"""
from __future__ import annotations

from tsrsim.io.schemas import NUM as _NUM, VEC3 as _VEC3, named_command_schema, named_state_schema

__all__ = ["MOMENTUM_SCHEMA", "named_command_schema", "named_state_schema"]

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
