"""Configuration: the schema (``schema``: YAML → frozen dataclasses, validated
once, layered defaults ← tuned[law] ← file ← flags), its value parsers
(``values``), the bounded reading of files (``files``, over :mod:`yamlconf`)
and the packaged ``defaults.yaml`` — every key with its default and unit.

``from rasidctl.config import load_config, Config, …`` is the interface.
"""

from rasidctl.config.schema import (  # noqa: F401
    Actuator, Config, ControlParams, DEFAULTS_SOURCE, DesignParams, DriveEffects, EstimatorParams, LAW_NAMES, MAX_CYCLES,
    MAX_MOVE_DISTANCE, MAX_TRAJECTORY_DURATION, MAX_TRAJECTORY_TICKS, PDGains, PlantParams, Rates,
    RealtimeParams, RuntimeParams, SensorParams, TUNED_KEY, TrajectoryParams, TrajectoryPreset,
    config_to_dict, load_config, tuned_section,
)

__all__ = ["Actuator", "Config", "ControlParams", "DEFAULTS_SOURCE", "DesignParams", "DriveEffects", "EstimatorParams", "LAW_NAMES", "MAX_CYCLES", "MAX_MOVE_DISTANCE", "MAX_TRAJECTORY_DURATION", "MAX_TRAJECTORY_TICKS", "PDGains", "PlantParams", "Rates", "RealtimeParams", "RuntimeParams", "SensorParams", "TUNED_KEY", "TrajectoryParams", "TrajectoryPreset", "config_to_dict", "load_config", "tuned_section"]
