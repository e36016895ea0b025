"""Shared fixtures: the sagittal models, built once per test session."""

from __future__ import annotations

import pytest

from cheetah_ocp.model import PlanarModel, load_planar_model


@pytest.fixture(scope="session")
def planar_model() -> PlanarModel:
    """The hardware variant: real boots, reflected rotor inertia."""
    return load_planar_model("hardware")


@pytest.fixture(scope="session")
def paper_model() -> PlanarModel:
    """The paper variant: 0.5 kg point-mass boots, no armature."""
    return load_planar_model("paper")


@pytest.fixture(scope="session")
def small_problem(planar_model):
    """A 40 ms drop at 30 deg, dt 1 ms: small enough for the CasADi virtual machine."""
    import numpy as np

    from cheetah_ocp.problem import Problem

    return Problem(model=planar_model, horizon=0.04, dt=1e-3).with_initial_pitch(np.deg2rad(30.0))


@pytest.fixture(scope="session")
def small_functions(small_problem):
    """Stage functions of ``small_problem``, not compiled."""
    from cheetah_ocp.ocp_functions import build_ocp_functions

    return build_ocp_functions(small_problem, compiled=False)


@pytest.fixture(scope="session")
def task_cost():
    """The cost of ``Problem``'s docstring, written out again (a reference for the solvers' costs)."""
    import numpy as np

    def cost(problem, xs, us) -> float:
        w, dx = problem.weights, xs - problem.x_des
        running = problem.dt * (np.sum(w.Q * dx[:-1] ** 2) + np.sum(w.R * us**2))
        return float(running + np.sum(w.Qf * dx[-1] ** 2))

    return cost
