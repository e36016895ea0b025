"""How the model variant, joint box and weight reading change the landing.

Solves the +-90 deg drops (T = 0.5 s, dt = 1 ms, Ipopt) for every combination of
model variant (hardware, paper), joint box (``problem.JOINT_BOXES``, each with the
self-collision constraint it comes with, and the boxes that need it also without)
and reading of the paper's Q (uniform_rates, printed), and prints the final pitch,
cost, convergence and the smallest distance between links that coal measures along
the motion (negative: the links overlap). Run:
``python experiments/landing_study.py [--pitches 90 -90] [--readings uniform_rates]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools

import numpy as np

from cheetah_ocp.model import VARIANTS, load_planar_model
from cheetah_ocp.problem import JOINT_BOXES, WEIGHT_READINGS, Limits, Problem, Weights
from cheetah_ocp.shooting import ShootingOptions, solve_shooting


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pitches", type=float, nargs="+", default=[90.0, -90.0], help="drops [deg]")
    parser.add_argument("--readings", nargs="+", default=list(WEIGHT_READINGS), help="readings of Q")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), help="model variants")
    args = parser.parse_args()
    header = (f"{'model':<9}{'box':<16}{'collision':<11}{'Q reading':<15}{'pitch':>7}{'conv':>6}{'iter':>6}"
              f"{'cost':>10}{'final deg':>10}{'min dist mm':>12}")
    print(header)
    print("-" * len(header))
    for variant in args.variants:
        model = load_planar_model(variant)
        for box, reading in itertools.product(JOINT_BOXES, args.readings):
            limits = Limits.for_model(model, box)
            variants = [limits] if limits.self_collision_clearance is None else [
                limits, dataclasses.replace(limits, self_collision_clearance=None)]
            for lim in variants:
                base = Problem(model=model, limits=lim, weights=Weights.paper(reading))
                clearance = lim.self_collision_clearance
                constraint = "none" if clearance is None else f"{1e3 * clearance:g} mm"
                for pitch in args.pitches:
                    s = solve_shooting(base.with_initial_pitch(np.deg2rad(pitch)), ShootingOptions(threads=2))
                    print(f"{variant:<9}{box:<16}{constraint:<11}{reading:<15}{pitch:>7.0f}{s.converged!s:>6}"
                          f"{s.iterations:>6}{s.cost:>10.2f}{np.rad2deg(s.final_pitch):>10.2f}"
                          f"{1e3 * s.min_link_distance:>12.1f}", flush=True)


if __name__ == "__main__":
    main()
