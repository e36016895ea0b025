"""The falling-cat problem: one frozen definition that every solver and consumer takes.

State ``x = [pitch, pitch rate, front hip, front knee, hind hip, hind knee,
and their 4 rates]`` ([rad], [rad/s]), input ``u`` = the 4 pair torques [N m]
(each the sum of the pair's two motors). Cost, as in the paper (eq. 3)::

    dt * sum_k ( |x_k - x_des|^2_Q + |u_k|^2_R ) + |x_N - x_des|^2_Qf

subject to the RK4-discretised dynamics, joint-angle bounds and torque bounds.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from cheetah_ocp.checks import check_choice, check_flags, check_type, checked_array, is_json_number, is_real
from cheetah_ocp.collision import CLEARANCE, COLLISION_FREE_LOWER, COLLISION_FREE_UPPER
from cheetah_ocp.exceptions import ProblemError
from cheetah_ocp.model import PlanarModel, load_planar_model

NX, NU = 10, 4
#: Where the four joint angles sit in the state.
JOINT_ANGLES = slice(2, 6)
#: Where their rates sit.
JOINT_RATES = slice(6, 10)
STATE_NAMES: tuple[str, ...] = (
    "pitch", "pitch_rate",
    "front_hip", "front_knee", "hind_hip", "hind_knee",
    "front_hip_rate", "front_knee_rate", "hind_hip_rate", "hind_knee_rate",
)

#: The paper's standing pose (front hip, front knee, hind hip, hind knee) [rad]; with
#: hip and knee axes along +y it is also this package's joint angles.
STANDING_JOINTS = (0.778, -1.578, 0.778, -1.578)

WeightReading = Literal["uniform_rates", "printed"]
#: Appendix A prints Q = diag(2000 | 0.1 | 20 | 0.1 10 0.1 10), with fewer groups than
#: states. Both readings agree on pitch 2000, pitch rate 0.1, joint angles 20; they
#: differ on the joint-rate weights.
WEIGHT_READINGS: dict[str, tuple[float, float, float, float]] = {
    "uniform_rates": (0.1, 0.1, 0.1, 0.1),
    "printed": (0.1, 10.0, 0.1, 10.0),
}

JointBox = Literal["mechanical", "collision_free", "paper"]
#: Joint-angle boxes [rad]: (lower, upper), each ordered front hip, front knee, hind
#: hip, hind knee, clipped to the model's mechanical range when used.
#: ``mechanical`` (the default) is the URDF's mechanical range, +-2.6 rad; it is not
#: collision-free, so it comes with the self-collision constraint, which keeps every node
#: of the trajectory at least ``CLEARANCE`` from self-collision. ``collision_free`` is
#: derived from the URDF's collision geometry by ``tools/derive_joint_box.py`` and proven
#: free of self-collision (>= 5 mm clearance) in ``tests/test_collision.py``: no
#: constraint needed, but it lands the +-90 deg drops about 19 deg off level. ``paper`` is
#: a paper-like box (hip +-1.5, knee [-2.6, -0.4]), not collision-free either.
JOINT_BOXES: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "mechanical": ((-2.6, -2.6, -2.6, -2.6), (2.6, 2.6, 2.6, 2.6)),
    "collision_free": (COLLISION_FREE_LOWER, COLLISION_FREE_UPPER),
    "paper": ((-1.5, -2.6, -1.5, -2.6), (1.5, -0.4, 1.5, -0.4)),
}
#: Boxes whose every configuration is free of self-collision, proven in the tests.
SELF_COLLISION_FREE_BOXES: tuple[str, ...] = ("collision_free",)
DEFAULT_BOX: JointBox = "mechanical"
#: Largest cost weight a problem takes: 1e5 times the paper's largest; beyond, the cost of a
#: drop overflows the solvers' arithmetic.
MAX_WEIGHT = 1e9
#: Longest horizon a problem takes [s], 20 times the paper's 0.5 s: a free fall of 490 m.
MAX_HORIZON = 10.0
#: Most RK4 intervals a problem may have (horizon / dt), 100 times the default 500
#: (500 000 ran out of memory while Ipopt's NLP was built, on a 24 GiB machine).
MAX_INTERVALS = 50_000
#: Largest initial pitch or joint rate a problem takes [rad/s]: 25 times the hips' 40 rad/s, 160
#: turns a second of the trunk (the command line takes 3600 deg/s, 63 rad/s).
MAX_RATE = 1e3


def _vector(name: str, value: object, size: int) -> np.ndarray:
    """A read-only float vector of ``size`` finite real numbers (``checks.checked_array``), or a ProblemError."""
    array = checked_array(name, value, (size,), ProblemError)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Weights:
    """Cost weights: diagonals of Q (10), R (4) and Qf (10), non-negative.

    Units: Q and Qf weigh [rad]^2 and [rad/s]^2, R weighs [N m]^2; the running
    cost is integrated over time ([s]).
    """

    Q: np.ndarray
    R: np.ndarray
    Qf: np.ndarray

    def __post_init__(self) -> None:
        for name, size in (("Q", NX), ("R", NU), ("Qf", NX)):
            array = _vector(f"weights.{name}", getattr(self, name), size)
            if np.any(array < 0) or np.any(array > MAX_WEIGHT):
                raise ProblemError(f"weights.{name} must be in [0, {MAX_WEIGHT:g}], got {array.tolist()}")
            object.__setattr__(self, name, array)

    @classmethod
    def paper(cls, reading: WeightReading = "uniform_rates") -> Weights:
        """The paper's weights (Appendix A) in one of the two readings of its Q.

        ``uniform_rates`` (every joint-rate weight 0.1) lands the ±90 deg drops within
        a few degrees; ``printed`` (joint-rate weights 0.1, 10, 0.1, 10) leaves more.
        """
        if not isinstance(reading, str) or reading not in WEIGHT_READINGS:
            raise ProblemError(f"unknown weight reading {reading!r} (expected one of: "
                               f"{', '.join(WEIGHT_READINGS)})")
        rates = WEIGHT_READINGS[reading]
        return cls(
            Q=np.array([2000.0, 0.1, 20.0, 20.0, 20.0, 20.0, *rates]),
            R=np.ones(NU),
            Qf=np.array([7000.0, 0.1, 3000.0, 3000.0, 3000.0, 3000.0, 0.1, 0.1, 0.1, 0.1]),
        )


@dataclass(frozen=True, eq=False)
class Limits:
    """Joint-angle bounds [rad], pair-torque bounds [N m], joint speed bounds and the self-collision constraint.

    Attributes:
        joint_lower, joint_upper: joint-angle bounds, each (4,) [rad].
        torque: pair-torque bounds (4,) [N m].
        self_collision_clearance: when set, every node of the trajectory keeps at least
            this distance between non-adjacent links [m], through the smooth lower bounds
            of ``collision_constraints``; None leaves self-collision to the joint box.
        joint_speed: when set, bounds (4,) [rad/s] on the joint rates' magnitudes at every
            node (``for_model(..., speed_limits=True)``: the URDF's, hip 40 and knee 26
            rad/s); None (the paper's problem) bounds no speed. Every solver takes it.
    """

    joint_lower: np.ndarray
    joint_upper: np.ndarray
    torque: np.ndarray
    self_collision_clearance: float | None = None
    joint_speed: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("joint_lower", "joint_upper", "torque"):
            object.__setattr__(self, name, _vector(f"limits.{name}", getattr(self, name), NU))
        if np.any(self.joint_lower >= self.joint_upper):
            raise ProblemError("limits.joint_lower must be below limits.joint_upper")
        if np.any(self.torque <= 0):
            raise ProblemError(f"limits.torque must be positive, got {self.torque.tolist()}")
        clearance = self.self_collision_clearance
        if clearance is not None and not (is_real(clearance) and 0.0 <= clearance < 0.1):
            raise ProblemError(f"limits.self_collision_clearance must be None or in [0, 0.1) m, got {clearance!r}")
        if clearance is not None:  # an int or a numpy scalar would hash and serialise otherwise than its float
            object.__setattr__(self, "self_collision_clearance", float(clearance))
        if self.joint_speed is not None:
            object.__setattr__(self, "joint_speed", _vector("limits.joint_speed", self.joint_speed, NU))
            if np.any(self.joint_speed <= 0):
                raise ProblemError(f"limits.joint_speed must be positive, got {self.joint_speed.tolist()}")

    @classmethod
    def for_model(cls, model: PlanarModel, box: JointBox = DEFAULT_BOX, speed_limits: bool = False) -> Limits:
        """Limits of a named joint box and the model's pair torque bounds, and with ``speed_limits`` its speeds.

        The box is clipped to the model's mechanical range; pair torque bounds are
        twice the per-motor bound [N m]. Boxes that are not free of self-collision on
        their own (see ``JOINT_BOXES``) come with the self-collision constraint at
        ``CLEARANCE``. ``speed_limits`` bounds the joint rates by the model's joint speed
        limits (``PlanarModel.velocity_limit``, the URDF's) [rad/s].
        """
        check_type("model", model, PlanarModel, ProblemError)
        check_choice("joint box", box, JointBox, ProblemError)
        check_flags(ProblemError, speed_limits=speed_limits)
        box_lower, box_upper = JOINT_BOXES[box]
        lower = np.maximum(box_lower, model.joint_lower)
        upper = np.minimum(box_upper, model.joint_upper)
        clearance = None if box in SELF_COLLISION_FREE_BOXES else CLEARANCE
        return cls(joint_lower=lower, joint_upper=upper, torque=model.pair_torque_limit,
                   self_collision_clearance=clearance, joint_speed=model.velocity_limit if speed_limits else None)


def standing_state(pitch: float = 0.0, pitch_rate: float = 0.0) -> np.ndarray:
    """Return the state at the standing pose at pitch [rad] and pitch rate [rad/s], two real numbers."""
    for name, value in (("pitch", pitch), ("pitch rate", pitch_rate)):
        if not is_real(value):
            raise ProblemError(f"{name} must be a real number, got {value!r}")
    return np.array([pitch, pitch_rate, *STANDING_JOINTS, 0.0, 0.0, 0.0, 0.0])


def _default_model() -> PlanarModel:
    return load_planar_model("hardware")


@dataclass(frozen=True, eq=False)
class Problem:
    """The falling-cat optimal control problem.

    Attributes:
        model: the sagittal model (variant, URDF, armature).
        horizon: duration T [s], at most ``MAX_HORIZON`` (10 s).
        dt: RK4 step [s]; must divide the horizon, in at most ``MAX_INTERVALS`` steps.
        x0: initial state (10,) [rad, rad/s]; pitch within [-pi, pi], joints in the box, rates
            within ``MAX_RATE``.
        x_des: desired state (10,) [rad, rad/s], the state order of ``STATE_NAMES``.
        weights: cost weights.
        limits: joint and torque bounds.
    """

    model: PlanarModel = field(default_factory=_default_model)
    horizon: float = 0.5
    dt: float = 1e-3
    x0: np.ndarray = field(default_factory=standing_state)
    x_des: np.ndarray = field(default_factory=standing_state)
    weights: Weights = field(default_factory=Weights.paper)
    limits: Limits | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.model, PlanarModel):
            raise ProblemError(f"model must be a PlanarModel, got {type(self.model).__name__}")
        if self.model.n_joints != NU:
            raise ProblemError(f"the falling-cat problem needs 4 sagittal joints, the model has "
                               f"{self.model.n_joints}")
        for name in ("horizon", "dt"):
            value = getattr(self, name)
            if not (is_real(value) and math.isfinite(value) and 0 < value <= MAX_HORIZON):
                raise ProblemError(f"{name} must be a positive number of seconds up to {MAX_HORIZON:g}, got {value!r}")
            object.__setattr__(self, name, float(value))
        steps = self.horizon / self.dt
        if not 0.5 <= steps <= MAX_INTERVALS + 0.5:
            raise ProblemError(f"horizon / dt = {steps:.3g} intervals; from 1 to {MAX_INTERVALS} are supported")
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise ProblemError(f"dt = {self.dt} s does not divide the horizon {self.horizon} s")
        object.__setattr__(self, "x0", _vector("x0", self.x0, NX))
        object.__setattr__(self, "x_des", _vector("x_des", self.x_des, NX))
        if self.limits is None:
            object.__setattr__(self, "limits", Limits.for_model(self.model))
        if not isinstance(self.limits, Limits):
            raise ProblemError(f"limits must be a Limits or None, got {type(self.limits).__name__}")
        self._check_limits_within_the_model()
        if not isinstance(self.weights, Weights):
            raise ProblemError(f"weights must be a Weights, got {type(self.weights).__name__}")
        if abs(self.x0[0]) > math.pi:
            raise ProblemError(f"initial pitch {self.x0[0]:.4g} rad is outside [-pi, pi]")
        rates = np.r_[1, np.arange(self.nx)[JOINT_RATES]]  # the pitch rate and the joint rates
        fastest = int(rates[np.argmax(np.abs(self.x0[rates]))])
        if abs(self.x0[fastest]) > MAX_RATE:
            raise ProblemError(f"initial {STATE_NAMES[fastest]} {self.x0[fastest]:.4g} rad/s is outside "
                               f"+-{MAX_RATE:g} rad/s")
        joints = self.x0[JOINT_ANGLES]
        outside = (joints < self.limits.joint_lower - 1e-12) | (joints > self.limits.joint_upper + 1e-12)
        if np.any(outside):
            names = [STATE_NAMES[2 + i] for i in np.flatnonzero(outside)]
            raise ProblemError(f"initial joint angles outside the joint limits: {', '.join(names)}")
        if abs(self.x_des[0]) > math.pi or np.abs(self.x_des[rates]).max() > MAX_RATE:
            raise ProblemError(f"desired state x_des must have its pitch in [-pi, pi] and its rates within "
                               f"+-{MAX_RATE:g} rad/s, got {np.round(self.x_des, 4).tolist()}")
        desired = self.x_des[JOINT_ANGLES]
        if np.any(desired < self.model.joint_lower) or np.any(desired > self.model.joint_upper):
            raise ProblemError(f"desired joint angles {np.round(desired, 4).tolist()} rad are outside the model's "
                               f"joint range")
        if self.limits.joint_speed is not None:
            fast = np.flatnonzero(np.abs(self.x0[JOINT_RATES]) > self.limits.joint_speed + 1e-12)
            if fast.size:
                names = [STATE_NAMES[JOINT_RATES.start + i] for i in fast]
                raise ProblemError(f"initial joint rates beyond the joint speed limits: {', '.join(names)}")

    def _check_limits_within_the_model(self) -> None:
        """Refuse bounds beyond what the model's joints and motors allow (its URDF's): a ProblemError."""
        lim, model = self.limits, self.model
        bounds = [("joint_lower", lim.joint_lower < model.joint_lower, lim.joint_lower, model.joint_lower, "rad"),
                  ("joint_upper", lim.joint_upper > model.joint_upper, lim.joint_upper, model.joint_upper, "rad"),
                  ("torque", lim.torque > model.pair_torque_limit, lim.torque, model.pair_torque_limit, "N m")]
        if lim.joint_speed is not None:
            bounds.append(("joint_speed", lim.joint_speed > model.velocity_limit, lim.joint_speed,
                           model.velocity_limit, "rad/s"))
        for name, past, ours, theirs, unit in bounds:
            if np.any(past):
                raise ProblemError(f"limits.{name} {np.round(ours, 4).tolist()} {unit} is beyond the model's "
                                   f"{np.round(theirs, 4).tolist()} (its URDF's joint range, pair torques and speeds)")

    @property
    def N(self) -> int:
        """Number of RK4 intervals."""
        return round(self.horizon / self.dt)

    @property
    def nx(self) -> int:
        """State dimension (10)."""
        return NX

    @property
    def nu(self) -> int:
        """Input dimension (4)."""
        return NU

    @property
    def times(self) -> np.ndarray:
        """Node times [s], shape (N+1,)."""
        return np.linspace(0.0, self.horizon, self.N + 1)

    def state_bounds(self) -> tuple[slice, np.ndarray, np.ndarray]:
        """The block of the state the bounds act on and its lower and upper bounds [rad, rad/s].

        The joint angles (``JOINT_ANGLES``) and their bounds; with joint speed bounds the
        joint rates too, after them (``JOINT_RATES`` follows ``JOINT_ANGLES``), bounded by
        ``-joint_speed`` and ``joint_speed``.
        """
        lim = self.limits
        if lim.joint_speed is None:
            return JOINT_ANGLES, lim.joint_lower, lim.joint_upper
        return (slice(JOINT_ANGLES.start, JOINT_RATES.stop), np.r_[lim.joint_lower, -lim.joint_speed],
                np.r_[lim.joint_upper, lim.joint_speed])

    def with_initial_state(self, x0: np.ndarray) -> Problem:
        """Return a copy with another initial state."""
        return dataclasses.replace(self, x0=x0)

    def with_initial_pitch(self, pitch: float, pitch_rate: float = 0.0) -> Problem:
        """Return a copy dropped from the standing pose at pitch [rad], pitch rate [rad/s]."""
        return self.with_initial_state(standing_state(pitch, pitch_rate))

    def in_collision_free_box(self) -> Problem | None:
        """The problem without its self-collision constraint, in the joint box free of it.

        The box is ``JOINT_BOXES["collision_free"]`` within the problem's own. The
        solvers' default cold start solves it first and starts from its optimum. None
        when the problem has no such constraint or x0 is outside that box.
        """
        if self.limits.self_collision_clearance is None:
            return None
        lower, upper = (np.asarray(bound) for bound in JOINT_BOXES["collision_free"])
        lower = np.maximum(lower, self.limits.joint_lower)
        upper = np.minimum(upper, self.limits.joint_upper)
        joints = self.x0[JOINT_ANGLES]
        if np.any(lower >= upper) or np.any(joints < lower) or np.any(joints > upper):
            return None
        limits = dataclasses.replace(self.limits, joint_lower=lower, joint_upper=upper,
                                     self_collision_clearance=None)
        return dataclasses.replace(self, limits=limits)

    def cold_start_guess(self) -> tuple[np.ndarray, np.ndarray]:
        """The from-scratch guess of every solver: zero torques and x0 held.

        In free fall gravity does not act on the shape and attitude, so the robot
        dropped at rest stays at x0 without torques: the guess is dynamically
        feasible. (Interpolating the states toward x_des took Ipopt 2-3 times more
        iterations on the +-90 deg drops.)

        Returns:
            States (N+1, 10) [rad, rad/s] and pair torques (N, 4) [N m].
        """
        return np.tile(self.x0, (self.N + 1, 1)), np.zeros((self.N, NU))

    def to_dict(self) -> dict:
        """Every parameter of the problem, as JSON-ready values."""
        return {
            "model": {"variant": self.model.variant, "urdf": str(self.model.urdf),
                      "armature": self.model.armature,
                      "urdf_joints": {name: list(pair) for name, pair in
                                      zip(self.model.joint_names, self.model.urdf_joints, strict=True)}},
            "horizon_s": self.horizon,
            "dt_s": self.dt,
            "integrator": "rk4",
            "x0": self.x0.tolist(),
            "x_des": self.x_des.tolist(),
            "state_names": list(STATE_NAMES),
            "weights": {"Q": self.weights.Q.tolist(), "R": self.weights.R.tolist(),
                        "Qf": self.weights.Qf.tolist()},
            "limits": {"joint_lower_rad": self.limits.joint_lower.tolist(),
                       "joint_upper_rad": self.limits.joint_upper.tolist(),
                       "pair_torque_nm": self.limits.torque.tolist(),
                       "self_collision_clearance_m": self.limits.self_collision_clearance,
                       # only when set: the problems without it keep their fingerprints and files
                       **({} if self.limits.joint_speed is None else
                          {"joint_speed_rad_s": self.limits.joint_speed.tolist()})},
        }

    def fingerprint(self, urdf_path: str | None = None) -> str:
        """Hash of everything but the initial state: solutions of one fingerprint are comparable.

        The model enters by its URDF's content, variant, armature and joint names, not by
        where the URDF lies: the same problem has one fingerprint in every checkout and on
        every machine. ``urdf_path``: the fingerprint as files of format 1 hold it, which
        also hashed the path the URDF was read from (as that file recorded it).
        """
        spec = self.to_dict()
        spec.pop("x0")
        spec["model"] = self._model_spec() if urdf_path is None else {**self._model_spec(), "urdf": urdf_path}
        return _digest(spec)

    def model_fingerprint(self) -> str:
        """Hash of the model alone (variant, the URDF's content, armature): what the dynamics depend on."""
        return _digest(self._model_spec())

    def dynamics_fingerprint(self) -> str:
        """Hash of what the dynamics and their RK4 step are built from: the model and its numbers, dt.

        The model's numbers (``PlanarModel.dynamics_sha256``) hold what ``model_fingerprint``
        does not: another ``SagittalSpec``, an edited Pinocchio model. The key of the compiled
        dynamics, in the process and on disk.
        """
        return _digest({**self._model_spec(), "dynamics_sha256": self.model.dynamics_sha256, "dt": self.dt})

    def stage_fingerprint(self) -> str:
        """Hash of what the stage functions (``ocp_functions``) are built from.

        The dynamics (``dynamics_fingerprint``), the weights, the desired state and the
        self-collision clearance: not the horizon, the joint box, the torque bounds or x0.
        """
        return _digest({"dynamics": self.dynamics_fingerprint(), "x_des": self.x_des.tolist(),
                        "weights": self.to_dict()["weights"],
                        "clearance": self.limits.self_collision_clearance})

    def structure_fingerprint(self) -> str:
        """``fingerprint`` with the model's numbers: what the solvers built for a problem are kept by.

        Not in trajectory files: their ``fingerprint`` leaves the numbers out (a file holds them
        itself, ``model_numbers``), so that it does not change with the way they are computed.
        """
        return _digest({"problem": self.fingerprint(), "dynamics_sha256": self.model.dynamics_sha256})

    def _model_spec(self) -> dict:
        """The model's part of the fingerprints: ``to_dict``'s without the URDF's path, with its content's hash."""
        spec = {key: value for key, value in self.to_dict()["model"].items() if key != "urdf"}
        return {**spec, "urdf_sha256": self.model.urdf_sha256}


def _digest(spec: dict) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]


def _real(spec: dict, key: str) -> float:
    """A number field of a problem description."""
    if not is_json_number(spec[key]):
        raise ProblemError(f"problem description: {key} must be a number, got {spec[key]!r}")
    return float(spec[key])


def _numbers(values: object, key: str) -> np.ndarray:
    """A list-of-numbers field of a problem description."""
    if not isinstance(values, list) or not all(is_json_number(v) for v in values):
        raise ProblemError(f"problem description: {key} must be a list of numbers")
    return np.array(values, dtype=float)


def _object(spec: dict, key: str) -> dict:
    """An object field of a problem description."""
    if not isinstance(spec[key], dict):
        raise ProblemError(f"problem description: {key} must be an object, got {type(spec[key]).__name__}")
    return spec[key]


def problem_from_dict(spec: dict, model: PlanarModel | None = None) -> Problem:
    """Rebuild a problem from ``Problem.to_dict()`` output.

    Args:
        spec: the dict.
        model: the model to use; loaded from the dict's variant and URDF when None.

    Raises:
        ProblemError: a field is missing or invalid: every field it reads is required,
            ``limits.self_collision_clearance_m`` (null: no constraint) and ``model.urdf``
            (a file name) too, but ``limits.joint_speed_rad_s`` (absent: no speed bound).
    """
    try:
        if model is None:
            m = _object(spec, "model")
            if not isinstance(m["armature"], bool):
                raise ProblemError(f"problem description: model.armature must be true or false, got {m['armature']!r}")
            if not isinstance(m["urdf"], str):
                raise ProblemError(f"problem description: model.urdf must be a file name, got {m['urdf']!r}")
            model = load_planar_model(m["variant"], m["urdf"], armature=m["armature"])
        limits = _object(spec, "limits")
        weights = _object(spec, "weights")
        clearance = limits["self_collision_clearance_m"]  # null: no self-collision constraint; required
        return Problem(
            model=model,
            horizon=_real(spec, "horizon_s"),
            dt=_real(spec, "dt_s"),
            x0=_numbers(spec["x0"], "x0"),
            x_des=_numbers(spec["x_des"], "x_des"),
            weights=Weights(Q=_numbers(weights["Q"], "Q"), R=_numbers(weights["R"], "R"),
                            Qf=_numbers(weights["Qf"], "Qf")),
            limits=Limits(joint_lower=_numbers(limits["joint_lower_rad"], "joint_lower_rad"),
                          joint_upper=_numbers(limits["joint_upper_rad"], "joint_upper_rad"),
                          torque=_numbers(limits["pair_torque_nm"], "pair_torque_nm"),
                          self_collision_clearance=None if clearance is None else _real(
                              limits, "self_collision_clearance_m"),
                          joint_speed=(_numbers(limits["joint_speed_rad_s"], "joint_speed_rad_s")
                                       if "joint_speed_rad_s" in limits else None)),
        )
    except (KeyError, TypeError, ValueError, OverflowError) as exc:  # OverflowError: an integer beyond float
        raise ProblemError(f"problem description lacks or garbles field {exc}") from None
