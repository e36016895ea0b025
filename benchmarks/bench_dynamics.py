"""Cost of the falling-cat dynamics in CasADi: graph sizes and evaluation times.

For the stage functions the solvers use (``ocp_functions``: RK4 step, its
Jacobian w.r.t. (x, u), the exact Hessian of lambda' step, built by the chain rule
through RK4's four stages, ``dynamics.explicit_rk_derivatives``) and, for contrast,
the same Hessian by CasADi's differentiation of RK4 inlined into one SX graph, and
the self-collision bounds with their Jacobian and Hessian (``collision_constraints``):
instruction counts and the median time of one stage inside a serial ``map`` over 500
stages (what a shooting transcription pays), in CasADi's virtual machine (VM) and
compiled to C (``codegen``, cached), next to pinocchio.aba and
pinocchio.computeABADerivatives on the same 7-DoF model, all in one run.

    python benchmarks/bench_dynamics.py [--model hardware|paper] [--no-compile]
"""

from __future__ import annotations

import argparse
import sys
import time

import casadi as ca
import numpy as np
import pinocchio as pin

from cheetah_ocp.codegen import compile_functions
from cheetah_ocp.model import VARIANTS, load_planar_model
from cheetah_ocp.ocp_functions import build_ocp_functions
from cheetah_ocp.problem import Problem

MAP_SIZE = 500  # one 0.5 s horizon at 1 ms


def median_time(call, repeats: int, inner: int = 1) -> float:
    """Median over ``repeats`` of the mean time of ``inner`` calls [s]."""
    call()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(inner):
            call()
        samples.append((time.perf_counter() - start) / inner)
    return float(np.median(samples))


def instructions(fn: ca.Function) -> int:
    """SX instructions of a function, or of the functions an MX graph calls."""
    if fn.is_a("SXFunction"):
        return fn.n_instructions()
    return fn.expand().n_instructions()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", choices=VARIANTS, default="hardware")
    parser.add_argument("--no-compile", action="store_true", help="skip the compiled column")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)

    problem = Problem(model=load_planar_model(args.model))
    fns = build_ocp_functions(problem, compiled=False)
    x, u, lam = ca.SX.sym("x", 10), ca.SX.sym("u", 4), ca.SX.sym("lam", 10)
    inlined = ca.hessian(ca.dot(lam, fns.dynamics.step(x, u, problem.dt)), ca.vertcat(x, u))[0]
    inlined_hess = ca.Function("inlined_step_hess", [x, u, lam], [inlined])
    functions = {
        "f": fns.dynamics.f,
        "step": fns.step,
        "step Jacobian": fns.step_jac,
        "step Hessian": fns.step_hess,
        "inlined SX Hessian": inlined_hess,
        "collision bounds": fns.collision_graph,
        "collision Jacobian": fns.collision_jac,
        "collision Hessian": fns.collision_hess,
    }
    compiled = {}
    compile_time = None
    if not args.no_compile:
        start = time.perf_counter()
        names = ["f", "step", "step Jacobian", "step Hessian", "collision bounds", "collision Jacobian",
                 "collision Hessian"]
        compiled = dict(zip(names, compile_functions([functions[n] for n in names], "bench_dynamics"),
                            strict=True))
        compile_time = time.perf_counter() - start

    rng = np.random.default_rng(0)
    print(f"model: {problem.model.model.name} ({args.model}); casadi {ca.__version__}, pinocchio "
          f"{pin.__version__}, python {sys.version.split()[0]}")
    print(f"per stage, inside a serial map over {MAP_SIZE} stages [us]; compile (or cache load) "
          f"{compile_time:.1f} s" if compile_time is not None else "compiled column skipped")
    header = f"{'function':<20}{'SX instr':>10}{'VM':>11}{'compiled C':>12}"
    print(header)
    print("-" * len(header))
    for label, fn in functions.items():
        inputs = [rng.uniform(-1, 1, (fn.size1_in(i), MAP_SIZE)) for i in range(fn.n_in())]
        vm = median_time(lambda fn=fn, a=inputs: fn.map(MAP_SIZE)(*a), args.repeats) / MAP_SIZE
        c = compiled.get(label)
        cc = median_time(lambda c=c, a=inputs: c.map(MAP_SIZE)(*a), args.repeats) / MAP_SIZE if c else None
        c_text = f"{cc * 1e6:12.1f}" if cc is not None else f"{'-':>12}"
        print(f"{label:<20}{instructions(fn):>10}{vm * 1e6:>11.1f}{c_text}")
    model = problem.model.model
    data = model.createData()
    q, v, tau = (rng.uniform(-1.0, 1.0, model.nv) for _ in range(3))
    aba = median_time(lambda: pin.aba(model, data, q, v, tau), args.repeats, 2000)
    aba_d = median_time(lambda: pin.computeABADerivatives(model, data, q, v, tau), args.repeats, 500)
    print(f"{'pinocchio.aba':<41}{aba * 1e6:>10.1f}  (numeric C++, called from Python)")
    print(f"{'pinocchio.computeABADerivatives':<41}{aba_d * 1e6:>10.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
