"""Plots of a solution: pitch, joints, torques and joint speeds against their limits, momentum, self-collision."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cheetah_ocp.checks import check_type
from cheetah_ocp.collision import collision_checker
from cheetah_ocp.exceptions import OutputFileError
from cheetah_ocp.files import atomic_write, checked_path
from cheetah_ocp.problem import JOINT_ANGLES, JOINT_RATES
from cheetah_ocp.simulation import angular_momentum
from cheetah_ocp.trajectory import Solution

if TYPE_CHECKING:  # matplotlib is imported when a figure is made
    from matplotlib.figure import Figure


def solution_figure(solution: Solution) -> Figure:
    """A matplotlib Figure of six panels against time [s] (degrees, per-motor torques).

    The panels, on a 2 x 3 grid: pitch; joint angles with their bounds; motor torques
    with their bounds [N m]; centroidal angular momentum of trunk, legs and their sum
    [kg m²/s]; the smallest distance between links (coal) with the clearance kept [mm];
    joint speeds [rad/s] with their limits (``Solution.joint_speed_limits``: dashed when
    the problem bounds them, dotted when they are the URDF's, not bounded). A bound is
    drawn in its joint's colour, in gray where joints share it (the front and hind motors'
    torque limits). The first panel's title names the solver, its status and the drop's
    initial pitch and pitch rate [deg, deg/s]. Built without pyplot, so it neither changes
    matplotlib's backend nor stays open; in Jupyter, after ``%matplotlib inline``, a cell
    whose value it is shows it.
    """
    from matplotlib import rcParams
    from matplotlib.figure import Figure

    problem, t = solution.problem, solution.t
    names = problem.model.joint_names
    colors = rcParams["axes.prop_cycle"].by_key()["color"]
    fig = Figure(figsize=(15, 7), layout="tight")
    axes = fig.subplots(2, 3, sharex=True)

    ax = axes[0, 0]
    ax.plot(t, np.rad2deg(solution.xs[:, 0]), color="k")
    ax.axhline(np.rad2deg(problem.x_des[0]), ls=":", color="gray")
    ax.set(ylabel="pitch [deg]", title=f"{solution.solver}: {solution.status}; drop from "
           f"{np.rad2deg(problem.x0[0]):+.1f} deg at {np.rad2deg(problem.x0[1]):+.1f} deg/s")

    ax = axes[0, 1]
    lim = problem.limits
    for i, name in enumerate(names):
        ax.plot(t, np.rad2deg(solution.xs[:, 2 + i]), color=colors[i], label=name)
    _bounds(ax, np.rad2deg(np.stack([lim.joint_lower, lim.joint_upper], axis=1)), names, colors, "--")
    ax.set(ylabel="joint angle [deg]")
    ax.legend(fontsize=8)

    ax = axes[1, 0]
    tau = solution.motor_torques
    for i, name in enumerate(names):
        ax.step(t[:-1], tau[:, i], where="post", color=colors[i], label=name)
    _bounds(ax, np.stack([-lim.torque / 2, lim.torque / 2], axis=1), names, colors, "--")
    ax.set(ylabel="motor torque [N m]")
    ax.legend(fontsize=8)

    ax = axes[1, 1]
    momentum = angular_momentum(problem.model, solution.q, solution.v)
    for key, style, label in (("trunk", "-", "trunk (with the ab/ad links)"), ("legs", "-", "legs"),
                              ("total", "k--", "total")):
        ax.plot(t, momentum[key], style, label=label)
    ax.set(ylabel="angular momentum about COM [kg m²/s]")
    ax.legend(fontsize=8)

    ax = axes[0, 2]
    checker = collision_checker(problem.model.urdf)
    ax.plot(t, [1e3 * checker.min_distance(x[JOINT_ANGLES]) for x in solution.xs], color="k", label="coal")
    clearance = lim.self_collision_clearance
    if clearance is not None:
        ax.axhline(1e3 * clearance, ls="--", color="tab:red", label="clearance kept")
    ax.axhline(0.0, ls=":", color="gray")
    ax.set(ylabel="smallest distance between links [mm]")
    ax.legend(fontsize=8)

    ax = axes[1, 2]
    for i, (name, rate) in enumerate(zip(names, solution.xs[:, JOINT_RATES].T, strict=True)):
        ax.plot(t, rate, color=colors[i], label=name)
    speed = solution.joint_speed_limits()
    _bounds(ax, np.stack([-speed, speed], axis=1), names, colors, "--" if lim.joint_speed is not None else ":")
    ax.set(ylabel="joint speed [rad/s]", title="speed limits: " + ("bounded" if lim.joint_speed is not None
                                                                   else "the URDF's, not bounded"))
    ax.legend(fontsize=8)

    for ax in axes.flat:
        ax.set(xlabel="time [s]")
        ax.tick_params(labelbottom=True)
    return fig


def _bounds(ax: object, bounds: np.ndarray, names: tuple[str, ...], colors: list[str], style: str) -> None:
    """Lines at each joint's bounds (rows of ``bounds``), in its colour; gray and named where joints share one."""
    joints_at: dict[float, list[int]] = {}
    for joint, values in enumerate(bounds):
        for value in values:
            if np.isfinite(value):
                joints_at.setdefault(float(np.round(value, 9)), []).append(joint)
    for value, joints in joints_at.items():
        shared = sorted(set(joints))
        if len(shared) == 1:
            ax.axhline(value, ls=style, lw=0.8, color=colors[shared[0]])
            continue
        ax.axhline(value, ls=style, lw=0.8, color="gray")
        label = "all joints" if len(shared) == len(names) else ", ".join(names[j] for j in shared)
        ax.annotate(label, (0.01, value), xycoords=("axes fraction", "data"), fontsize=7, color="gray",
                    va="bottom")


def plot_solution(solution: Solution, path: str | Path) -> Path:
    """Write ``solution_figure`` of a solution as a PNG, atomically (``files.atomic_write``).

    Raises:
        OutputFileError: the PNG cannot be written at ``path``, or the trajectory is not
            finite (a diverged solve's): nothing is written.
    """
    check_type("solution", solution, Solution, OutputFileError)
    path = checked_path(path, OutputFileError)
    if not (np.all(np.isfinite(solution.xs)) and np.all(np.isfinite(solution.us))):
        raise OutputFileError(f"{path}: not written: the trajectory holds non-finite values")
    fig = solution_figure(solution)
    try:
        atomic_write(path, lambda handle: fig.savefig(handle, format="png", dpi=110))
    except OSError as exc:
        raise OutputFileError(f"{path}: cannot write ({exc.strerror or exc})") from None
    return path
