"""The simulation settings, under the name the simulation code imports them by.

They are defined in `robomorph.shared.simconfig`, outside this package, so that checking a run's
settings does not import `robomorph.shared.sim` (whose `__init__` sets XLA_FLAGS): the coordinator
imports `robomorph.shared.simconfig` and never this module.
"""

from robomorph.shared.simconfig import (
    FITNESS_PER,
    PRESETS,
    Actuation,
    FitnessPer,
    HealthRule,
    KeepPolicy,
    MPPIConfig,
    PPOConfig,
    SACConfig,
    ServoConfig,
    SimConfig,
    TrainTermination,
    checked_preset,
    controller_names,
    preset,
    preset_names,
)

__all__ = [
    "FITNESS_PER",
    "PRESETS",
    "Actuation",
    "FitnessPer",
    "HealthRule",
    "KeepPolicy",
    "MPPIConfig",
    "PPOConfig",
    "SACConfig",
    "ServoConfig",
    "SimConfig",
    "TrainTermination",
    "checked_preset",
    "controller_names",
    "preset",
    "preset_names",
]
