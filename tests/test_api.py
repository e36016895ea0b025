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


@pytest.mark.parametrize(("call", "message"), [
    (lambda p: solve_interior_point(p, ShootingOptions()), "must be a InteriorPointOptions, got Shooting"),
    (lambda p: solve_shooting(p, InteriorPointOptions()), "must be a ShootingOptions, got InteriorPoint"),
    (lambda p: solve_ddp(p, InteriorPointOptions()), "options must be a DDPOptions, got InteriorPointOptions"),
    (lambda p: solve_ddp("p"), "problem must be a Problem, got str"),
    (lambda p: solve_interior_point(p, None), "options must be a InteriorPointOptions, got NoneType"),
    (lambda p: solve(p, InteriorPointOptions(), box_start="x"), "box_start must be a BoxStart"),
    (lambda p: solve(p, InteriorPointOptions(), compiled="no"), "compiled must be True or False"),
    (lambda p: InteriorPointOptions(tol=1.0), r"tol must be a number in \(0, 0.01\]"),
    (lambda p: ShootingOptions(tol=1e3), r"tol must be a number in \(0, 0.01\]"),
    (lambda p: DDPOptions(defect_tol=1.0), r"defect_tol must be a number in \(0, 0.01\]"),
    (lambda p: DDPOptions(mu_factor="0.5"), "mu_factor must be a positive finite number"),
    (lambda p: InteriorPointOptions(threads=10**19), "threads must be an integer from 1 to 256"),
    (lambda p: p.with_initial_pitch(np.array([1.0])), "pitch must be a real number"),
    (lambda p: p.with_initial_pitch(True), "pitch must be a real number"),
    (lambda p: Limits.for_model(p.model, ["mechanical"]), "unknown joint box"),
    (lambda p: Limits.for_model(p.model, speed_limits="yes"), "speed_limits must be True or False"),
])
def test_public_entry_points_refuse_what_they_cannot_take(small_problem, call, message):
    """Arguments of another type or out of range get the package's one-line error before any work,
    and no tolerance so loose that an infeasible trajectory would count as converged."""
    with pytest.raises(exceptions.CheetahOcpError, match=message):
        call(small_problem)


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
