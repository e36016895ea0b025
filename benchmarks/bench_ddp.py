"""Multiple-shooting DDP (iLQR and exact Hessian) next to Ipopt on the falling-cat drops, N = 500, dt = 1 ms.

Run: ``python benchmarks/bench_ddp.py [--pitches -90 0 45 90] [--offset 5] [--no-crocoddyl] [--box collision_free]``.

The joint box is the collision-free one by default (joint limits alone, which
Crocoddyl's reference can express); ``--box mechanical`` adds the self-collision
constraint (Ipopt) and barrier (DDP).

Every solver runs compiled (the first run builds the C libraries, cached
afterwards). Cold: from scratch (the initial state held, zero torques). Warm: from
the same solver's solution of the drop ``--offset`` deg closer to level, its pitch
shifted by the change of x0 (pitch is cyclic: the shifted guess stays dynamically
feasible); Ipopt gets the neighbour's multipliers too. The gap to Ipopt is
``(cost - cost_ipopt) / cost_ipopt`` of the cold solves: the problem has several
local optima, so it can be negative. Crocoddyl's BoxFDDP, when importable, runs
cold on the 7-DoF planar Pinocchio model (state residual weighted by Q, x and z
and their rates weight 0; control cost R; terminal Qf; joint limits by a
quadratic barrier on the state bounds, so they are penalties, not constraints);
its cost column is this package's cost of its trajectory, which DDP then polishes
(warm start) into a solution of this problem.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cheetah_ocp.ddp import DDPOptions, solve_ddp
from cheetah_ocp.guesses import shifted
from cheetah_ocp.ocp_functions import build_ocp_functions, ocp_functions
from cheetah_ocp.problem import JOINT_BOXES, Limits, Problem
from cheetah_ocp.shooting import ShootingOptions, shooting_nlp, solve_shooting

DDP_VARIANTS = {"ddp-ilqr": DDPOptions(), "ddp-exact": DDPOptions(hessian="exact")}
BREAKDOWN = ("derivatives", "backward", "forward", "model")


def crocoddyl_box_fddp(problem: Problem, max_iter: int, barrier_weight: float = 1e8) -> dict | None:
    """Solve the problem with Crocoddyl's BoxFDDP; None when crocoddyl is not importable."""
    try:
        import crocoddyl
    except ImportError:
        return None
    model = problem.model.model
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFloatingBase(state)
    nu = actuation.nu

    def tangent(w10: np.ndarray) -> np.ndarray:  # 10-state entries onto [x, z, pitch, q, vx, vz, pitch rate, qdot]
        return np.r_[0.0, 0.0, w10[0], w10[2:6], 0.0, 0.0, w10[1], w10[6:10]]

    w = problem.weights
    lower, upper = np.full(state.ndx, -1e9), np.full(state.ndx, 1e9)
    lower[3:7], upper[3:7] = problem.limits.joint_lower, problem.limits.joint_upper

    def costs(weights: np.ndarray, running: bool) -> crocoddyl.CostModelSum:
        total = crocoddyl.CostModelSum(state, nu)
        # Crocoddyl's weighted quadratic is r' W r / 2: twice the weights give |r|^2_W.
        total.addCost("state", crocoddyl.CostModelResidual(
            state, crocoddyl.ActivationModelWeightedQuad(2.0 * tangent(weights)),
            crocoddyl.ResidualModelState(state, tangent(problem.x_des), nu)), 1.0)
        if running:
            total.addCost("control", crocoddyl.CostModelResidual(
                state, crocoddyl.ActivationModelWeightedQuad(2.0 * w.R),
                crocoddyl.ResidualModelControl(state, nu)), 1.0)
        total.addCost("joint_limits", crocoddyl.CostModelResidual(
            state, crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(lower, upper)),
            crocoddyl.ResidualModelState(state, np.zeros(state.nx), nu)), barrier_weight)
        return total

    def integrated(weights: np.ndarray, running: bool) -> crocoddyl.IntegratedActionModelRK:
        differential = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs(weights, running))
        return crocoddyl.IntegratedActionModelRK(differential, crocoddyl.RKType.four, problem.dt if running else 0.0)

    running = integrated(w.Q, True)
    running.u_lb, running.u_ub = -problem.limits.torque, problem.limits.torque
    x0 = tangent(problem.x0)
    shooting = crocoddyl.ShootingProblem(x0, [running] * problem.N, integrated(w.Qf, False))
    solver = crocoddyl.SolverBoxFDDP(shooting)
    start = time.perf_counter()
    converged = solver.solve([x0] * (problem.N + 1), [np.zeros(nu)] * problem.N, max_iter, False)
    elapsed = time.perf_counter() - start
    X, us = np.array(solver.xs), np.array(solver.us)
    xs = np.column_stack([X[:, 2], X[:, 9], X[:, 3:7], X[:, 10:14]])
    joints = xs[:, 2:6]
    margin = min((joints - problem.limits.joint_lower).min(), (problem.limits.joint_upper - joints).min())
    return {"converged": bool(converged), "iterations": int(solver.iter), "time": elapsed, "xs": xs, "us": us,
            "cost": ocp_functions(problem).cost(xs, us), "final_pitch": float(xs[-1, 0]), "margin": float(margin)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pitches", type=float, nargs="+", default=[-90.0, 0.0, 45.0, 90.0], help="drops [deg]")
    parser.add_argument("--offset", type=float, default=5.0, help="distance of the warm start's drop [deg]")
    parser.add_argument("--no-crocoddyl", action="store_true", help="skip the Crocoddyl reference")
    parser.add_argument("--crocoddyl-iter", type=int, default=500)
    parser.add_argument("--box", default="collision_free", choices=list(JOINT_BOXES))
    args = parser.parse_args()

    base = Problem()
    base = Problem(model=base.model, limits=Limits.for_model(base.model, args.box))
    start = time.perf_counter()
    functions = build_ocp_functions(base)
    shooting_nlp(base)
    solve_ddp(base, functions=functions, options=DDPOptions(max_iter=0))  # builds the DDP sweeps
    print(f"setup (compile or load the stage functions and the DDP sweeps): {time.perf_counter() - start:.1f} s")

    rows, breakdown = [], []
    for pitch in args.pitches:
        problem = base.with_initial_pitch(np.deg2rad(pitch))
        neighbour = base.with_initial_pitch(np.deg2rad(pitch - np.sign(pitch or 1.0) * args.offset))
        ipopt = solve_shooting(problem)
        source = solve_shooting(neighbour)
        ipopt_warm = solve_shooting(problem, guess=(shifted(problem, source), source.us), duals=source.duals)
        rows.append(("ipopt", pitch, ipopt, ipopt_warm, ipopt.cost))
        for name, options in DDP_VARIANTS.items():
            cold = solve_ddp(problem, options, functions=functions)
            source = solve_ddp(neighbour, options, functions=functions)
            warm = solve_ddp(problem, options, guess=(shifted(problem, source), source.us), functions=functions)
            rows.append((name, pitch, cold, warm, ipopt.cost))
            for kind, solution in (("cold", cold), ("warm", warm)):
                breakdown.append((name, pitch, kind, solution))
        if not args.no_crocoddyl:
            result = crocoddyl_box_fddp(problem, args.crocoddyl_iter)
            if result is None:
                print("crocoddyl is not importable: its reference is skipped (pip install crocoddyl==3.2.1)")
                args.no_crocoddyl = True
            else:
                # DDP from Crocoddyl's trajectory: is its penalty optimum near a better local optimum?
                polished = solve_ddp(problem, guess=(result["xs"], result["us"]), functions=functions)
                result["polished"] = polished
                rows.append(("crocoddyl", pitch, result, None, ipopt.cost))

    header = (f"| {'solver':<10}| {'drop':>5} | {'conv':>5} | {'cold s':>7} | {'iter':>5} | {'ms/iter':>7} | "
              f"{'cost':>10} | {'gap %':>7} | {'final deg':>9} | {'warm s':>7} | {'w.iter':>6} | {'warm cost':>10} |")
    print("\n" + header)
    print("|" + "|".join("-" * (len(cell)) for cell in header.split("|")[1:-1]) + "|")
    for name, pitch, cold, warm, reference in rows:
        if isinstance(cold, dict):  # crocoddyl
            converged, t, iters = cold["converged"], cold["time"], cold["iterations"]
            cost, final = cold["cost"], cold["final_pitch"]
        else:
            converged, t, iters = cold.converged, cold.solve_time, cold.iterations
            cost, final = cold.cost, cold.final_pitch
        gap = f"{100 * (cost - reference) / reference:.2f}" if abs(reference) > 1e-6 else "-"
        warm_cells = (f"{warm.solve_time:>7.2f} | {warm.iterations:>6} | {warm.cost:>10.3f}" if warm is not None
                      else f"{'-':>7} | {'-':>6} | {'-':>10}")
        print(f"| {name:<10}| {pitch:>5.0f} | {converged!s:>5} | {t:>7.2f} | {iters:>5} | "
              f"{1e3 * t / max(iters, 1):>7.1f} | {cost:>10.3f} | {gap:>7} | "
              f"{np.rad2deg(final):>9.2f} | {warm_cells} |")
    for name, pitch, cold, _, _ in rows:
        if name == "crocoddyl":
            polished = cold["polished"]
            print(f"crocoddyl {pitch:+.0f}: smallest joint-limit margin {cold['margin']:.2e} rad (penalty, not bound); "
                  f"ddp-ilqr from its trajectory: cost {polished.cost:.3f}, {polished.iterations} iterations, "
                  f"{polished.solve_time:.2f} s, converged {polished.converged}")

    print("\nwhere DDP's time goes [s] (solve time = these + line-search merit and bookkeeping):")
    for name, pitch, kind, solution in breakdown:
        s = solution.stats
        parts = ", ".join(f"{part} {s['timings_s'][part]:.2f}" for part in BREAKDOWN)
        print(f"  {name} {pitch:+.0f} {kind}: total {solution.solve_time:.2f}; {parts}; "
              f"{s['backward_passes']} backward passes, {s['rollouts']} rollouts, "
              f"{s['gauss_newton_fallbacks']} Gauss-Newton fallbacks; status {solution.status}")
    for name, options in (("ipopt", ShootingOptions()), *DDP_VARIANTS.items()):
        print(f"options {name}: {options}")


if __name__ == "__main__":
    main()
