"""The ACC follower in pure numpy: parameters, catalogue and (later) the N-vehicle controller."""

from acc_controller.catalogue import ParameterCatalogue, stable_without_delay
from acc_controller.parameters import (
    DEFAULT_MAX_BRAKING,
    EXAMPLE_CONTROLLER,
    ControllerParams,
    ResponseParams,
    SensingParams,
    VehicleParams,
)
from acc_controller.validation import ParameterError

__all__ = [
    "ControllerParams",
    "SensingParams",
    "ResponseParams",
    "VehicleParams",
    "ParameterCatalogue",
    "ParameterError",
    "stable_without_delay",
    "DEFAULT_MAX_BRAKING",
    "EXAMPLE_CONTROLLER",
]
