"""cheetah_ocp: optimal mid-air reorientation (the falling cat) of the MIT Mini Cheetah."""

from __future__ import annotations

import importlib
from typing import Any

from cheetah_ocp.exceptions import CheetahOcpError, ModelError, ProblemError, SolverError, TrajectoryFileError

__version__ = "0.1.0"

# Imported on first use, so that ``python -m cheetah_ocp.model`` does not find the
# module already imported by its package (runpy warns about that on stderr).
_LAZY = {
    "PlanarModel": "cheetah_ocp.model",
    "load_planar_model": "cheetah_ocp.model",
    "load_robot_model": "cheetah_ocp.model",
    "reduce_to_sagittal": "cheetah_ocp.model",
}

__all__ = [
    "CheetahOcpError",
    "ModelError",
    "PlanarModel",
    "ProblemError",
    "SolverError",
    "TrajectoryFileError",
    "__version__",
    "load_planar_model",
    "load_robot_model",
    "reduce_to_sagittal",
]


def __getattr__(name: str) -> Any:
    """Import the names of ``_LAZY`` on first access."""
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
