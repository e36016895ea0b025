"""Solutions of the falling-cat problem: checks against Pinocchio, and the ``.npz`` format.

A ``Solution`` holds the trajectories (10-state and full 7-DoF), the solver's
report and the checks every consumer wants to see: constraint violation, the gap
between the optimum and its re-simulation through numeric Pinocchio, and the
drift of the centroidal angular momentum. The file format is documented in
``docs/trajectory_format.md``.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cheetah_ocp.checks import check_count, check_type, is_json_number
from cheetah_ocp.collision import collision_checker
from cheetah_ocp.exceptions import CheetahOcpError, TrajectoryFileError
from cheetah_ocp.files import atomic_write, checked_path, to_json
from cheetah_ocp.model import COORDINATES, DEFAULT_URDF, PlanarModel
from cheetah_ocp.problem import JOINT_ANGLES, JOINT_RATES, Problem, problem_from_dict
from cheetah_ocp.simulation import full_trajectory, rollout, total_angular_momentum

if TYPE_CHECKING:
    from cheetah_ocp.ocp_functions import OcpFunctions

#: 2 since 2026-12-22: the fingerprint no longer hashes the URDF's path (format 1's did; both are read)
FORMAT_VERSION = 2
#: The re-simulation integrates each interval by this many RK4 steps (the optimiser takes one), so that
#: its gap measures the discretisation too: at +-90 deg 1.3e-5 / 3.2e-5 deg, against 5e-9 / 3e-8 with one step.
RESIMULATION_SUBSTEPS = 4

#: The arrays of a trajectory file, ``meta`` (a JSON string) last.
_KEYS = ("t", "q", "v", "x", "u", "meta")
#: The multipliers' arrays are this prefix and their index.
_DUALS = "duals_"
#: Most numbers a file's multiplier array may hold per node (its header is refused beyond): the largest,
#: the interior point's of the state bounds and margins with speed bounds, holds 16 bounds and the
#: self-collision margins (one per pair of bodies, 6 for the Mini Cheetah) a node.
_MOST_DUALS_PER_NODE = 100

#: The kinds of value a meta field may be, named for messages; a number may be null (NaN).
_NUMBER = (int, float, type(None))
_KIND_NAMES = {dict: "an object", list: "an array", str: "a string", bool: "true or false", int: "an integer",
               _NUMBER: "a number or null"}

#: Default of ``_entry``: the field is required.
_REQUIRED = object()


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
        max_constraint_violation: largest dynamics gap, bound or self-collision margin
            violation (``evaluate``).
        resimulation_gap_deg: largest difference of pitch and joint angles [deg]
            between xs and the torques rolled out through numeric Pinocchio, each interval
            by ``RESIMULATION_SUBSTEPS`` RK4 steps (the discretisation's error included).
        angular_momentum_drift: max |L(t) - L(0)| of the centroidal angular
            momentum along the solution [kg m^2/s].
        min_link_distance: smallest distance between non-adjacent links over the
            nodes, measured by coal on the URDF's collision geometry [m]; negative
            when links overlap.
        closest_links: the two links of ``min_link_distance``.
        stats: further solver statistics (JSON-ready).
        duals: multipliers for warm starts of the solver that found it: ``(lam_g, lam_x)``
            of the shooting NLP (Ipopt, FATROP), or the interior point's (gaps, torque
            bounds, joint bounds and margins); None for DDP. Saved with the trajectory.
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
    duals: tuple[np.ndarray, ...] | None = None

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

    def max_joint_speeds(self) -> np.ndarray:
        """The largest joint-rate magnitude of each joint (4,) [rad/s]."""
        return np.abs(self.xs[:, JOINT_RATES]).max(axis=0)

    def joint_speed_limits(self) -> np.ndarray:
        """The joint speed bounds (4,) [rad/s]: the problem's when it has them, else the model's (the URDF's)."""
        speed = self.problem.limits.joint_speed
        return self.problem.model.velocity_limit if speed is None else speed

    def joint_limit_margin(self) -> float:
        """Smallest distance of any joint angle to its bound [rad] (negative if violated)."""
        lim = self.problem.limits
        joints = self.xs[:, JOINT_ANGLES]
        return float(min((joints - lim.joint_lower).min(), (lim.joint_upper - joints).min()))

    def report(self) -> dict:
        """The summary as JSON-ready values, each key naming its unit.

        Pitch angles and the re-simulation gap in degrees (``_deg``), the joint-limit
        margin in radians (``joint_limit_margin_rad``), torques per motor [N m], joint
        speeds [rad/s] against the problem's bounds or, where it has none
        (``joint_speed_limits_enforced`` false), the URDF's, the solve time [s] and the link
        distance [m]. Without a unit in their names: the cost (the problem's, of
        rad^2 s, (rad/s)^2 s and (N m)^2 s terms), the largest constraint violation (in the
        unit of each constraint: rad, rad/s, N m or m) and the angular-momentum drift
        [kg m^2/s].
        """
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
            "max_joint_speed_rad_s": self.max_joint_speeds().tolist(),
            "joint_speed_limit_rad_s": self.joint_speed_limits().tolist(),
            "joint_speed_limits_enforced": limits.joint_speed is not None,
            "max_constraint_violation": self.max_constraint_violation,
            "angular_momentum_drift": self.angular_momentum_drift,
            "resimulation_gap_deg": self.resimulation_gap_deg,
            "min_link_distance_m": self.min_link_distance,
            "closest_links": list(self.closest_links),
        }


def evaluate(problem: Problem, xs: np.ndarray, us: np.ndarray, functions: OcpFunctions,
             **report: Any) -> Solution:
    """Check a trajectory against the problem and Pinocchio, and wrap it as a ``Solution``.

    ``max_constraint_violation`` is the largest of: the RK4 gaps, x0's, the joint bounds
    [rad], the joint speed bounds [rad/s] when the problem has them, the torque bounds
    [N m] and the self-collision margins [m] when it has them.

    Args:
        problem: the problem.
        xs, us: states (N+1, 10) [rad, rad/s] and pair torques (N, 4) [N m].
        functions: the solver's stage functions (``ocp_functions(problem)``): the discrete
            dynamics ``step``, one RK4 step of ``problem.dt`` [s], and the self-collision
            margins ``collision``.
        **report: the solver's fields: cost, status, converged, iterations,
            solve_time, solver, stats, and duals (its multipliers, for warm starts) when it has them.

    Returns:
        The ``Solution``; when the trajectory is not finite (a diverged solve, whose backend
        may report any cost), its cost, re-simulation gap and link distance are NaN.
    """
    finite = bool(np.all(np.isfinite(xs)) and np.all(np.isfinite(us)))
    if not finite:
        report = {**report, "cost": float("nan")}
    N = problem.N
    x_next = np.asarray(functions.step.map(N)(xs[:-1].T, us.T)).T
    gaps = np.abs(x_next - xs[1:]).max(initial=0.0)
    joints = xs[:, JOINT_ANGLES]
    block, lower, upper = problem.state_bounds()  # the joint angles, and the rates with speed bounds
    bound = max(0.0, (lower - xs[:, block]).max(), (xs[:, block] - upper).max(),
                (np.abs(us) - problem.limits.torque).max())
    if functions.collision is not None:
        bound = max(bound, -float(np.asarray(functions.collision.map(N + 1)(joints.T)).min()))
    x0_gap = np.abs(xs[0] - problem.x0).max()
    q, v = full_trajectory(problem.model, xs, problem.times)
    if finite:
        q_sim, _ = rollout(problem.model, q[0], v[0], us, problem.dt, RESIMULATION_SUBSTEPS)
        gap = np.rad2deg(np.abs(q_sim[:, 2:] - q[:, 2:]).max())
    else:
        gap = float("nan")  # not measured: the rollout takes finite torques and initial states only
    momentum = total_angular_momentum(problem.model, q, v)
    checker = collision_checker(problem.model.urdf)
    closest = (min((checker.closest_pair(x[JOINT_ANGLES]) for x in xs), key=lambda pair: pair[1]) if finite
               else (("", ""), float("nan")))  # not measured
    return Solution(
        problem=problem, xs=xs, us=us, q=q, v=v,
        max_constraint_violation=float(max(gaps, bound, x0_gap)),
        resimulation_gap_deg=float(gap),
        angular_momentum_drift=float(np.abs(momentum - momentum[0]).max()),
        min_link_distance=closest[1],
        closest_links=closest[0],
        **report,
    )


def save_solution(solution: Solution, path: str | Path) -> Path:
    """Write a solution as ``.npz`` (t, q, v, x, u, meta, and its multipliers), atomically (``files.atomic_write``).

    ``meta`` is strict JSON: a non-finite value (the cost or re-simulation gap of a
    failed solve) is written as null. Nothing is written that ``load_solution`` would
    refuse: the arrays must be real floating point, finite (a diverged solve's states
    are not) and of the problem's shapes, the report's fields of their types
    (``converged`` True or False...) and ``stats`` JSON-ready.

    Raises:
        TrajectoryFileError: the solution is not one a file can hold (nothing is
            written), or the path cannot be written.
    """
    from cheetah_ocp import __version__

    check_type("solution", solution, Solution, TrajectoryFileError)
    path = checked_path(path, TrajectoryFileError)
    refused = f"{path}: not written"
    arrays = {"t": solution.t, "q": np.asarray(solution.q), "v": np.asarray(solution.v),
              "x": np.asarray(solution.xs), "u": np.asarray(solution.us)}
    arrays.update({f"{_DUALS}{i}": np.asarray(d, dtype=float) for i, d in enumerate(solution.duals or ())})
    for key, array in arrays.items():
        _check_array(refused, key, array.dtype, array.shape, solution.problem.N)
        _check_finite(refused, key, array)
    report = solution.report()
    meta = {
        "format_version": FORMAT_VERSION,
        "package_version": __version__,
        "coordinates": list(COORDINATES),
        "problem": solution.problem.to_dict(),
        "fingerprint": solution.problem.fingerprint(),
        "model_numbers": solution.problem.model.dynamics_numbers(),
        "urdf": str(solution.problem.model.urdf),
        "urdf_joints": solution.problem.to_dict()["model"]["urdf_joints"],
        "solver": {**report, "stats": solution.stats},
        "optimal": bool(solution.converged),
    }
    try:
        text = to_json(meta)
    except (TypeError, ValueError, RecursionError) as exc:  # an object JSON lacks; a circular or too deep stats
        raise TrajectoryFileError(f"{refused}: its report or stats are not JSON ({type(exc).__name__}: "
                                  f"{' '.join(str(exc).split())})") from None
    _report_fields(refused, json.loads(text))  # what load_solution will check
    arrays["meta"] = np.array(text)
    try:
        atomic_write(path, lambda handle: np.savez(handle, **arrays))
    except OSError as exc:
        raise TrajectoryFileError(f"{path}: cannot write ({exc.strerror or exc})") from None
    return path


def load_solution(path: str | Path, model: PlanarModel | None = None) -> Solution:
    """Read a solution written by ``save_solution``; a null number in ``meta`` reads as NaN.

    The multipliers, when the file holds them (``duals_0``, ``duals_1``, ...), become the
    solution's ``duals``; their shapes are the solver's to check when they start a solve.
    Each array's ``.npy`` header is checked before its data are read, so that a corrupt
    header announcing a huge array is refused without allocating it. Files of format 1
    (before 2026-12-22, whose fingerprint also hashed the URDF's path) are read too. A
    file's URDF that is not on this machine (a file of another checkout) is replaced by
    the package's when it has its file name; the fingerprint then checks its content.

    Args:
        path: the ``.npz`` file.
        model: the model its problem was built with, when not the one ``load_planar_model``
            makes of the file's URDF, variant and armature (another ``SagittalSpec``, an
            edited Pinocchio model, a URDF that is not where the file says); its numbers must
            be those saved.

    Raises:
        TrajectoryFileError: the file is missing, a directory, unreadable, not an npz
            of this format, its URDF missing here (and not the package's), or inconsistent
            (array shapes or node times other than the problem's, arrays not real floating
            point or not finite, meta fields missing
            or of the wrong type, ``optimal`` other than ``solver.converged``), or its
            problem no longer the one saved (``fingerprint``: its URDF was edited since;
            ``model_numbers``: the model rebuilt, or given, has other dynamics).
    """
    path = checked_path(path, TrajectoryFileError)
    with _archive(path) as (archive, duals):
        meta = _read_meta(path, archive)
        version = _entry(path, meta, "format_version", int)
        if version not in (1, FORMAT_VERSION):
            raise TrajectoryFileError(f"{path}: format version {version}, this package reads 1 and {FORMAT_VERSION}")
        spec = _entry(path, meta, "problem", dict)
        fingerprint = _entry(path, meta, "fingerprint", str)
        saved_urdf = spec.get("model", {}).get("urdf") if isinstance(spec.get("model"), dict) else None
        if version == 1 and not isinstance(saved_urdf, str):  # its fingerprint hashed that path
            raise TrajectoryFileError(f"{path}: malformed meta 'problem' (model.urdf must be a file name, "
                                      f"got {_shown(saved_urdf)})")
        # Nothing at the URDF's path here (a file of another checkout; a name too long to look up
        # counts as nothing): the package's URDF of that name is read in its place, and the
        # fingerprint, which hashes the content, says whether it is the same robot.
        packaged = (model is None and isinstance(saved_urdf, str) and saved_urdf != ""
                    and not os.path.lexists(saved_urdf))
        if packaged and Path(saved_urdf).name != DEFAULT_URDF.name:
            raise TrajectoryFileError(f"{path}: its URDF {saved_urdf} is not on this machine "
                                      "(load_solution(path, model=...) takes the model)")
        if packaged:
            spec = {**spec, "model": {**spec["model"], "urdf": str(DEFAULT_URDF)}}
        try:
            problem = problem_from_dict(spec, model)
        except CheetahOcpError as exc:
            reason = " ".join(str(exc).split())  # on one line, though it may quote an array
            raise TrajectoryFileError(f"{path}: malformed meta 'problem' ({reason})") from None
        expected = problem.fingerprint(urdf_path=saved_urdf if version == 1 else None)
        if expected != fingerprint:
            if model is not None:
                cause = "the model given is not the one it was saved with, or its URDF changed"
            elif packaged:
                cause = (f"the package's URDF {DEFAULT_URDF}, read in place of {saved_urdf} (not on this "
                         "machine), is not the one it was saved with (load_solution(path, model=...) takes the model)")
            else:
                cause = (f"its URDF {problem.model.urdf} changed since it was saved, meta 'problem' was "
                         "edited, or the model was built with another SagittalSpec (load_solution(path, model=...) "
                         "takes it)")
            raise TrajectoryFileError(
                f"{path}: the file's problem no longer matches the one it was saved with (fingerprint "
                f"{expected}, saved {_shown(fingerprint)}): {cause}")
        if "model_numbers" in meta:  # files written before 2026-12-22 lack them
            _check_model_numbers(path, _entry(path, meta, "model_numbers", dict), problem.model, model is None)
        keys = [*_shapes(problem.N), *duals]
        for key in keys:
            _check_array(path, key, *_header(path, archive, key), problem.N)
        arrays = {key: _read(path, archive, key) for key in keys}
    for key, array in arrays.items():
        _check_finite(path, key, array)
    if np.abs(arrays["t"] - problem.times).max() > 1e-9:
        raise TrajectoryFileError(f"{path}: 't' is not the problem's node times (0 to {problem.horizon:g} s "
                                  f"in steps of {problem.dt:g} s)")
    return Solution(
        problem=problem, xs=arrays["x"], us=arrays["u"], q=arrays["q"], v=arrays["v"],
        **_report_fields(path, meta),
        duals=tuple(arrays[key] for key in duals) or None,
    )


def _check_model_numbers(path: Path, saved: dict, model: PlanarModel, rebuilt: bool) -> None:
    """Refuse a model whose dynamics' numbers (``PlanarModel.dynamics_numbers``) are not those saved (to 1e-9)."""
    numbers = model.dynamics_numbers()
    where = ("the model rebuilt from its URDF, variant and armature" if rebuilt else "the model given")
    for name, values in numbers.items():
        stored = saved.get(name)
        try:
            garbled = not (isinstance(stored, list) and len(stored) == len(values) and all(
                v is None or (is_json_number(v) and math.isfinite(float(v))) for v in stored))
        except OverflowError:  # an integer beyond float
            garbled = True
        if garbled:
            raise TrajectoryFileError(f"{path}: meta 'model_numbers' lacks or garbles '{name}' of {where}")
        finite = np.isfinite(values)  # strict JSON holds an infinite limit as null
        if not (all((v is None) == (not f) for v, f in zip(stored, finite, strict=True))
                and np.allclose(np.array(stored, dtype=float)[finite], np.array(values)[finite],
                                rtol=1e-9, atol=1e-12)):
            raise TrajectoryFileError(
                f"{path}: {where} is not the one the file was saved with ('{name}' differs): it was built with "
                "another SagittalSpec or edited, or this package builds it otherwise now; "
                "load_solution(path, model=...) takes the model it was saved with")
    if set(saved) != set(numbers):
        raise TrajectoryFileError(f"{path}: meta 'model_numbers' holds other entries than {where}: "
                                  f"{', '.join(sorted(set(saved) ^ set(numbers)))}")


def _shapes(N: int) -> dict[str, tuple[int, ...]]:
    """The shapes of a file's trajectory arrays, for a problem of N intervals."""
    return {"t": (N + 1,), "q": (N + 1, 7), "v": (N + 1, 7), "x": (N + 1, 10), "u": (N, 4)}


def _check_array(where: str | Path, key: str, dtype: np.dtype, shape: tuple[int, ...], N: int) -> None:
    """Refuse an array ``key`` that is not real floating point, or not of its shape for N intervals.

    The trajectory's arrays have the shapes of ``_shapes``; a multiplier array may hold at most
    ``_MOST_DUALS_PER_NODE`` numbers a node. ``where`` starts the message: the file, and for
    ``save_solution`` that it was not written.
    """
    if dtype.kind != "f":
        raise TrajectoryFileError(f"{where}: '{key}' has dtype {dtype}, expected real floating point")
    expected = _shapes(N).get(key)
    if expected is not None and shape != expected:
        raise TrajectoryFileError(f"{where}: '{key}' has shape {shape}, expected {expected}")
    most = _MOST_DUALS_PER_NODE * (N + 1)
    if expected is None and math.prod(shape) > most:
        raise TrajectoryFileError(f"{where}: '{key}' has shape {shape}, more than {most} multipliers "
                                  f"({_MOST_DUALS_PER_NODE} a node)")


def _check_finite(where: str | Path, key: str, array: np.ndarray) -> None:
    """Refuse an array ``key`` that holds NaN or an infinity (``where`` as in ``_check_array``)."""
    if not np.all(np.isfinite(array)):
        raise TrajectoryFileError(f"{where}: '{key}' holds non-finite values")


def _report_fields(path: str | Path, meta: dict) -> dict[str, Any]:
    """The solver's report in meta as ``Solution`` fields (cost, status, converged, ..., stats).

    Raises:
        TrajectoryFileError: a field is missing or of the wrong type, ``optimal`` is not
            ``solver.converged``, or ``solver.iterations`` is negative.
    """
    solver = _entry(path, meta, "solver", dict)
    converged = _entry(path, solver, "solver.converged", bool)
    optimal = _entry(path, meta, "optimal", bool)
    if optimal != converged:
        raise TrajectoryFileError(f"{path}: meta 'optimal' is {_shown(optimal)}, but 'solver.converged' "
                                  f"{_shown(converged)}")
    iterations = _entry(path, solver, "solver.iterations", int)
    check_count(f"{path}: meta 'solver.iterations'", iterations, error=TrajectoryFileError)
    closest_links = _entry(path, solver, "solver.closest_links", list, ["", ""])
    if len(closest_links) != 2 or not all(isinstance(link, str) for link in closest_links):
        raise TrajectoryFileError(f"{path}: meta 'solver.closest_links' is {_shown(closest_links)}, "
                                  "expected two link names")
    return {
        "cost": _number(path, solver, "solver.cost"),
        "status": _entry(path, solver, "solver.status", str),
        "converged": converged,
        "iterations": iterations,
        "solve_time": _number(path, solver, "solver.solve_time_s"),
        "solver": _entry(path, solver, "solver.solver", str),
        "max_constraint_violation": _number(path, solver, "solver.max_constraint_violation"),
        "resimulation_gap_deg": _number(path, solver, "solver.resimulation_gap_deg"),
        "angular_momentum_drift": _number(path, solver, "solver.angular_momentum_drift"),
        "min_link_distance": _number(path, solver, "solver.min_link_distance_m", None),
        "closest_links": tuple(closest_links),
        "stats": _entry(path, solver, "solver.stats", dict, {}),
    }


@contextmanager
def _reading(path: Path) -> Iterator[None]:
    """Turn the errors of reading the archive ``path`` into one-line ``TrajectoryFileError``."""
    try:
        yield
    except OSError as exc:
        raise TrajectoryFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (ValueError, EOFError, zipfile.BadZipFile, zlib.error, NotImplementedError, RuntimeError) as exc:
        # zipfile: RuntimeError for an encrypted member, NotImplementedError for an unknown compression
        raise TrajectoryFileError(f"{path}: not a cheetah_ocp trajectory file ({exc})") from None


@contextmanager
def _archive(path: Path) -> Iterator[tuple[zipfile.ZipFile, list[str]]]:
    """The npz (zip) archive ``path``, open, and the keys of its multipliers ``duals_0``, ``duals_1``, ...

    Raises:
        TrajectoryFileError: the file is missing, a directory, unreadable, not an npz
            (zip) archive, or lacks one of the arrays ``_KEYS`` or of the multipliers
            (numbered from 0).
    """
    with _reading(path):
        if not path.is_file():  # raises OSError for a name too long
            kind = "is a directory" if path.is_dir() else "not a regular file" if path.exists() else "file not found"
            raise TrajectoryFileError(f"{path}: {kind}")
        try:
            archive = zipfile.ZipFile(path)
        except zipfile.BadZipFile:
            raise TrajectoryFileError(f"{path}: not a cheetah_ocp trajectory file (not an npz/zip archive)") from None
    with archive:
        keys = [name.removesuffix(".npy") for name in archive.namelist() if name.endswith(".npy")]
        missing = [key for key in _KEYS if key not in keys]
        if missing:
            raise TrajectoryFileError(f"{path}: not a cheetah_ocp trajectory file (lacks {', '.join(missing)})")
        duals = [key for key in keys if key.startswith(_DUALS)]
        numbered = [f"{_DUALS}{i}" for i in range(len(duals))]
        if sorted(duals) != sorted(numbered):
            raise TrajectoryFileError(f"{path}: multipliers {', '.join(sorted(duals))}, expected "
                                      f"{_DUALS}0 to {_DUALS}{len(duals) - 1}")
        yield archive, numbered


def _header(path: Path, archive: zipfile.ZipFile, key: str) -> tuple[np.dtype, tuple[int, ...]]:
    """The dtype and shape of the array ``key`` of ``archive``, from its ``.npy`` header alone.

    Raises:
        TrajectoryFileError: the header is malformed, or announces more data than its member holds.
    """
    name = f"{key}.npy"
    with _reading(path), archive.open(name) as member:
        version = np.lib.format.read_magic(member)
        read = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
        if version not in read:
            raise TrajectoryFileError(f"{path}: '{key}' is of .npy format version {version}, expected (1, 0) or (2, 0)")
        shape, _, dtype = read[version](member)
        held = archive.getinfo(name).file_size - member.tell()
    announced = math.prod(shape) * dtype.itemsize
    if announced > held:
        raise TrajectoryFileError(f"{path}: not a cheetah_ocp trajectory file ('{key}' announces {announced} bytes, "
                                  f"its member holds {held})")
    return dtype, shape


def _read(path: Path, archive: zipfile.ZipFile, key: str) -> np.ndarray:
    """The array ``key`` of ``archive`` (its header checked by ``_header``)."""
    with _reading(path), archive.open(f"{key}.npy") as member:
        return np.lib.format.read_array(member, allow_pickle=False)


#: Most characters a file's meta may hold: a multi-start's is some 6000.
_META_LIMIT = 1_000_000


def _read_meta(path: Path, archive: zipfile.ZipFile) -> dict:
    """The JSON object held by the ``meta`` array of ``path``.

    Raises:
        TrajectoryFileError: ``meta`` is not a string, longer than ``_META_LIMIT``, not
            JSON, or not a JSON object.
    """
    dtype, shape = _header(path, archive, "meta")
    if dtype.kind != "U" or shape != ():
        raise TrajectoryFileError(f"{path}: 'meta' has dtype {dtype} and shape {shape}, expected a JSON string")
    if dtype.itemsize // 4 > _META_LIMIT:  # read from a few compressed bytes, it would fill the memory
        raise TrajectoryFileError(f"{path}: 'meta' announces {dtype.itemsize // 4} characters, more than the "
                                  f"{_META_LIMIT} a trajectory file's meta may hold")
    try:
        value = json.loads(str(_read(path, archive, "meta")))
    except (ValueError, RecursionError) as exc:  # JSONDecodeError; an integer of over 4300 digits; deep nesting
        raise TrajectoryFileError(f"{path}: malformed meta ({type(exc).__name__}: {exc})") from None
    if not isinstance(value, dict):
        raise TrajectoryFileError(f"{path}: meta is {_shown(value)}, expected an object")
    return value


def _entry(path: str | Path, mapping: dict, name: str, kind: type | tuple[type, ...],
           default: object = _REQUIRED) -> Any:
    """The field ``name`` of meta (dotted, e.g. ``solver.cost``; its last part is the key in ``mapping``).

    Args:
        path: the file, for messages (or any prefix of them).
        mapping: the JSON object holding the field.
        name: the field's dotted name.
        kind: a key of ``_KIND_NAMES``; true and false are no integers or numbers.
        default: the value of a missing field; ``_REQUIRED``: the field must be present.

    Raises:
        TrajectoryFileError: the field is missing (and required) or not of ``kind``.
    """
    key = name.rpartition(".")[2]
    if key not in mapping:
        if default is _REQUIRED:
            raise TrajectoryFileError(f"{path}: meta lacks '{name}'")
        return default
    value = mapping[key]
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise TrajectoryFileError(f"{path}: meta '{name}' is {_shown(value)}, expected {_KIND_NAMES[kind]}")
    return value


def _number(path: str | Path, mapping: dict, name: str, default: object = _REQUIRED) -> float:
    """The number field ``name`` of meta (see ``_entry``), NaN where it is null."""
    value = _entry(path, mapping, name, _NUMBER, default)
    try:
        return float("nan") if value is None else float(value)
    except OverflowError:
        raise TrajectoryFileError(f"{path}: meta '{name}' is {_shown(value)}, too large for a float") from None


def _shown(value: object) -> str:
    """A JSON value as a short one-line excerpt for messages."""
    text = json.dumps(value)
    return text if len(text) <= 40 else f"{text[:37]}..."
