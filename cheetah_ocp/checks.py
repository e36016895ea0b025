"""Checks of the numeric settings of solvers and searches: a one-line error naming the setting.

NaN fails every check (a comparison with NaN is false), so ``min(a, b) > 0`` style tests,
which skip a NaN that is not first, are not used.
"""

from __future__ import annotations

import math
import numbers
from typing import get_args

import numpy as np

from cheetah_ocp.exceptions import CheetahOcpError, SolverError


def is_real(value: object) -> bool:
    """Whether a value is a real number (numpy's included; True and False are not)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


#: Loosest stopping tolerance a solver takes: a looser one would call a trajectory with gaps and
#: bound violations of that size converged, and a file would hold it as optimal.
MAX_TOL = 1e-2
#: Most threads a solver's maps take.
MAX_THREADS = 256


def check_type(name: str, value: object, expected: type, error: type[CheetahOcpError] = SolverError) -> None:
    """Raise ``error`` unless ``value`` is an instance of ``expected`` (named ``name``)."""
    if not isinstance(value, expected):
        raise error(f"{name} must be a {expected.__name__}, got {type(value).__name__}")


def check_tolerance(error: type[CheetahOcpError] = SolverError, **values: float) -> None:
    """Raise ``error`` unless every value is a number in (0, ``MAX_TOL``] (named by its keyword)."""
    for name, value in values.items():
        if not (is_real(value) and 0 < value <= MAX_TOL):
            raise error(f"{name} must be a number in (0, {MAX_TOL:g}], got {value!r}")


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


def check_choice(name: str, value: object, choices: object, error: type[CheetahOcpError] = SolverError) -> None:
    """Refuse a ``value`` that is not one of a ``Literal`` type's ``choices`` (``error`` naming them)."""
    allowed = get_args(choices)
    if not isinstance(value, str) or value not in allowed:
        raise error(f"unknown {name} {value!r} (expected {', '.join(allowed[:-1])} or {allowed[-1]})")


def check_count(name: str, value: int, minimum: int = 0, error: type[CheetahOcpError] = SolverError,
                maximum: int | None = None) -> None:
    """Raise ``error`` unless value is an integer >= minimum (and <= maximum when given)."""
    if (isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum
            or (maximum is not None and value > maximum)):
        bounds = f">= {minimum}" if maximum is None else f"from {minimum} to {maximum}"
        raise error(f"{name} must be an integer {bounds}, got {value!r}")


def _shape_text(shape: tuple[int | None, ...]) -> str:
    """A shape as numpy prints it, None as N: ``(N, 4)``, ``(656,)``."""
    sizes = ["N" if size is None else str(size) for size in shape]
    return f"({', '.join(sizes)}{',' if len(sizes) == 1 else ''})"


def checked_array(name: str, value: object, shape: tuple[int | None, ...],
                  error: type[CheetahOcpError] = SolverError, finite: bool = True) -> np.ndarray:
    """A float copy of an array of finite real numbers of ``shape`` (None: any size), or ``error`` naming the problem.

    Refused: what numpy cannot make an array of (nested sequences of unequal lengths), other
    dtypes than integer and float (strings, which numpy would parse, complex numbers, whose
    imaginary part it would drop, bools, objects), another shape, and unless not ``finite``
    NaN or inf.
    """
    try:
        array = np.asarray(value)
    except ValueError:  # ragged nested sequences
        raise error(f"{name} must be an array of shape {_shape_text(shape)}, "
                    "got nested sequences of unequal lengths") from None
    if array.dtype.kind not in "iuf":
        raise error(f"{name} must be real numbers, got dtype {array.dtype}")
    if array.ndim != len(shape) or any(want not in (None, got) for want, got in zip(shape, array.shape, strict=True)):
        raise error(f"{name} must have shape {_shape_text(shape)}, got {array.shape}")
    array = np.array(array, dtype=float)
    if finite and not np.all(np.isfinite(array)):
        raise error(f"{name} must be finite, got {np.count_nonzero(~np.isfinite(array))} non-finite values")
    return array


def is_json_number(value: object) -> bool:
    """Whether a value read from JSON is a number (true and false are not)."""
    return isinstance(value, int | float) and not isinstance(value, bool)
