"""Local optima of the +-90 deg drops: the default start, symmetric and random collision-free starts.

Solves each drop (default problem: mechanical box, self-collision constraint,
T = 0.5 s, dt = 1 ms, Ipopt or ``--solver ip``) from the default start, with
``--symmetric`` from the three ``multistart.symmetric_starts`` (knees folding the other
way), with ``--mirrored-hind`` from ``multistart.mirrored_hind_start`` (the hind knees
folding forwards), and from ``--starts`` random starts (``multistart.random_starts``), and prints each
optimum's cost, final pitch and smallest link distance (coal), then the one
``solve_multistart`` keeps.
Run: ``python experiments/multistart_study.py [--pitches 90 -90] [--starts 4] [--seed 0] [--symmetric]
[--mirrored-hind] [--solver ipopt|ip]``.
"""

from __future__ import annotations

import argparse

import numpy as np

from cheetah_ocp.interior_point import InteriorPointOptions
from cheetah_ocp.multistart import solve_multistart
from cheetah_ocp.problem import Problem
from cheetah_ocp.shooting import ShootingOptions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pitches", type=float, nargs="+", default=[90.0, -90.0], help="drops [deg]")
    parser.add_argument("--starts", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--symmetric", action="store_true", help="also the symmetric starts")
    parser.add_argument("--mirrored-hind", action="store_true", help="also the mirrored-hind start")
    parser.add_argument("--solver", choices=["ipopt", "ip"], default="ipopt")
    args = parser.parse_args()
    options = InteriorPointOptions(threads=2) if args.solver == "ip" else ShootingOptions(threads=2)
    base = Problem()
    print(f"{'pitch':>6}  {'start':<24}{'conv':>6}{'cost':>11}{'final deg':>10}")
    for pitch in args.pitches:
        best = solve_multistart(base.with_initial_pitch(np.deg2rad(pitch)), args.starts, args.seed, options,
                                symmetric=args.symmetric, mirrored_hind=args.mirrored_hind)
        for run in best.stats["starts"]:
            print(f"{pitch:>6.0f}  {run['start']:<24}{run['converged']!s:>6}{run['cost']:>11.2f}"
                  f"{run['final_pitch_deg']:>10.2f}")
        print(f"{pitch:>6.0f}  {'kept':<24}{best.converged!s:>6}{best.cost:>11.2f}"
              f"{np.rad2deg(best.final_pitch):>10.2f}   min dist {1e3 * best.min_link_distance:.1f} mm, "
              f"{best.iterations} iterations, {best.solve_time:.1f} s in all", flush=True)


if __name__ == "__main__":
    main()
