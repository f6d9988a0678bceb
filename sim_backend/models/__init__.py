"""Vehicle models of the AR.Drone 2.0: the paper's simplified model and the physical model.

Frames and signs are stated once in :mod:`sim_backend.models.common`.
"""

from sim_backend.models.common import (
    BatteryParams,
    SensorNoise,
    SensorReadings,
    TruthState,
    VehicleInput,
    VehicleLimits,
    VehicleModel,
    saturate_tilt,
)
from sim_backend.models.physical import PhysicalModel, PhysicalParams, load_physical_params
from sim_backend.models.simplified import (
    AxisParams,
    SimplifiedModel,
    SimplifiedParams,
    load_simplified_params,
    simulate_open_loop,
)

__all__ = [
    "AxisParams",
    "BatteryParams",
    "PhysicalModel",
    "PhysicalParams",
    "SensorNoise",
    "SensorReadings",
    "SimplifiedModel",
    "SimplifiedParams",
    "TruthState",
    "VehicleInput",
    "VehicleLimits",
    "VehicleModel",
    "load_physical_params",
    "load_simplified_params",
    "saturate_tilt",
    "simulate_open_loop",
]
