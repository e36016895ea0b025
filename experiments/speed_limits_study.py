"""What the joint speed limits cost: the drops solved with and without the URDF's speed bounds.

The paper's problem bounds no joint speed, and its optima at large drops swing the hips
past the URDF's 40 rad/s and the knees past 26 rad/s. For each drop (default problem:
mechanical box, self-collision constraint, T = 0.5 s, dt = 1 ms) this solves it with Ipopt
as it is and with ``Limits.for_model(..., speed_limits=True)``, and prints for both the
cost, the final pitch, the largest joint speed over its limit, iterations and time; with
``--mirrored-hind`` also the bounded drop from the default and the mirrored-hind starts
(``solve_multistart``), the lower optimum kept.
Run: ``python experiments/speed_limits_study.py [--pitches -90 -60 -30 0 30 60 90] [--mirrored-hind]``
(Ipopt, 5-15 s a solve).
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from cheetah_ocp.multistart import solve_multistart
from cheetah_ocp.problem import Limits, Problem
from cheetah_ocp.shooting import ShootingOptions
from cheetah_ocp.solvers import solve
from cheetah_ocp.trajectory import Solution


def _row(pitch: float, kind: str, solution: Solution) -> str:
    over = solution.max_joint_speeds() / solution.joint_speed_limits()
    return (f"{pitch:>6.0f}  {kind:<22}{solution.converged!s:>6}{solution.iterations:>6}{solution.solve_time:>8.1f}"
            f"{solution.cost:>11.2f}{np.rad2deg(solution.final_pitch):>+10.2f}{over.max():>12.2f}"
            f"{1e3 * solution.min_link_distance:>9.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pitches", type=float, nargs="+", default=[-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0],
                        help="drops [deg]")
    parser.add_argument("--mirrored-hind", action="store_true",
                        help="also the bounded drop from the default and the mirrored-hind starts")
    args = parser.parse_args()
    options = ShootingOptions(threads=2)
    base = Problem()
    bounded = dataclasses.replace(base, limits=Limits.for_model(base.model, speed_limits=True))
    print(f"{'pitch':>6}  {'problem':<22}{'conv':>6}{'iter':>6}{'time s':>8}{'cost':>11}{'final deg':>10}"
          f"{'speed/limit':>12}{'dist mm':>9}")
    for pitch in args.pitches:
        rows = [("unbounded", solve(base.with_initial_pitch(np.deg2rad(pitch)), options)),
                ("speed limits", solve(bounded.with_initial_pitch(np.deg2rad(pitch)), options))]
        if args.mirrored_hind:
            rows.append(("speed limits, 2 starts", solve_multistart(bounded.with_initial_pitch(np.deg2rad(pitch)),
                                                                    starts=0, options=options, mirrored_hind=True)))
        for kind, solution in rows:
            print(_row(pitch, kind, solution), flush=True)
    print("speed/limit: the largest joint speed over its URDF limit (hip 40, knee 26 rad/s); dist: the smallest "
          "distance between links (coal)")


if __name__ == "__main__":
    main()
