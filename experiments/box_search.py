"""Final comparison of the joint-box search for the +-90 deg drops.

The search looked for an axis-aligned joint box, certified free of self-collision
with ``CLEARANCE`` between non-adjacent links, that brings the 0.5 s drops from
+-90 deg pitch closest to level. It found that the front-hind coupling (front shank
and boot reaching back against the hind leg, hind boot against the front thigh
and the trunk underside) ties the front hip and knee upper bounds and the hind hip
lower bound together; trading along that front did not beat the default box, and
widening the outer bounds to the mechanical +-2.6 rad helped only in a box that
misses the clearance (front boot against the trunk at 4.9 mm).

This script evaluates the default box, the paper-like box and the widest certified
variant of the search: final pitch, convergence and iterations at +-90 deg, the
certificate of the box and the smallest clearance along the trajectories.
Run from the repository root: ``python experiments/box_search.py [--table]``.
"""

from __future__ import annotations

import argparse

import numpy as np

from cheetah_ocp.collision import CLEARANCE, COLLISION_FREE_LOWER, COLLISION_FREE_UPPER, SelfCollisionChecker
from cheetah_ocp.problem import Limits, Problem
from cheetah_ocp.shooting import ShootingOptions, solve_shooting

#: Boxes compared, (lower, upper) in (front_hip, front_knee, hind_hip, hind_knee) [rad].
BOXES: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "default": (COLLISION_FREE_LOWER, COLLISION_FREE_UPPER),
    "paper": ((-1.5, -2.6, -1.5, -2.6), (1.5, -0.4, 1.5, -0.4)),
    "wide_certified": ((-2.6, -2.5, 0.45, -2.46), (1.11, -1.1, 2.6, -0.2)),
}


def solve(lower: np.ndarray, upper: np.ndarray, pitch_deg: float):
    """Solve the drop from ``pitch_deg`` with the hardware model in a joint box.

    Args:
        lower: lower joint bounds [rad], shape (4,).
        upper: upper joint bounds [rad], shape (4,).
        pitch_deg: initial pitch [deg].

    Returns:
        The shooting solution of ``cheetah_ocp.shooting.solve_shooting``.
    """
    base = Problem()
    limits = Limits(joint_lower=lower, joint_upper=upper, torque=base.model.pair_torque_limit)
    problem = Problem(limits=limits).with_initial_pitch(np.deg2rad(pitch_deg))
    return solve_shooting(problem, ShootingOptions(threads=1))


def trajectory_clearance(checker: SelfCollisionChecker, joints: np.ndarray, stride: int = 5) -> float:
    """Return the smallest distance between non-adjacent links along a joint trajectory [m].

    Args:
        checker: the self-collision checker.
        joints: joint angles [rad], shape (n, 4).
        stride: check every ``stride``-th sample.
    """
    return min(checker.min_distance(q) for q in joints[::stride])


def main() -> None:
    """Print the comparison table (and, with ``--table``, the landings of the default box)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--table", action="store_true", help="also drop the default box from -90..90 deg")
    args = parser.parse_args()
    checker = SelfCollisionChecker()
    header = (f"{'box':<16}{'certified':>10}{'bound mm':>9}{'pitch':>7}{'conv':>6}{'iter':>6}"
              f"{'final deg':>10}{'traj mm':>9}")
    print(header)
    print("-" * len(header))
    for name, (lo, hi) in BOXES.items():
        lower, upper = np.array(lo), np.array(hi)
        cert = checker.certify_box(lower, upper, CLEARANCE)
        bound = f"{1e3 * cert.lower_bound:.1f}" if cert.free else f"{1e3 * cert.closest_distance:.1f}!"
        for pitch in (90.0, -90.0):
            s = solve(lower, upper, pitch)
            clearance = trajectory_clearance(checker, s.xs[:, 2:6])
            print(f"{name:<16}{cert.free!s:>10}{bound:>9}{pitch:>7.0f}{s.converged!s:>6}{s.iterations:>6}"
                  f"{np.rad2deg(s.final_pitch):>10.2f}{1e3 * clearance:>9.1f}", flush=True)
        if not cert.free:
            print(f"{'':<16}violation: {cert.closest_pair} at {np.round(cert.closest_joints, 3).tolist()}")
    if args.table:
        lower, upper = (np.array(b) for b in BOXES["default"])
        print("\ndefault box landings")
        for pitch in (-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0):
            s = solve(lower, upper, pitch)
            print(f"  {pitch:>5.0f} deg: final {np.rad2deg(s.final_pitch):7.2f} deg, converged {s.converged}, "
                  f"{s.iterations} iterations", flush=True)


if __name__ == "__main__":
    main()
