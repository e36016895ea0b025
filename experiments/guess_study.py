"""Solves from imperfect guesses, as a network's prediction is, with and without their repair.

A guess is an optimum of the drop (the Riccati interior point's, from its default
start) with errors (``guesses``): ``--family random``, 27 guesses at +90, -90 and 30
deg with smooth random joint-angle errors of about 0.05, 0.2 and 0.5 rad and torque
errors of that relative size; ``--family patterns``, 14 guesses at +90 and 30 deg with
a half-sine joint error of 0.3 rad in seven sign patterns. The joint rates change with
the angles. Large errors bring links into each other: the guess's smallest
self-collision margin (``margin mm``, the bound on the distance less the clearance) is
down to -79 mm. For each guess and each repair (``guesses.repaired``: the nodes whose
margins are below -DEPTH move toward x0 until they are at least MARGIN; ``none`` keeps
every node) this prints the nodes repaired and the solver's status, iterations, time
and cost, next to the optimum's cost. A repair that changes no node shares the solve
from the guess as it is.

Run: ``python experiments/guess_study.py [--solver ip|ipopt] [--family random|patterns]
[--repairs none 0.02:0.01 0.02:0 0.02:x0]`` (the interior point: 1-3 min; Ipopt about 5
times longer).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Iterator

import numpy as np

from cheetah_ocp.guesses import REPAIR_MARGIN, Guess, repaired
from cheetah_ocp.interior_point import InteriorPointOptions
from cheetah_ocp.ocp_functions import ocp_functions
from cheetah_ocp.problem import JOINT_ANGLES, JOINT_RATES, Problem
from cheetah_ocp.shooting import ShootingOptions
from cheetah_ocp.solvers import solve
from cheetah_ocp.trajectory import Solution

#: Drops [deg] of each family.
PITCHES = {"random": (90.0, -90.0, 30.0), "patterns": (90.0, 30.0)}
AMPLITUDES = (0.05, 0.2, 0.5)
GUESSES_PER_AMPLITUDE = 3
#: Signs of the joint errors (front hip, front knee, hind hip, hind knee) of the "patterns" family.
PATTERNS = ((1, 1, -1, -1), (1, -1, -1, 1), (-1, 1, 1, -1), (1, 1, 1, 1), (-1, -1, 1, 1), (0, 1, 0, -1), (0, -1, 0, 1))
PATTERN_AMPLITUDE = 0.3


def perturbed(solution: Solution, dq: np.ndarray, torque_error: np.ndarray | float = 0.0) -> Guess:
    """The solution with joint errors dq (N+1, 4) [rad] (rates to match) and torques times 1 + torque_error."""
    xs = solution.xs.copy()
    xs[:, JOINT_ANGLES] += dq
    xs[:, JOINT_RATES] += np.gradient(dq, solution.problem.dt, axis=0)
    return xs, solution.us * (1 + torque_error)


def guesses(family: str, optimum: Solution, rng: np.random.Generator) -> Iterator[tuple[str, Guess]]:
    """The family's guesses around an optimum, with their labels.

    ``random``: three sine modes per joint with normal weights, of total amplitude about
    0.05, 0.2 and 0.5 rad, and torque errors of that relative size (clipped normal);
    ``patterns``: one half-sine of 0.3 rad over the horizon, in each of ``PATTERNS``'s signs.
    """
    t = np.linspace(0.0, 1.0, optimum.problem.N + 1)[:, None]
    if family == "patterns":
        for signs in PATTERNS:
            yield str(signs), perturbed(optimum, PATTERN_AMPLITUDE * np.sin(np.pi * t) * np.array(signs))
        return
    for amplitude in AMPLITUDES:
        for k in range(GUESSES_PER_AMPLITUDE):
            dq = sum(rng.normal(size=(1, 4)) * np.sin(np.pi * (m + 1) * t) for m in range(3)) * amplitude / 2
            error = amplitude * rng.normal(size=optimum.us.shape).clip(-2, 2)
            yield f"{amplitude:.2f} #{k}", perturbed(optimum, dq, error)


def _repair(text: str) -> tuple[float, float | None] | None:
    """``none``, or ``DEPTH:MARGIN`` [m] (``MARGIN`` ``x0``: all the way to x0)."""
    if text == "none":
        return None
    depth, margin = text.split(":")
    return float(depth), None if margin == "x0" else float(margin)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver", choices=["ip", "ipopt"], default="ip")
    parser.add_argument("--family", choices=["random", "patterns"], default="random")
    parser.add_argument("--repairs", nargs="+", default=["none", f"0.02:{REPAIR_MARGIN}"],
                        help="repairs to compare: none, or DEPTH:MARGIN [m] (guesses.repaired's depth and "
                             f"to_margin; MARGIN x0: all the way to x0); the solvers' default is 0.02:{REPAIR_MARGIN}")
    args = parser.parse_args()
    repairs = [(text, _repair(text)) for text in args.repairs]
    # The study repairs the guesses itself, and solves them as they are then.
    options = (InteriorPointOptions(threads=2) if args.solver == "ip" else ShootingOptions())
    options = dataclasses.replace(options, repair_depth=None)
    rng = np.random.default_rng(0)
    header = f"{'drop':>5}{'guess':>16}{'margin mm':>10}{'optimum':>9}"
    print(header + "".join(f" | {text:<10}{'status':>11}{'iter':>6}{'s':>7}{'cost':>10}" for text, _ in repairs))
    for pitch in PITCHES[args.family]:
        problem = Problem().with_initial_pitch(np.deg2rad(pitch))
        collision = ocp_functions(problem).collision
        optimum = solve(problem, InteriorPointOptions(threads=2))
        for label, (xs, us) in guesses(args.family, optimum, rng):
            margins = np.asarray(collision.map(len(xs))(xs[:, JOINT_ANGLES].T))
            row = f"{pitch:>5.0f}{label:>16}{1e3 * margins.min():>10.1f}{optimum.cost:>9.2f}"
            solved: dict[bytes, Solution] = {}  # by start: repairs that change no node share a solve
            for _, repair in repairs:
                start, count = (xs, 0) if repair is None else repaired(problem, xs, problem.x0, *repair)
                if start.tobytes() not in solved:
                    solved[start.tobytes()] = solve(problem, options, guess=(start, us))
                solution = solved[start.tobytes()]
                status = "converged" if solution.converged else solution.status[:11]
                row += (f" | {count if repair else '-':>5} nodes{status:>11}"
                        f"{solution.iterations:>6}{solution.solve_time:>7.2f}{solution.cost:>10.2f}")
            print(row, flush=True)


if __name__ == "__main__":
    main()
