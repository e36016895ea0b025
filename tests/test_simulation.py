"""The Pinocchio rollout (``cheetah_ocp.simulation.rollout``): torques on the joints only, its inputs checked."""

import numpy as np
import pinocchio as pin
import pytest

from cheetah_ocp.exceptions import ProblemError
from cheetah_ocp.simulation import angular_momentum, full_trajectory, rollout, total_angular_momentum

DT = 1e-3


@pytest.fixture(scope="module")
def start(planar_model):
    """The neutral pose (7,) at rest, and torques on the four joints for 3 steps."""
    m = planar_model.model
    us = np.tile([1.0, -2.0, 3.0, -4.0], (3, 1))
    return pin.neutral(m), np.zeros(m.nv), us


def test_torques_drive_the_joints_not_the_root(planar_model, start):
    """One RK4 step from rest takes the accelerations of the joint torques with the root
    (x, z, pitch) unactuated: v1 = dt * aba(q0, 0, [0, 0, 0, u]) to O(dt^2)."""
    q0, v0, us = start
    m = planar_model.model
    qs, vs = rollout(planar_model, q0, v0, us, DT)
    assert qs.shape == (4, m.nq) and vs.shape == (4, m.nv)
    a0 = pin.aba(m, m.createData(), q0, v0, np.r_[0.0, 0.0, 0.0, us[0]])
    np.testing.assert_allclose(vs[1], DT * a0, rtol=1e-2, atol=1e-9)
    # The same list of numbers (not an array) gives the same rollout.
    np.testing.assert_array_equal(rollout(planar_model, q0.tolist(), v0.tolist(), us.tolist(), DT)[0], qs)


@pytest.mark.parametrize(("change", "message"), [
    ({"us": np.zeros((3, 3))}, r"us must have shape \(N, 4\), got \(3, 3\)"),  # torques shifted onto other joints
    ({"us": np.zeros((3, 7))}, r"us must have shape \(N, 4\), got \(3, 7\)"),  # torque on the unactuated root
    ({"us": np.zeros(4)}, r"us must have shape \(N, 4\), got \(4,\)"),
    ({"us": np.full((3, 4), "1")}, "us must be real numbers, got dtype <U1"),
    ({"us": np.full((3, 4), np.nan)}, "us must be finite, got 12 non-finite values"),
    ({"q0": np.zeros(6)}, r"q0 must have shape \(7,\), got \(6,\)"),
    ({"v0": np.zeros(10)}, r"v0 must have shape \(7,\), got \(10,\)"),
    ({"v0": [[0.0], [0.0, 1.0]]}, r"v0 must be an array of shape \(7,\), got nested sequences of unequal lengths"),
    ({"dt": 0.0}, "dt must be a positive finite number, got 0.0"),
    ({"dt": "0.001"}, "dt must be a positive finite number"),
])
def test_malformed_inputs_are_refused_in_one_line(planar_model, start, change, message):
    q0, v0, us = start
    args = {"q0": q0, "v0": v0, "us": us, "dt": DT, **change}
    with pytest.raises(ProblemError, match=message) as refused:
        rollout(planar_model, **args)
    assert "\n" not in str(refused.value)


def test_malformed_trajectories_are_refused_in_one_line(planar_model):
    """The lifting to full coordinates and the momenta take arrays of the shapes they document only."""
    xs, t = np.zeros((5, 10)), np.linspace(0.0, 0.004, 5)
    qs, vs = full_trajectory(planar_model, xs, t)
    for call, message in (
        (lambda: full_trajectory(planar_model, np.zeros((5, 11)), t), r"xs must have shape \(N, 10\), got \(5, 11\)"),
        (lambda: full_trajectory(planar_model, xs, t[:4]), r"t must have shape \(5,\), got \(4,\)"),
        (lambda: full_trajectory(planar_model, [["0"] * 10] * 5, t), "xs must be real numbers, got dtype <U1"),
        (lambda: full_trajectory(planar_model, xs, -t), "t must be times from 0 s"),
        (lambda: total_angular_momentum(planar_model, qs[:, :6], vs), r"qs must have shape \(N, 7\), got \(5, 6\)"),
        (lambda: angular_momentum(planar_model, qs, vs[:3]), r"vs must have shape \(5, 7\), got \(3, 7\)"),
    ):
        with pytest.raises(ProblemError, match=message):
            call()


def test_a_pinocchio_model_is_refused(planar_model, start):
    with pytest.raises(ProblemError, match="model must be a PlanarModel, got Model"):
        rollout(planar_model.model, *start, DT)


def test_the_resimulation_gap_measures_the_discretisation(planar_model):
    """On a coarse grid (dt = 10 ms) the optimum is exact for its own RK4 step, not for the dynamics:
    one RK4 step per interval reproduces it, the re-simulation's substeps find the error of the
    discretisation, as a much finer rollout does."""
    from cheetah_ocp.interior_point import InteriorPointOptions
    from cheetah_ocp.problem import Limits, Problem
    from cheetah_ocp.solvers import solve
    from cheetah_ocp.trajectory import RESIMULATION_SUBSTEPS

    problem = Problem(model=planar_model, horizon=0.1, dt=0.01,
                      limits=Limits.for_model(planar_model, "collision_free")).with_initial_pitch(1.0)
    solution = solve(problem, InteriorPointOptions(), compiled=False)
    assert solution.converged

    def gap(substeps: int) -> float:
        qs, _ = rollout(planar_model, solution.q[0], solution.v[0], solution.us, problem.dt, substeps)
        return float(np.rad2deg(np.abs(qs[:, 2:] - solution.q[:, 2:]).max()))

    assert RESIMULATION_SUBSTEPS > 1
    assert solution.resimulation_gap_deg == pytest.approx(gap(RESIMULATION_SUBSTEPS), rel=1e-12)
    assert gap(1) < 1e-6  # the optimiser's own discretisation
    assert solution.resimulation_gap_deg > 1e3 * gap(1)
    assert solution.resimulation_gap_deg == pytest.approx(gap(32), rel=0.02)  # near the continuous dynamics'


@pytest.mark.parametrize("substeps", [0, -1, 1.5, True])
def test_bad_substeps_are_refused(planar_model, start, substeps):
    q0, v0, us = start
    with pytest.raises(ProblemError, match="substeps must be an integer >= 1"):
        rollout(planar_model, q0, v0, us, DT, substeps)
