"""Which optimum of the +90 deg drop a deterministic start reaches (the Riccati interior point).

The default problem has several local optima at +90 deg; the default start (the
collision-free box's optimum) reaches one of cost 1555.6 (+4.46 deg), one random start
of ``multistart.random_starts`` (seed 0) one of 1361.1 (+3.57 deg), whose hind knee bends
forward. This script prints, for the default problem (T = 0.5 s, dt = 1 ms):

1. ``chain``: warm-start continuations in the initial pitch up to +90 deg, each drop
   from the optimum of the one before (states shifted, with its multipliers);
2. ``branch``: the low-cost optimum (from random start 1, seed 0) followed down to 60
   deg the same way, next to the default start's optimum at each pitch;
3. ``rest``: from rest at several initial barrier weights, at +90 and -90 deg.

Run: ``python experiments/start_study.py [--parts chain branch rest]`` (about 1 min).
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from cheetah_ocp.guesses import shifted
from cheetah_ocp.interior_point import InteriorPointOptions
from cheetah_ocp.multistart import random_starts
from cheetah_ocp.problem import Problem
from cheetah_ocp.solvers import solve
from cheetah_ocp.trajectory import Solution

OPTIONS = InteriorPointOptions(threads=2)
#: Pitches [deg] of the continuations up to +90 deg.
CHAINS = ((30.0, 45.0, 60.0, 75.0, 90.0), (60.0, 70.0, 80.0, 90.0))
#: Pitches [deg] the low-cost branch is followed down to.
BRANCH = (85.0, 80.0, 75.0, 70.0, 60.0)
#: Initial barrier weights of the starts from rest.
REST_MU = (1e-3, 1e-2, 1e-1, 1.0, 10.0)


def _drop(pitch_deg: float) -> Problem:
    return Problem().with_initial_pitch(np.deg2rad(pitch_deg))


def _warm(problem: Problem, previous: Solution) -> Solution:
    """Solve from the optimum of another drop: states shifted by the change of x0, its multipliers."""
    return solve(problem, OPTIONS, guess=(shifted(problem, previous), previous.us), duals=previous.duals)


def _row(label: str, pitch: float, solution: Solution) -> str:
    return (f"{label:<28}{pitch:>6.0f}{solution.converged!s:>6}{solution.iterations:>6}{solution.cost:>10.2f}"
            f"{np.rad2deg(solution.final_pitch):>8.2f}{np.max(solution.xs[:, 5]):>9.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", nargs="+", choices=["chain", "branch", "rest"], default=["chain", "branch", "rest"])
    args = parser.parse_args()
    print(f"{'start':<28}{'pitch':>6}{'conv':>6}{'iter':>6}{'cost':>10}{'final':>8}{'max hk':>9}"
          "   (final pitch [deg], largest hind-knee angle [rad])")
    if "chain" in args.parts:
        for pitches in CHAINS:
            solution = solve(_drop(pitches[0]), OPTIONS)
            print(_row(f"chain from {pitches[0]:.0f} (default)", pitches[0], solution))
            for pitch in pitches[1:]:
                solution = _warm(_drop(pitch), solution)
                print(_row(f"chain from {pitches[0]:.0f}", pitch, solution), flush=True)
    if "branch" in args.parts:
        top = _drop(90.0)
        guess = random_starts(top, 1, seed=0)[0]
        solution = solve(top, dataclasses.replace(OPTIONS, mu_warm=OPTIONS.mu_init), guess=guess)
        print(_row("random 1 (seed 0)", 90.0, solution))
        for pitch in BRANCH:
            solution = _warm(_drop(pitch), solution)
            print(_row("branch, followed down", pitch, solution))
            print(_row("default start", pitch, solve(_drop(pitch), OPTIONS)), flush=True)
    if "rest" in args.parts:
        for mu in REST_MU:
            for pitch in (90.0, -90.0):
                solution = solve(_drop(pitch), dataclasses.replace(OPTIONS, start="rest", mu_init=mu))
                print(_row(f"rest, mu_init {mu:g}", pitch, solution), flush=True)


if __name__ == "__main__":
    main()
