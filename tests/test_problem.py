import dataclasses
import json
import re

import numpy as np
import pytest

from cheetah_ocp.exceptions import ProblemError
from cheetah_ocp.model import load_planar_model
from cheetah_ocp.ocp_functions import build_ocp_functions
from cheetah_ocp.problem import JOINT_BOXES, STANDING_JOINTS, Limits, Problem, Weights, problem_from_dict


def test_defaults_follow_the_paper(planar_model):
    problem = Problem(model=planar_model)
    assert problem.N == 500 and problem.dt == 1e-3 and problem.horizon == 0.5
    np.testing.assert_allclose(problem.x_des[2:6], STANDING_JOINTS)
    np.testing.assert_allclose(problem.weights.Q, [2000, 0.1, 20, 20, 20, 20, 0.1, 0.1, 0.1, 0.1])
    np.testing.assert_allclose(problem.weights.Qf, [7000, 0.1, 3000, 3000, 3000, 3000, 0.1, 0.1, 0.1, 0.1])
    np.testing.assert_allclose(problem.weights.R, np.ones(4))
    np.testing.assert_allclose(Weights.paper("printed").Q[6:], [0.1, 10, 0.1, 10])
    np.testing.assert_allclose(problem.limits.torque, [36, 52, 36, 52])


def test_named_boxes_contain_the_standing_pose(planar_model):
    for box in JOINT_BOXES:
        limits = Limits.for_model(planar_model, box)
        assert np.all(limits.joint_lower < STANDING_JOINTS) and np.all(np.array(STANDING_JOINTS) < limits.joint_upper)
        assert np.all(limits.joint_lower >= planar_model.joint_lower)
        assert np.all(limits.joint_upper <= planar_model.joint_upper)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"horizon": 0.0}, "horizon must be a positive number of seconds up to 10"),
    ({"horizon": float("nan")}, "horizon must be a positive number of seconds up to 10"),
    ({"dt": -1e-3}, "dt must be a positive number of seconds up to 10"),
    ({"horizon": 10.5, "dt": 0.5}, "horizon must be a positive number of seconds up to 10"),
    ({"dt": 3e-3}, "does not divide the horizon"),
    ({"x0": np.zeros(9)}, r"x0 must have shape \(10,\), got \(9,\)"),
    ({"x0": np.full(10, np.nan)}, "x0 must be finite, got 10 non-finite values"),
    ({"x0": np.array([4.0, 0, *STANDING_JOINTS, 0, 0, 0, 0])}, "outside [-pi, pi]"),
    ({"x0": np.array([0.5, 1e300, *STANDING_JOINTS, 0, 0, 0, 0])},
     "initial pitch_rate 1e.300 rad/s is outside .-1000 rad/s"),
    ({"x0": np.array([0.5, 0, *STANDING_JOINTS, 0, 0, -1001, 0])}, "initial hind_hip_rate -1001 rad/s is outside"),
    ({"x0": np.array([0.0, 0, 2.65, -1.578, 0.778, -1.578, 0, 0, 0, 0])}, "outside the joint limits: front_hip"),
])
def test_invalid_problems_are_refused(planar_model, kwargs, message):
    with pytest.raises(ProblemError, match=message.replace("[", r"\[").replace("]", r"\]")):
        Problem(model=planar_model, **kwargs)


def test_invalid_weights_and_limits():
    with pytest.raises(ProblemError, match=r"weights\.Q must have shape \(10,\), got \(3,\)"):
        Weights(Q=np.ones(3), R=np.ones(4), Qf=np.ones(10))
    with pytest.raises(ProblemError, match=r"weights\.R must be in \[0, 1e\+09\]"):
        Weights(Q=np.ones(10), R=-np.ones(4), Qf=np.ones(10))
    with pytest.raises(ProblemError, match=r"weights\.Q must be in \[0, 1e\+09\]"):  # the cost would overflow
        Weights(Q=np.full(10, 1e300), R=np.ones(4), Qf=np.ones(10))
    with pytest.raises(ProblemError, match="joint_lower must be below"):
        Limits(joint_lower=np.ones(4), joint_upper=np.zeros(4), torque=np.ones(4))
    with pytest.raises(ProblemError, match=r"unknown weight reading \['printed'\]"):
        Weights.paper(["printed"])
    with pytest.raises(ProblemError, match="unknown weight reading 'foo'"):
        Weights.paper("foo")


def test_round_trip_and_fingerprint(planar_model):
    problem = Problem(model=planar_model).with_initial_pitch(0.3)
    again = problem_from_dict(problem.to_dict(), model=planar_model)
    np.testing.assert_array_equal(again.x0, problem.x0)
    assert again.fingerprint() == problem.fingerprint()
    # The fingerprint ignores x0 but not the weights.
    assert problem.with_initial_pitch(-0.5).fingerprint() == problem.fingerprint()
    other = Problem(model=planar_model, weights=Weights.paper("printed"))
    assert other.fingerprint() != problem.fingerprint()


#: ``_edited``'s value that deletes the field.
_MISSING = object()


def _edited(spec, section, key, value):
    """A copy of a problem description with one field (of ``spec[section]``, or of spec for None) changed."""
    spec = json.loads(json.dumps(spec))
    fields = spec[section] if section else spec
    if value is _MISSING:
        del fields[key]
    else:
        fields[key] = value
    return spec


@pytest.mark.parametrize(("section", "key", "value", "message"), [
    (None, "limits", [], "limits must be an object, got list"),
    (None, "limits", "x", "limits must be an object, got str"),
    (None, "weights", 3, "weights must be an object, got int"),
    (None, "model", [], "model must be an object, got list"),
    ("limits", "self_collision_clearance_m", _MISSING, "lacks or garbles field 'self_collision_clearance_m'"),
    ("model", "urdf", None, "model.urdf must be a file name, got None"),
])
def test_malformed_descriptions_are_problem_errors(planar_model, section, key, value, message):
    """Every field that ``to_dict`` writes and ``problem_from_dict`` reads is required, of its type: a
    missing clearance is not read as "no self-collision constraint", nor a null URDF as the packaged one."""
    spec = _edited(Problem(model=planar_model).to_dict(), section, key, value)
    with pytest.raises(ProblemError, match=re.escape(message)):
        problem_from_dict(spec)


def test_model_fingerprint_is_the_models_alone(planar_model):
    """Problems that differ in box, weights or horizon share the model's fingerprint (and so the
    compiled dynamics, ``ocp_functions``); another model variant does not."""
    problem = Problem(model=planar_model, horizon=0.01)
    boxed = Problem(model=planar_model, horizon=0.02, weights=Weights.paper("printed"),
                    limits=Limits.for_model(planar_model, "collision_free"))
    assert boxed.fingerprint() != problem.fingerprint()
    assert boxed.model_fingerprint() == problem.model_fingerprint()
    paper = load_planar_model("paper")
    assert Problem(model=paper, limits=Limits.for_model(paper)).model_fingerprint() != problem.model_fingerprint()
    a, b = build_ocp_functions(problem, compiled=False), build_ocp_functions(boxed, compiled=False)
    assert a.step is b.step and a.dynamics is b.dynamics
    assert a.collision is not None and b.collision is None
    assert build_ocp_functions(Problem(model=planar_model, horizon=0.01, dt=5e-4), compiled=False).step is not a.step


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"x0": np.zeros((2, 5))}, r"x0 must have shape \(10,\), got \(2, 5\)"),
    ({"x0": 0.3}, r"x0 must have shape \(10,\), got \(\)"),
    ({"x0": ["a"] * 10}, "x0 must be real numbers, got dtype <U1"),
    ({"x0": None}, "x0 must be real numbers, got dtype object"),
    ({"horizon": True, "dt": True}, "horizon must be a positive number of seconds up to 10"),
    ({"dt": 1e-300}, "from 1 to 50000 are supported"),
    ({"horizon": 1e300, "dt": 1.0}, "horizon must be a positive number of seconds up to 10"),
    ({"horizon": 10.0, "dt": 1e-4}, "from 1 to 50000 are supported"),
    ({"dt": 1e9}, "dt must be a positive number of seconds up to 10"),
    ({"limits": "x"}, "limits must be a Limits or None, got str"),
    ({"weights": None}, "weights must be a Weights, got NoneType"),
    ({"x_des": np.array([1e300, 0, *STANDING_JOINTS, 0, 0, 0, 0])}, r"x_des must have its pitch in \[-pi, pi\]"),
    ({"x_des": np.array([0, 0, 9.0, *STANDING_JOINTS[1:], 0, 0, 0, 0])}, "desired joint angles"),
])
def test_malformed_fields_get_one_line_errors(planar_model, kwargs, message):
    """Wrong types, shapes and ranges of a problem's fields (also of x_des) are refused in one line."""
    with pytest.raises(ProblemError, match=message):
        Problem(model=planar_model, **kwargs)


def test_numpy_scalars_are_accepted_as_seconds(planar_model):
    problem = Problem(model=planar_model, horizon=np.float32(0.5), dt=np.int64(1) / 1000)
    assert problem.N == 500 and type(problem.horizon) is float


@pytest.mark.parametrize("clearance", [0, np.float32(0.005), np.int64(0)])
def test_a_clearance_of_another_number_type_is_its_float(planar_model, clearance):
    """An int or numpy clearance is stored as the float it is: the same fingerprint, and it round-trips."""
    limits = Limits.for_model(planar_model)
    given = Problem(model=planar_model, limits=dataclasses.replace(limits, self_collision_clearance=clearance))
    as_float = Problem(model=planar_model, limits=dataclasses.replace(
        limits, self_collision_clearance=float(clearance)))
    assert type(given.limits.self_collision_clearance) is float
    assert given.fingerprint() == as_float.fingerprint()
    assert problem_from_dict(given.to_dict()).fingerprint() == given.fingerprint()


@pytest.mark.parametrize("value", [
    ["2000"] * 10,  # strings numpy would parse
    [1 + 0j] * 10,  # complex: numpy would drop the imaginary part with a warning
    [True] * 10,
    [None] * 10,
    [[1.0], 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0],  # ragged
])
def test_vectors_take_real_numbers_only(value):
    with pytest.raises(ProblemError, match=r"weights\.Q must be (real numbers, got dtype|an array of shape \(10,\), "
                                           r"got nested sequences)"):
        Weights(Q=value, R=np.ones(4), Qf=np.ones(10))


def test_an_initial_pitch_given_as_text_is_refused(planar_model):
    with pytest.raises(ProblemError, match=r"pitch must be a real number, got '1\.0'"):
        Problem(model=planar_model).with_initial_pitch("1.0")


@pytest.mark.parametrize(("field", "change", "message"), [
    ("joint_lower", lambda v: v - 0.1, r"limits\.joint_lower \[-2\.7, .* rad is beyond the model's \[-2\.6"),
    ("joint_upper", lambda v: v + 0.1, r"limits\.joint_upper \[2\.7, .* rad is beyond the model's \[2\.6"),
    ("torque", lambda v: 1.5 * v, r"limits\.torque \[54\.0, .* N m is beyond the model's \[36\.0"),
])
def test_limits_beyond_the_models_are_refused(planar_model, field, change, message):
    """The URDF's mechanical joint range and its motors' torques are what the robot can do."""
    mechanical = Limits(planar_model.joint_lower, planar_model.joint_upper, planar_model.pair_torque_limit)
    Problem(model=planar_model, limits=mechanical)  # at the model's own bounds: accepted
    with pytest.raises(ProblemError, match=message):
        Problem(model=planar_model, limits=dataclasses.replace(mechanical, **{field: change(getattr(mechanical,
                                                                                                      field))}))
    faster = Limits.for_model(planar_model, speed_limits=True)
    with pytest.raises(ProblemError, match=r"limits\.joint_speed \[41\.0, .* rad/s is beyond the model's \[40\.0"):
        Problem(model=planar_model, limits=dataclasses.replace(faster, joint_speed=faster.joint_speed + 1.0))
