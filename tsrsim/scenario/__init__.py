"""Scenarios: the typed description of one run (:mod:`.schema`) and how files become one
(:mod:`.loader`). A system's own block is its plug-in's dataclass (:mod:`tsrsim.systems`)."""
from tsrsim.scenario.loader import (OPTION_ORDER, DuplicateKeyError, apply_overrides, load_scenario,
                                    load_yaml, parse_override, scenario_from_data, with_changes)
from tsrsim.scenario.schema import (W_ORBIT, ControlConfig, ControllerConfig, LogConfig, OrbitConfig,
                                    PhysicsConfig, Scenario)

__all__ = ["OPTION_ORDER", "W_ORBIT", "ControlConfig", "ControllerConfig", "DuplicateKeyError", "LogConfig",
           "OrbitConfig", "PhysicsConfig", "Scenario", "apply_overrides", "load_scenario", "load_yaml",
           "parse_override", "scenario_from_data", "with_changes"]
