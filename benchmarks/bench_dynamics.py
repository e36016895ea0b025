"""Cost of the falling-cat dynamics in CasADi: graph sizes and evaluation times.

For f, the RK4 step, its Jacobian w.r.t. (x, u) and the exact Hessian of
lambda^T step w.r.t. (x, u): the number of SX instructions and the median time of
one evaluation in CasADi's virtual machine (VM), called from Python and inside a
serial ``map`` (no Python overhead: what a shooting transcription pays), next to
pinocchio.aba and pinocchio.computeABADerivatives (C++, called from Python) on the
same 7-DoF model, all in one run.

The JIT columns compile each function's generated C with ``gcc -O1`` (what CasADi's
``{"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"]}}`` does) in a
subprocess with a timeout, so that a function whose compile takes longer than
``--jit-timeout`` seconds is skipped instead of blocking the run.

    python benchmarks/bench_dynamics.py [--model hardware|paper] [--no-jit] [--jit-timeout 60]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from cheetah_ocp.dynamics import falling_cat_dynamics
from cheetah_ocp.model import VARIANTS, load_planar_model

MAP_SIZE = 500  # one 0.5 s horizon at 1 ms


def median_time(call, repeats: int, inner: int) -> float:
    """Median over ``repeats`` of the mean time of ``inner`` calls [s]."""
    call()  # warm up
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(inner):
            call()
        samples.append((time.perf_counter() - start) / inner)
    return float(np.median(samples))


def build_functions(planar) -> dict[str, ca.Function]:
    dynamics = falling_cat_dynamics(planar)
    x, u = ca.SX.sym("x", dynamics.nx), ca.SX.sym("u", dynamics.nu)
    lam, dt = ca.SX.sym("lam", dynamics.nx), ca.SX.sym("dt")
    z = ca.vertcat(x, u)
    x_next = dynamics.step(x, u, dt)
    hessian, _ = ca.hessian(ca.dot(lam, x_next), z)
    return {
        "f": ca.Function("f", [x, u], [dynamics.f(x, u)], ["x", "u"], ["xdot"]),
        "step": ca.Function("step", [x, u, dt], [x_next], ["x", "u", "dt"], ["x_next"]),
        "step Jacobian": ca.Function("step_jacobian", [x, u, dt], [ca.jacobian(x_next, z)],
                                     ["x", "u", "dt"], ["jac"]),
        "Hessian lam'step": ca.Function("step_hessian", [x, u, lam, dt], [hessian],
                                        ["x", "u", "lam", "dt"], ["hess"]),
    }


def sample_inputs(fn: ca.Function, rng: np.random.Generator) -> list[ca.DM]:
    """Random inputs in [-1, 1], and dt = 1 ms."""
    return [ca.DM(1e-3) if fn.name_in(i) == "dt" else ca.DM(rng.uniform(-1.0, 1.0, fn.size1_in(i)))
            for i in range(fn.n_in())]


def compile_jit(fn: ca.Function, workdir: Path, timeout: float) -> tuple[ca.Function | None, float]:
    """Generate C for ``fn``, compile it with gcc -O1 within ``timeout`` s and load it."""
    name = fn.name()
    source = workdir / f"{name}.c"
    library = workdir / f"{name}.so"
    start = time.perf_counter()
    generator = ca.CodeGenerator(source.name)
    generator.add(fn)
    generator.generate(str(workdir) + os.sep)
    command = ["gcc", "-O1", "-fPIC", "-shared", str(source), "-o", str(library), "-lm"]
    # A new session, so that a timeout ends gcc's own children (cc1) with it.
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return None, time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"gcc failed on {source}: {err.decode(errors='replace')[:500]}")
    return ca.external(name, str(library)), time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", choices=VARIANTS, default="hardware")
    parser.add_argument("--no-jit", action="store_true", help="skip the compiled columns")
    parser.add_argument("--jit-timeout", type=float, default=60.0, help="compile budget per function [s]")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)

    planar = load_planar_model(args.model)
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    functions = build_functions(planar)
    build_time = time.perf_counter() - start
    jit_ok = not args.no_jit and shutil.which("gcc") is not None

    rows, notes = [], []
    workdir = Path(tempfile.mkdtemp(prefix="bench_dynamics_"))
    try:
        for label, fn in functions.items():
            inputs = sample_inputs(fn, rng)
            mapped = fn.map(MAP_SIZE, "serial")
            map_inputs = [ca.repmat(a, 1, MAP_SIZE) for a in inputs]
            inner = max(1, int(2e4 // max(fn.n_instructions(), 1)))
            row = {
                "label": label,
                "instructions": fn.n_instructions(),
                "vm_call": median_time(lambda fn=fn, a=inputs: fn(*a), args.repeats, 20 * inner),
                "vm_map": median_time(lambda m=mapped, a=map_inputs: m(*a), args.repeats, 1) / MAP_SIZE,
                "jit_call": None, "jit_map": None, "compile": None,
            }
            if jit_ok:
                compiled, seconds = compile_jit(fn, workdir, args.jit_timeout)
                row["compile"] = seconds
                if compiled is None:
                    notes.append(f"{label}: JIT skipped, gcc -O1 took more than {args.jit_timeout:.0f} s")
                else:
                    cmapped = compiled.map(MAP_SIZE, "serial")
                    row["jit_call"] = median_time(lambda c=compiled, a=inputs: c(*a), args.repeats, 20 * inner)
                    row["jit_map"] = median_time(lambda m=cmapped, a=map_inputs: m(*a), args.repeats, 1) / MAP_SIZE
                    np.testing.assert_allclose(np.asarray(compiled(*inputs)), np.asarray(fn(*inputs)),
                                               rtol=1e-9, atol=1e-9)
            rows.append(row)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)

    model = planar.model
    data = model.createData()
    q, v, tau = (rng.uniform(-1.0, 1.0, model.nv) for _ in range(3))
    aba_time = median_time(lambda: pin.aba(model, data, q, v, tau), args.repeats, 2000)
    aba_derivatives_time = median_time(lambda: pin.computeABADerivatives(model, data, q, v, tau), args.repeats, 500)

    def us(value: float | None) -> str:
        return f"{value * 1e6:11.2f}" if value is not None else f"{'-':>11}"

    print(f"model: {model.name} ({planar.variant}), nv = {model.nv}; casadi {ca.__version__}, pinocchio "
          f"{pin.__version__}, python {sys.version.split()[0]}; SX graphs built in {build_time:.2f} s")
    print("times: median of one evaluation [us]; 'map' = inside a serial map over "
          f"{MAP_SIZE} points (no Python overhead)")
    print()
    header = (f"{'function':<18}{'SX instr':>10}{'VM call':>11}{'VM map':>11}"
              f"{'JIT call':>11}{'JIT map':>11}{'compile s':>11}")
    print(header)
    print("-" * len(header))
    for row in rows:
        compile_s = f"{row['compile']:11.1f}" if row["compile"] is not None else f"{'-':>11}"
        print(f"{row['label']:<18}{row['instructions']:>10}{us(row['vm_call'])}{us(row['vm_map'])}"
              f"{us(row['jit_call'])}{us(row['jit_map'])}{compile_s}")
    print()
    print(f"{'pinocchio.aba':<38}{us(aba_time)}  (numeric C++, called from Python, same model)")
    print(f"{'pinocchio.computeABADerivatives':<38}{us(aba_derivatives_time)}")
    if not jit_ok:
        print("JIT columns skipped (--no-jit or no gcc on PATH)")
    print("JIT: generated C compiled with gcc -O1 (as CasADi's jit with compiler 'shell' and flags -O1), "
          f"budget {args.jit_timeout:.0f} s per function")
    for note in notes:
        print(note)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
