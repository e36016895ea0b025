"""How the model variant, joint box and weight reading change the landing.

Solves the +-90 deg drops (T = 0.5 s, dt = 1 ms, Ipopt) for every combination of
model variant (hardware, paper), joint box (collision_free, paper) and reading of
the paper's Q (uniform_rates, printed) and prints the final pitch, cost and
convergence. Run: ``python experiments/landing_study.py [--pitches 90 -90]``.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from cheetah_ocp.model import VARIANTS, load_planar_model
from cheetah_ocp.problem import JOINT_BOXES, WEIGHT_READINGS, Limits, Problem, Weights
from cheetah_ocp.shooting import ShootingOptions, solve_shooting


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pitches", type=float, nargs="+", default=[90.0, -90.0], help="drops [deg]")
    args = parser.parse_args()
    header = f"{'model':<9}{'box':<16}{'Q reading':<15}{'pitch':>7}{'conv':>6}{'iter':>6}{'cost':>10}{'final deg':>10}"
    print(header)
    print("-" * len(header))
    for variant in VARIANTS:
        model = load_planar_model(variant)
        for box, reading in itertools.product(JOINT_BOXES, WEIGHT_READINGS):
            base = Problem(model=model, limits=Limits.for_model(model, box), weights=Weights.paper(reading))
            for pitch in args.pitches:
                s = solve_shooting(base.with_initial_pitch(np.deg2rad(pitch)), ShootingOptions(threads=2))
                print(f"{variant:<9}{box:<16}{reading:<15}{pitch:>7.0f}{s.converged!s:>6}{s.iterations:>6}"
                      f"{s.cost:>10.2f}{np.rad2deg(s.final_pitch):>10.2f}", flush=True)


if __name__ == "__main__":
    main()
