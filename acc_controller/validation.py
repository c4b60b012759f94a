"""Small validators shared by every parameter object and file loader.

Each validator is written as the requirement it enforces (``value > 0``), so a
NaN fails it too, and its message names the quantity, the value received and
what was expected.
"""

from __future__ import annotations

import math
from numbers import Real

__all__ = [
    "ParameterError",
    "require_real",
    "require_positive",
    "require_nonnegative",
    "require_negative",
    "require_in_range",
    "require_choice",
    "require_delay",
]


class ParameterError(ValueError):
    """A parameter value is missing, of the wrong type, or impossible."""


def require_real(name: str, value: object) -> float:
    """Return ``value`` as a finite float or raise :class:`ParameterError`."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ParameterError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return value


def require_positive(name: str, value: object, unit: str = "") -> float:
    """Return ``value`` as a float if it is finite and ``> 0``."""
    value = require_real(name, value)
    if not value > 0:
        raise ParameterError(f"{name} must be > 0{_unit(unit)}, got {value!r}")
    return value


def require_nonnegative(name: str, value: object, unit: str = "") -> float:
    """Return ``value`` as a float if it is finite and ``>= 0``."""
    value = require_real(name, value)
    if not value >= 0:
        raise ParameterError(f"{name} must be >= 0{_unit(unit)}, got {value!r}")
    return value


def require_negative(name: str, value: object, unit: str = "") -> float:
    """Return ``value`` as a float if it is finite and ``< 0``."""
    value = require_real(name, value)
    if not value < 0:
        raise ParameterError(f"{name} must be < 0{_unit(unit)}, got {value!r}")
    return value


def require_in_range(name: str, value: object, low: float, high: float) -> float:
    """Return ``value`` as a float if ``low <= value <= high``."""
    value = require_real(name, value)
    if not low <= value <= high:
        raise ParameterError(f"{name} must be in [{low}, {high}], got {value!r}")
    return value


def require_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``choices``."""
    if value not in choices:
        expected = ", ".join(repr(c) for c in choices)
        raise ParameterError(f"{name} must be one of {expected}, got {value!r}")
    return str(value)


def require_delay(delay: object) -> float:
    """Return the delay θ (s) as a float if it is a finite number ``>= 0``.

    The argument check of the stability functions, which take a bare delay
    rather than a :class:`~acc_controller.parameters.SensingParams`.

    Examples
    --------
    >>> require_delay(0.3)
    0.3
    >>> require_delay(-0.1)
    Traceback (most recent call last):
    ...
    acc_controller.validation.ParameterError: delay must be >= 0 s and finite, got -0.1
    """
    if isinstance(delay, bool) or not isinstance(delay, Real):
        raise ParameterError(f"delay must be a number of seconds, got {delay!r}")
    delay = float(delay)
    if not (math.isfinite(delay) and delay >= 0):
        raise ParameterError(f"delay must be >= 0 s and finite, got {delay!r}")
    return delay


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""
