"""The ACC follower in pure numpy: parameters, catalogue, delay line, anticipation and the N-vehicle controller."""

from acc_controller.anticipation import IntentPredictor, ScheduledPredictor
from acc_controller.catalogue import ParameterCatalogue, stable_without_delay
from acc_controller.controller import NO_TARGET, AccController, SensorReadings, constant_speed_history
from acc_controller.delay_line import DelayLine, delay_in_steps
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
    "AccController",
    "SensorReadings",
    "NO_TARGET",
    "constant_speed_history",
    "DelayLine",
    "delay_in_steps",
    "ScheduledPredictor",
    "IntentPredictor",
]
