"""Checks of the numeric settings of solvers and searches: a one-line error naming the setting.

NaN fails every check (a comparison with NaN is false), so ``min(a, b) > 0`` style tests,
which skip a NaN that is not first, are not used.
"""

from __future__ import annotations

import math
import numbers

from cheetah_ocp.exceptions import CheetahOcpError, SolverError


def is_real(value: object) -> bool:
    """Whether a value is a real number (numpy's included; True and False are not)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_positive(error: type[CheetahOcpError] = SolverError, **values: float) -> None:
    """Raise ``error`` unless every value is a finite number > 0 (named by its keyword; True is not one)."""
    for name, value in values.items():
        if not (is_real(value) and math.isfinite(value) and value > 0):
            raise error(f"{name} must be a positive finite number, got {value!r}")


def check_nonnegative(error: type[CheetahOcpError] = SolverError, **values: float) -> None:
    """Raise ``error`` unless every value is a finite number >= 0 (named by its keyword)."""
    for name, value in values.items():
        if not (is_real(value) and math.isfinite(value) and value >= 0):
            raise error(f"{name} must be a finite number >= 0, got {value!r}")


def check_flags(error: type[CheetahOcpError] = SolverError, **values: bool) -> None:
    """Raise ``error`` unless every value is True or False (named by its keyword)."""
    for name, value in values.items():
        if not isinstance(value, bool):
            raise error(f"{name} must be True or False, got {value!r}")


def check_count(name: str, value: int, minimum: int = 0, error: type[CheetahOcpError] = SolverError,
                maximum: int | None = None) -> None:
    """Raise ``error`` unless value is an integer >= minimum (and <= maximum when given)."""
    if (isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum
            or (maximum is not None and value > maximum)):
        bounds = f">= {minimum}" if maximum is None else f"from {minimum} to {maximum}"
        raise error(f"{name} must be an integer {bounds}, got {value!r}")


def is_json_number(value: object) -> bool:
    """Whether a value read from JSON is a number (true and false are not)."""
    return isinstance(value, int | float) and not isinstance(value, bool)
