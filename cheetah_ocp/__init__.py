"""cheetah_ocp: optimal mid-air reorientation (the falling cat) of the MIT Mini Cheetah."""

from cheetah_ocp.exceptions import CheetahOcpError, ModelError, ProblemError, SolverError, TrajectoryFileError
from cheetah_ocp.model import PlanarModel, load_planar_model, load_robot_model, reduce_to_sagittal

__version__ = "0.1.0"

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
