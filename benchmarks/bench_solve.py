"""Cold and warm solve times of the falling-cat problem, Ipopt, FATROP and the Riccati IP, N = 500, dt = 1 ms.

Run: ``python benchmarks/bench_solve.py [--pitches 90 -90] [--repeats 1] [--configs ...]``; with
more than two drops (``--pitches -90 -75 -60 -45 -30 -15 0 15 30 45 60 75 90``) it also prints,
per configuration and start, the median drop's time, the iterations in all and how many
drops meet the issue's targets.
Configurations (``--configs``, all by default): ``ipopt`` is the default problem (the
mechanical joint box with the self-collision constraint), cold from the
collision-free box's optimum (the default start, its time included); ``ipopt-rest``
the same from rest; ``fatrop`` the default problem with FATROP (from rest: the
collision-free box's optimum is Ipopt's); ``ipopt-box`` and ``fatrop-box`` the
collision-free box alone (no constraint); ``ip``, ``ip-rest`` and ``ip-box`` the same
three with the Riccati interior point (``cheetah_ocp.interior_point``, default options);
``ip-every-margin`` the default problem with the IP evaluating every self-collision margin
at every iterate (``screen_distance=None``: the reference of its screening).
Cold: from scratch. Warm: from the solution
of the drop 5 deg away, its states shifted by the change of x0; for Ipopt and the IP
also "warm+duals", with that solution's multipliers (for Ipopt, its warm-start options). The first run
compiles the stage functions (cached). Reference figures measured on this kind of
machine for the same problem, from the project's issue: a straightforward CasADi +
Ipopt implementation 36-44 s cold and 4.5 s warm; Crocoddyl's BoxFDDP 17-23 s cold;
the paper (MATLAB DDP) 45-150 s cold, 1-2 s warm.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from cheetah_ocp.guesses import shifted
from cheetah_ocp.interior_point import InteriorPointOptions
from cheetah_ocp.ocp_functions import horizon_map, ocp_functions
from cheetah_ocp.problem import Limits, Problem
from cheetah_ocp.riccati import Buffered
from cheetah_ocp.shooting import ShootingOptions, shooting_nlp
from cheetah_ocp.solvers import SolverOptions, solve
from cheetah_ocp.trajectory import Solution

#: name -> (backend, joint box, start of the cold solve)
CONFIGS = {
    "ipopt": ("ipopt", "mechanical", "collision_free_box"),
    "ipopt-rest": ("ipopt", "mechanical", "rest"),
    "fatrop": ("fatrop", "mechanical", "rest"),
    "ipopt-box": ("ipopt", "collision_free", "rest"),
    "fatrop-box": ("fatrop", "collision_free", "rest"),
    "ip": ("ip", "mechanical", "collision_free_box"),
    "ip-rest": ("ip", "mechanical", "rest"),
    "ip-box": ("ip", "collision_free", "rest"),
    "ip-every-margin": ("ip", "mechanical", "collision_free_box"),
}
#: The issue's targets on this machine [s]: the median cold solve at +-90 deg, the warm one 5 deg away
TARGETS = {"cold": 2.0, "warm": 0.3}
#: IP options other than the defaults, by configuration
IP_OPTIONS = {"ip-every-margin": {"screen_distance": None}}


def _options(name: str, backend: str, start: str, threads: int) -> SolverOptions:
    """The solver options of a configuration."""
    if backend == "ip":
        return InteriorPointOptions(threads=threads, start=start, **IP_OPTIONS.get(name, {}))
    return ShootingOptions(backend=backend, threads=threads, start=start)


def _timings(stats: dict) -> dict[str, float]:
    """Time per part of a solve [s], the collision-free-box stage's added where recorded (the IP's)."""
    total = dict(stats.get("timings_s", {}))
    for part, seconds in stats.get("start", {}).get("timings_s", {}).items():
        total[part] = total.get(part, 0.0) + seconds
    return total


def machine_speed(problem: Problem, threads: int, calls: int = 200) -> tuple[float, float]:
    """The fastest and the median time [ms] of the compiled RK4 Jacobian over the horizon, on ``threads``.

    A fixed amount of compiled work, measured with the solves: on this shared 2-core machine
    the same code runs 20-50 % slower in a busy hour than in a quiet one, and these figures
    show which kind of hour a table comes from. On one thread they stay near their best
    while the second core is taken by the neighbours (2026-12-22, an afternoon: fastest
    2.58-2.64 ms, median 2.6-3.1 ms, while the solves took 30-70 % longer than at noon); on
    two threads they show it.
    """
    N, nx, nu = problem.N, problem.nx, problem.nu
    jacobian = Buffered(horizon_map(ocp_functions(problem).step_jac, N, threads), [(N, nx), (N, nu)],
                        [(N, nx), (N, nx + nu, nx)])
    xs, us = np.tile(problem.x0, (N, 1)), np.zeros((N, nu))
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        jacobian(xs, us)
        times.append(1e3 * (time.perf_counter() - start))
    return min(times), statistics.median(times)


def _timed(problem: Problem, options: SolverOptions, **kwargs) -> tuple[Solution, float]:
    """A solve and the wall time of the whole call [s] (the solver's time and the Solution's checks)."""
    start = time.perf_counter()
    solution = solve(problem, options, **kwargs)
    return solution, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pitches", type=float, nargs="+", default=[90.0, -90.0], help="drops [deg]")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()

    rows = []
    speeds = [[machine_speed(Problem(), threads) for threads in (1, args.threads)]]
    for name in args.configs:
        backend, box, start_from = CONFIGS[name]
        base = Problem()
        base = Problem(model=base.model, limits=Limits.for_model(base.model, box))
        start = time.perf_counter()
        if backend != "ip":
            shooting_nlp(base, threads=args.threads)
        print(f"{name}: build (compile or load stage functions, assemble NLP): {time.perf_counter() - start:.1f} s")
        options = _options(name, backend, start_from, args.threads)
        for pitch in args.pitches:
            problem = base.with_initial_pitch(np.deg2rad(pitch))
            neighbour = base.with_initial_pitch(np.deg2rad(pitch - np.sign(pitch or 1) * 5.0))
            reference = solve(neighbour, options)  # first: a process's first solve also builds the solver
            colds = [_timed(problem, options) for _ in range(args.repeats)]
            guess = (shifted(problem, reference), reference.us)
            kinds = [("cold", colds), ("warm", [_timed(problem, options, guess=guess) for _ in range(args.repeats)])]
            if backend in ("ipopt", "ip"):  # these also take the neighbour's multipliers
                kinds.append(("warm+duals", [_timed(problem, options, guess=guess, duals=reference.duals)
                                             for _ in range(args.repeats)]))
            for kind, runs in kinds:
                last = runs[-1][0]
                t = statistics.median(r.solve_time for r, _ in runs)
                call = statistics.median(seconds for _, seconds in runs)
                rows.append((name, pitch, kind, last.converged, last.iterations, t, call,
                             t / max(last.iterations, 1), last.cost, np.rad2deg(last.final_pitch),
                             1e3 * last.min_link_distance, _timings(last.stats)))
    speeds.append([machine_speed(Problem(), threads) for threads in (1, args.threads)])
    header = (f"{'config':<16}{'pitch':>7}{'start':>11}{'conv':>6}{'iter':>6}{'time s':>9}{'call s':>8}"
              f"{'ms/iter':>9}{'cost':>11}{'final deg':>10}{'min dist mm':>12}")
    print(header)
    print("-" * len(header))
    for name, pitch, kind, conv, iters, t, call, per, cost, final, dist, _ in rows:
        print(f"{name:<16}{pitch:>7.0f}{kind:>11}{conv!s:>6}{iters:>6}{t:>9.2f}{call:>8.2f}{per * 1e3:>9.1f}"
              f"{cost:>11.3f}{final:>10.2f}{dist:>12.1f}")
    print("time s: the solver's (Solution.solve_time); call s: the whole solve() call, with the Solution's "
          "checks (re-simulation with Pinocchio, angular momentum, coal's distances at every node)")
    if len(args.pitches) > 2:
        print(f"\nover the {len(args.pitches)} drops (the issue's targets: cold <= {TARGETS['cold']} s, "
              f"warm <= {TARGETS['warm']} s):")
        for name in args.configs:
            for kind in ("cold", "warm", "warm+duals"):
                times = [t for config, _, k, _, _, t, *_ in rows if config == name and k == kind]
                if times:
                    target = TARGETS["cold" if kind == "cold" else "warm"]
                    iterations = sum(i for config, _, k, _, i, *_ in rows if config == name and k == kind)
                    print(f"  {name} {kind}: median drop {statistics.median(times):.2f} s, {iterations} iterations "
                          f"in all, <= {target} s at {sum(t <= target for t in times)} of {len(times)}")
    print("\nwhere the time goes (last run of each row, both stages of a cold start) [s]:")
    for config, pitch, kind, *_, timings in rows:
        parts = ", ".join(f"{name} {value:.2f}" for name, value in sorted(timings.items(), key=lambda kv: -kv[1]))
        print(f"  {config} {pitch:+.0f} {kind}: {parts}")
    for when, (one, both) in zip(("before", "after"), speeds, strict=True):
        print(f"machine speed {when} the solves, the compiled RK4 Jacobian of 500 stages: on one thread fastest "
              f"{one[0]:.2f} ms, median {one[1]:.2f} ms; on {args.threads} fastest {both[0]:.2f} ms, median "
              f"{both[1]:.2f} ms")
    print("reference (issue, same machine kind): straightforward CasADi+Ipopt 36-44 s cold, 4.5 s warm; "
          "Crocoddyl BoxFDDP 17-23 s cold; paper 45-150 s cold, 1-2 s warm")


if __name__ == "__main__":
    main()
