"""cheetah_ocp: optimal mid-air reorientation (the falling cat) of the MIT Mini Cheetah."""

from __future__ import annotations

import importlib
from typing import Any

from cheetah_ocp.exceptions import (
    CheetahOcpError,
    GuessError,
    ModelError,
    OutputFileError,
    ProblemError,
    SolverError,
    SolverFailedError,
    TrajectoryFileError,
)

__version__ = "0.1.0"

# Imported on first use, so that ``python -m cheetah_ocp.model`` does not find the
# module already imported by its package (runpy warns about that on stderr).
_LAZY = {
    "PlanarModel": "cheetah_ocp.model",
    "load_planar_model": "cheetah_ocp.model",
    "load_robot_model": "cheetah_ocp.model",
    "reduce_to_sagittal": "cheetah_ocp.model",
    "Problem": "cheetah_ocp.problem",
    "Weights": "cheetah_ocp.problem",
    "Limits": "cheetah_ocp.problem",
    "ShootingOptions": "cheetah_ocp.shooting",
    "solve_shooting": "cheetah_ocp.shooting",
    "DDPOptions": "cheetah_ocp.ddp",
    "solve_ddp": "cheetah_ocp.ddp",
    "InteriorPointOptions": "cheetah_ocp.interior_point",
    "solve_interior_point": "cheetah_ocp.interior_point",
    "solve": "cheetah_ocp.solvers",
    "solve_multistart": "cheetah_ocp.multistart",
    "Solution": "cheetah_ocp.trajectory",
    "save_solution": "cheetah_ocp.trajectory",
    "load_solution": "cheetah_ocp.trajectory",
}

__all__ = [
    "CheetahOcpError",
    "DDPOptions",
    "GuessError",
    "InteriorPointOptions",
    "Limits",
    "ModelError",
    "OutputFileError",
    "PlanarModel",
    "Problem",
    "ProblemError",
    "ShootingOptions",
    "Solution",
    "SolverError",
    "SolverFailedError",
    "TrajectoryFileError",
    "Weights",
    "__version__",
    "load_planar_model",
    "load_robot_model",
    "load_solution",
    "reduce_to_sagittal",
    "save_solution",
    "solve",
    "solve_ddp",
    "solve_interior_point",
    "solve_multistart",
    "solve_shooting",
]


def __getattr__(name: str) -> Any:
    """Import the names of ``_LAZY`` on first access."""
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
