"""The package's public surface: its exceptions, and what every solver records whichever way it is called."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest

import cheetah_ocp
from cheetah_ocp import exceptions
from cheetah_ocp.ddp import DDPOptions, solve_ddp
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.interior_point import InteriorPointOptions, solve_interior_point
from cheetah_ocp.problem import Limits, Problem
from cheetah_ocp.shooting import ShootingOptions, solve_shooting
from cheetah_ocp.solvers import solve


def test_error_messages_are_one_line():
    """Line breaks and control characters in what a message quotes (a file name, a key) are escaped."""
    quoted = "a\nb\r\x00c\x1b[31md\u2028e é"
    assert exceptions.one_line(quoted) == "a\\nb\\r\\x00c\\x1b[31md\\u2028e é"
    assert str(exceptions.TrajectoryFileError(f"{quoted}: bad")) == exceptions.one_line(quoted) + ": bad"


def test_every_exception_is_exported():
    classes = {name for name, value in vars(exceptions).items()
               if inspect.isclass(value) and issubclass(value, Exception) and value.__module__ == exceptions.__name__}
    assert classes <= set(cheetah_ocp.__all__)
    for name in classes:
        assert getattr(cheetah_ocp, name) is getattr(exceptions, name)


@pytest.mark.parametrize(("solver", "options"), [
    (solve_shooting, ShootingOptions(max_iter=3)),
    (solve_interior_point, InteriorPointOptions(max_iter=3)),
    (solve_ddp, DDPOptions(max_iter=3)),
], ids=["shooting", "ip", "ddp"])
def test_a_solver_called_by_itself_records_its_options(planar_model, solver, options):
    """As ``solvers.solve`` does: the options reach ``stats`` and so a saved file's meta."""
    problem = Problem(model=planar_model, horizon=0.02, dt=0.002,
                      limits=Limits.for_model(planar_model, "collision_free")).with_initial_pitch(np.deg2rad(30.0))
    direct = solver(problem, options, compiled=False)
    assert direct.stats["options"] == dataclasses.asdict(options)
    assert solve(problem, options, compiled=False).stats["options"] == direct.stats["options"]


@pytest.mark.parametrize("problem", [None, "drop", 30.0])
def test_solve_refuses_what_is_not_a_problem(problem):
    with pytest.raises(SolverError, match="problem must be a Problem"):
        solve(problem, ShootingOptions())
