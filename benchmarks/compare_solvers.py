"""The Riccati interior point next to Ipopt, cold, on many drops: convergence, iterations, time, optimum.

Run: ``python benchmarks/compare_solvers.py [--set acceptance|beyond] [--solvers ip ipopt]``.
``acceptance`` (default): the seven drops of the acceptance tests (-90 to 90 deg every 30
deg, at rest), default problem. ``beyond``: 24 harder drops: the hardware model in the
mechanical box (with the self-collision constraint), the paper box (with it) and the
collision-free box (without), and the paper model (the paper's point-mass boots, no
armature) in the mechanical box; each from 90, -90, 150 and -170 deg at rest and from 45
deg at 200 deg/s and -45 deg at -200 deg/s. Each solve is cold, with the default start
and each solver's default options but two threads for both, in one process (the first
solve of a problem structure, which builds its solver, is not timed). A solve that
raises is reported in its row, and the run goes on.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from cheetah_ocp.exceptions import SolverError, SolverFailedError
from cheetah_ocp.interior_point import InteriorPointOptions
from cheetah_ocp.model import load_planar_model
from cheetah_ocp.problem import Limits, Problem
from cheetah_ocp.shooting import ShootingOptions
from cheetah_ocp.solvers import SolverOptions, solve

#: name -> options of each solver
SOLVERS: dict[str, SolverOptions] = {"ip": InteriorPointOptions(threads=2), "ipopt": ShootingOptions(threads=2)}

#: (pitch [deg], pitch rate [deg/s]) of the drops beyond the acceptance set
BEYOND_DROPS = ((90.0, 0.0), (-90.0, 0.0), (45.0, 200.0), (-45.0, -200.0), (150.0, 0.0), (-170.0, 0.0))


def _cases(which: str) -> list[tuple[str, str, Problem, float, float]]:
    """(model, box, base problem, pitch [deg], pitch rate [deg/s]) of a set of drops."""
    if which == "acceptance":
        base = Problem()
        return [("hardware", "mechanical", base, pitch, 0.0) for pitch in range(-90, 91, 30)]
    cases = []
    for variant, box in itertools.product(("hardware", "paper"), ("mechanical", "paper", "collision_free")):
        if variant == "paper" and box != "mechanical":
            continue
        model = load_planar_model(variant)
        base = Problem(model=model, limits=Limits.for_model(model, box))
        cases += [(variant, box, base, pitch, rate) for pitch, rate in BEYOND_DROPS]
    return cases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", choices=["acceptance", "beyond"], default="acceptance")
    parser.add_argument("--solvers", nargs="+", choices=list(SOLVERS), default=list(SOLVERS))
    args = parser.parse_args()
    header = f"{'model':<9}{'box':<15}{'pitch':>6}{'rate':>6}" + "".join(
        f"{name + ' status':>16}{'it':>6}{'s':>8}{'cost':>11}{'final':>8}" for name in args.solvers)
    print(header)
    print("-" * len(header))
    built: set[tuple[str, str]] = set()
    totals = {name: [0, 0.0] for name in args.solvers}
    cases = _cases(args.set)
    for variant, box, base, pitch, rate in cases:
        problem = base.with_initial_pitch(np.deg2rad(pitch), np.deg2rad(rate))
        row = f"{variant:<9}{box:<15}{pitch:>6.0f}{rate:>6.0f}"
        for name in args.solvers:
            if (name, base.fingerprint()) not in built:  # build (and compile or load) outside the timing
                solve(base.with_initial_pitch(0.1), SOLVERS[name])
                built.add((name, base.fingerprint()))
            try:
                s = solve(problem, SOLVERS[name])
            except (SolverError, SolverFailedError) as error:
                row += f"{'error':>16}  {error}"
                continue
            totals[name][0] += s.converged
            totals[name][1] += s.solve_time
            row += (f"{s.status[:15]:>16}{s.iterations:>6}{s.solve_time:>8.2f}{s.cost:>11.2f}"
                    f"{np.rad2deg(s.final_pitch):>8.2f}")
        print(row, flush=True)
    for name, (converged, seconds) in totals.items():
        print(f"{name}: converged in {converged} of {len(cases)}, {seconds:.1f} s in all")


if __name__ == "__main__":
    main()
