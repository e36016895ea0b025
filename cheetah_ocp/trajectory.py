"""Solutions of the falling-cat problem: checks against Pinocchio, and the ``.npz`` format.

A ``Solution`` holds the trajectories (10-state and full 7-DoF), the solver's
report and the checks every consumer wants to see: constraint violation, the gap
between the optimum and its re-simulation through numeric Pinocchio, and the
drift of the centroidal angular momentum. The file format is documented in
``docs/trajectory_format.md``.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cheetah_ocp.collision import collision_checker
from cheetah_ocp.exceptions import CheetahOcpError, TrajectoryFileError
from cheetah_ocp.model import COORDINATES
from cheetah_ocp.problem import JOINT_ANGLES, Problem, problem_from_dict
from cheetah_ocp.simulation import angular_momentum, full_trajectory, rollout

FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class Solution:
    """A trajectory of a problem and what is known of its quality.

    Attributes:
        problem: the problem solved.
        xs: states (N+1, 10) [rad, rad/s]; us: pair torques (N, 4) [N m].
        q, v: full coordinates (N+1, 7) ``[x, z, pitch, joints]`` [m, rad] and rates.
        cost: objective value; status: the solver's status string.
        converged: the solver reported an optimum; never True for an unconverged run.
        iterations: solver iterations; solve_time: wall time [s]; solver: its name.
        max_constraint_violation: largest dynamics gap or bound violation.
        resimulation_gap_deg: largest difference of pitch and joint angles [deg]
            between xs and the torques rolled out through numeric Pinocchio.
        angular_momentum_drift: max |L(t) - L(0)| of the centroidal angular
            momentum along the solution [kg m^2/s].
        min_link_distance: smallest distance between non-adjacent links over the
            nodes, measured by coal on the URDF's collision geometry [m]; negative
            when links overlap.
        closest_links: the two links of ``min_link_distance``.
        stats: further solver statistics (JSON-ready).
        duals: multipliers for warm starts of the solver that found it: ``(lam_g, lam_x)``
            of the shooting NLP (Ipopt), or the interior point's (gaps, torque bounds,
            joint bounds and margins); None for the others.
    """

    problem: Problem
    xs: np.ndarray
    us: np.ndarray
    q: np.ndarray
    v: np.ndarray
    cost: float
    status: str
    converged: bool
    iterations: int
    solve_time: float
    solver: str
    max_constraint_violation: float
    resimulation_gap_deg: float
    angular_momentum_drift: float
    min_link_distance: float = float("nan")
    closest_links: tuple[str, str] = ("", "")
    stats: dict = field(default_factory=dict)
    duals: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def t(self) -> np.ndarray:
        """Node times (N+1,) [s]."""
        return self.problem.times

    @property
    def final_pitch(self) -> float:
        """Pitch at the end of the horizon [rad]."""
        return float(self.xs[-1, 0])

    @property
    def motor_torques(self) -> np.ndarray:
        """Torque of each motor (N, 4) [N m]: half the pair torque."""
        return self.us / 2.0

    def joint_limit_margin(self) -> float:
        """Smallest distance of any joint angle to its bound [rad] (negative if violated)."""
        lim = self.problem.limits
        joints = self.xs[:, JOINT_ANGLES]
        return float(min((joints - lim.joint_lower).min(), (lim.joint_upper - joints).min()))

    def report(self) -> dict:
        """The summary as JSON-ready values (angles in degrees, torques per motor)."""
        limits = self.problem.limits
        return {
            "status": self.status,
            "converged": self.converged,
            "solver": self.solver,
            "iterations": self.iterations,
            "solve_time_s": self.solve_time,
            "cost": self.cost,
            "initial_pitch_deg": float(np.rad2deg(self.xs[0, 0])),
            "final_pitch_deg": float(np.rad2deg(self.final_pitch)),
            "max_motor_torque_nm": np.abs(self.motor_torques).max(axis=0).tolist(),
            "motor_torque_limit_nm": (limits.torque / 2.0).tolist(),
            "joint_limit_margin_rad": self.joint_limit_margin(),
            "max_constraint_violation": self.max_constraint_violation,
            "angular_momentum_drift": self.angular_momentum_drift,
            "resimulation_gap_deg": self.resimulation_gap_deg,
            "min_link_distance_m": self.min_link_distance,
            "closest_links": list(self.closest_links),
        }


def evaluate(problem: Problem, xs: np.ndarray, us: np.ndarray, step, **report) -> Solution:
    """Check a trajectory against the problem and Pinocchio, and wrap it as a ``Solution``.

    Args:
        problem: the problem.
        xs, us: states (N+1, 10) and pair torques (N, 4).
        step: the discrete dynamics ``(x, u) -> x_next`` used by the solver (CasADi).
        **report: the solver's fields: cost, status, converged, iterations,
            solve_time, solver, stats.

    Returns:
        The ``Solution``.
    """
    N = problem.N
    x_next = np.asarray(step.map(N)(xs[:-1].T, us.T)).T
    gaps = np.abs(x_next - xs[1:]).max(initial=0.0)
    lim = problem.limits
    joints = xs[:, JOINT_ANGLES]
    bound = max(0.0, (lim.joint_lower - joints).max(), (joints - lim.joint_upper).max(),
                (np.abs(us) - lim.torque).max())
    x0_gap = np.abs(xs[0] - problem.x0).max()
    q, v = full_trajectory(problem.model, xs, problem.times)
    q_sim, _ = rollout(problem.model, q[0], v[0], us, problem.dt)
    gap = np.rad2deg(np.abs(q_sim[:, 2:] - q[:, 2:]).max())
    momentum = angular_momentum(problem.model, q, v)["total"]
    checker = collision_checker(problem.model.urdf)
    closest = min((checker.closest_pair(x[JOINT_ANGLES]) for x in xs), key=lambda pair: pair[1])
    return Solution(
        problem=problem, xs=xs, us=us, q=q, v=v,
        max_constraint_violation=float(max(gaps, bound, x0_gap)),
        resimulation_gap_deg=float(gap),
        angular_momentum_drift=float(np.abs(momentum - momentum[0]).max()),
        min_link_distance=closest[1],
        closest_links=closest[0],
        **report,
    )


def _atomic_write(path: Path, write) -> None:
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise TrajectoryFileError(f"{path}: directory {directory} does not exist")
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_solution(solution: Solution, path: str | Path) -> Path:
    """Write a solution as ``.npz`` (t, q, v, x, u, meta), atomically.

    Raises:
        TrajectoryFileError: the path cannot be written.
    """
    from cheetah_ocp import __version__

    path = Path(path)
    report = solution.report()
    meta = {
        "format_version": FORMAT_VERSION,
        "package_version": __version__,
        "coordinates": list(COORDINATES),
        "problem": solution.problem.to_dict(),
        "fingerprint": solution.problem.fingerprint(),
        "urdf": str(solution.problem.model.urdf),
        "urdf_joints": solution.problem.to_dict()["model"]["urdf_joints"],
        "solver": {**report, "stats": solution.stats},
        "optimal": bool(solution.converged),
    }
    arrays = {"t": solution.t, "q": solution.q, "v": solution.v, "x": solution.xs, "u": solution.us,
              "meta": np.array(json.dumps(meta))}
    try:
        _atomic_write(path, lambda handle: np.savez(handle, **arrays))
    except OSError as exc:
        raise TrajectoryFileError(f"{path}: cannot write ({exc.strerror or exc})") from None
    return path


def load_solution(path: str | Path) -> Solution:
    """Read a solution written by ``save_solution``.

    Raises:
        TrajectoryFileError: the file is missing, not an npz of this format, or inconsistent.
    """
    path = Path(path)
    if not path.is_file():
        raise TrajectoryFileError(f"{path}: file not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: np.asarray(data[key]) for key in ("t", "q", "v", "x", "u", "meta")}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise TrajectoryFileError(f"{path}: not a cheetah_ocp trajectory file ({exc})") from None
    try:
        meta = json.loads(str(arrays["meta"]))
        problem = problem_from_dict(meta["problem"])
        solver = meta["solver"]
    except (json.JSONDecodeError, KeyError, CheetahOcpError) as exc:
        raise TrajectoryFileError(f"{path}: malformed meta ({exc})") from None
    N = problem.N
    expected = {"t": (N + 1,), "q": (N + 1, 7), "v": (N + 1, 7), "x": (N + 1, 10), "u": (N, 4)}
    for key, shape in expected.items():
        if arrays[key].shape != shape:
            raise TrajectoryFileError(f"{path}: '{key}' has shape {arrays[key].shape}, expected {shape}")
        if not np.all(np.isfinite(arrays[key])):
            raise TrajectoryFileError(f"{path}: '{key}' holds non-finite values")
    return Solution(
        problem=problem, xs=arrays["x"], us=arrays["u"], q=arrays["q"], v=arrays["v"],
        cost=float(solver["cost"]), status=str(solver["status"]), converged=bool(meta["optimal"]),
        iterations=int(solver["iterations"]), solve_time=float(solver["solve_time_s"]),
        solver=str(solver["solver"]), max_constraint_violation=float(solver["max_constraint_violation"]),
        resimulation_gap_deg=float(solver["resimulation_gap_deg"]),
        angular_momentum_drift=float(solver["angular_momentum_drift"]),
        min_link_distance=float(solver.get("min_link_distance_m", float("nan"))),
        closest_links=tuple(solver.get("closest_links", ("", ""))), stats=dict(solver.get("stats", {})),
    )
