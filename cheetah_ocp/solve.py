"""Solve one drop: ``python -m cheetah_ocp.solve --pitch DEG``.

Angles on the command line are in degrees; the package's API uses radians.
Exit codes: 0 converged, 1 not converged (a written file says so; a file not written, such
as a diverged solve's, whose states are not finite, one line says why; also a solver that
raised, or a standard output that cannot be written, with one line), 2 bad input (one
line, nothing solved or written) or a converged solve's output file that could not be
written (one line), 128 + the signal's number on
SIGTERM (143) or SIGHUP (129) while the output files are written, which leave no temporary
file behind (during the solve, before anything is written, they end the process at once).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import signal
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from cheetah_ocp.ddp import DDPOptions
from cheetah_ocp.exceptions import CheetahOcpError, GuessError, SolverFailedError, TrajectoryFileError, one_line
from cheetah_ocp.files import to_json
from cheetah_ocp.guesses import shifted
from cheetah_ocp.interior_point import InteriorPointOptions
from cheetah_ocp.model import VARIANTS, load_planar_model
from cheetah_ocp.multistart import check_mirrored_hind, check_symmetric_box, solve_multistart
from cheetah_ocp.problem import (
    DEFAULT_BOX,
    JOINT_BOXES,
    MAX_HORIZON,
    SELF_COLLISION_FREE_BOXES,
    Limits,
    Problem,
    standing_state,
)
from cheetah_ocp.shooting import ShootingOptions
from cheetah_ocp.solvers import SolverOptions, solve
from cheetah_ocp.trajectory import Solution, load_solution, save_solution

SOLVERS = ("ipopt", "fatrop", "ddp", "ip")
#: Largest initial pitch rate the command line takes [deg/s]: ten turns a second.
MAX_PITCH_RATE_DEG_S = 3600.0
#: Largest iteration cap the command line takes (CasADi passes Ipopt's as a 32-bit integer: 2**32 wraps to 0).
MAX_ITER = 100_000
#: Most random starts the command line takes (each is a solve of 1-10 s at full size).
MAX_STARTS = 100
#: Options that take a number, which may be negative ("--pitch -1e2").
_NUMERIC = ("--pitch", "--pitch-rate", "--horizon", "--dt", "--starts", "--seed", "--max-iter")
#: Signals that end the command line through ``SystemExit`` while it writes, which cleans up (SIGHUP is
#: not on Windows).
_TERMINATING = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP", "SIGINT") if hasattr(signal, name))
_EXIT_CODES = ("exit codes: 0 converged; 1 not converged (a file written says so; one line says why when a "
               "file cannot be written or holds no finite trajectory) or the solver raised; 2 bad input, or a "
               "converged solve's output file that cannot be written; 128 + N on signal N (SIGTERM, SIGHUP, "
               "SIGINT: Ctrl-C), which ends a solve at once and leaves no file")


class _InputError(Exception):
    """A command-line value is invalid."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        raise _InputError(message)


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def _attach_negative_values(argv: list[str]) -> list[str]:
    """Join a numeric option and a negative value argparse would take for an option.

    argparse reads "-1e2" or "-inf" after ``--pitch`` as an option (it recognises only
    "-12" and "-1.5" as negative numbers); "--pitch=-1e2" is unambiguous.
    """
    joined: list[str] = []
    for token in argv:
        if joined and joined[-1] in _NUMERIC and token.startswith("-"):
            try:
                float(token)
            except ValueError:
                pass
            else:
                joined[-1] = f"{joined[-1]}={token}"
                continue
        joined.append(token)
    return joined


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser (degrees and seconds)."""
    parser = _Parser(prog="python -m cheetah_ocp.solve", epilog=_EXIT_CODES, allow_abbrev=False,
                     formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                     description="Solve the falling-cat problem for one drop (angles in degrees).")
    parser.add_argument("--pitch", type=_finite, required=True,
                        help="initial pitch [deg], in [-180, 180]; positive is nose down")
    parser.add_argument("--pitch-rate", type=_finite, default=0.0,
                        help=f"initial pitch rate [deg/s], within +-{MAX_PITCH_RATE_DEG_S:g}")
    parser.add_argument("--solver", default="ipopt",
                        help=f"one of {', '.join(SOLVERS)} (ip: the Riccati interior point)")
    parser.add_argument("--model", default="hardware", help=f"model variant, one of {', '.join(VARIANTS)}")
    parser.add_argument("--box", default=DEFAULT_BOX,
                        help=f"joint box, one of {', '.join(JOINT_BOXES)} (all but "
                             f"{', '.join(SELF_COLLISION_FREE_BOXES)} add the self-collision constraint)")
    parser.add_argument("--starts", type=int, default=0,
                        help="random starts besides the default one; the lowest-cost optimum is kept "
                             "(ipopt, fatrop and ip)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random starts (--starts)")
    parser.add_argument("--symmetric", action="store_true",
                        help="also start with the knees folding the other way: the drop at the opposite pitch "
                             "is solved and its optimum reflected front to back, whole and with one leg pair of "
                             "the default optimum (four more solves, no seed; ipopt, fatrop and ip; "
                             "the mechanical box only)")
    parser.add_argument("--mirrored-hind", action="store_true",
                        help="also start with the hind knees folding forwards: the front pair of the drop's optimum "
                             "in the collision-free box with the hind pair of the opposite drop's, reflected front "
                             "to back (one box solve and one solve more, no seed; ipopt, fatrop and ip; "
                             "the mechanical box only)")
    parser.add_argument("--speed-limits", action="store_true",
                        help="bound the joint speeds by the URDF's (hip 40, knee 26 rad/s); without it they are "
                             "reported, not bounded, as in the paper")
    parser.add_argument("--guess", type=Path,
                        help="start from the states and torques of a trajectory file (FILE.npz, as --out writes, "
                             "of the same horizon and dt: a neighbouring drop's solution, a network's prediction); "
                             "its states are shifted by the change of the initial state, and its nodes in deep "
                             "self-collision move toward the drop's pose; the multipliers it holds start the solve "
                             "too when the file was solved by the same solver (ip, ipopt) on the same problem but "
                             "for the drop (not with --starts, --symmetric or --mirrored-hind)")
    parser.add_argument("--max-iter", type=int, default=argparse.SUPPRESS,
                        help=f"iteration cap of each solver stage, at most {MAX_ITER} "
                             "(default: the solver's own: 1000 for ip, 500 for the others)")
    parser.add_argument("--horizon", type=_finite, default=0.5, help=f"horizon [s], at most {MAX_HORIZON:g}")
    parser.add_argument("--dt", type=_finite, default=1e-3, help="RK4 step [s]")
    parser.add_argument("--out", type=Path, help="write the solution to FILE.npz")
    parser.add_argument("--plot", type=Path, help="write a plot to FILE.png")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quiet", action="store_true",
                        help="print nothing but errors (--json prints its object still)")
    parser.add_argument("--no-compile", action="store_true",
                        help="evaluate the stage functions in CasADi's virtual machine instead of compiled C")
    return parser


def _check_writable(path: Path | None, flag: str, suffix: str) -> None:
    """Refuse an output path of the wrong kind, or where no file can be created (tried)."""
    if path is None:
        return
    if path.suffix != suffix:
        raise _InputError(f"{flag} {path}: the file name must end in {suffix}, after a name (NAME{suffix})")
    try:
        if path.is_dir():  # raises OSError for a name too long
            raise _InputError(f"{flag} {path}: is a directory")
        with tempfile.TemporaryFile(dir=path.parent):
            pass
    except OSError as exc:
        raise _InputError(f"{flag} {path}: cannot write there ({exc.strerror or exc})") from None


def _options(args: argparse.Namespace) -> SolverOptions:
    """The solver options the command line asks for."""
    threads = min(2, os.cpu_count() or 1)
    cap = {"max_iter": args.max_iter} if "max_iter" in args else {}
    if args.solver == "ddp":
        return DDPOptions(**cap)
    if args.solver == "ip":
        return InteriorPointOptions(threads=threads, **cap)
    return ShootingOptions(backend=args.solver, threads=threads, **cap)


def _guess(path: Path, problem: Problem, solver: str) -> tuple[tuple[np.ndarray, np.ndarray],
                                                               tuple[np.ndarray, ...] | None]:
    """A trajectory file's states shifted to the problem's x0 (``guesses.shifted``) and torques; its multipliers.

    The multipliers are the file's when ``solver`` (``ip`` or ``ipopt``) found it, on a
    problem of the same fingerprint (all but x0); None otherwise. A file of another
    horizon or dt is refused.
    """
    try:
        loaded = load_solution(path)
    except TrajectoryFileError as exc:  # its message begins with the file's name
        raise _InputError(f"--guess {exc}") from None
    if not (math.isclose(loaded.problem.dt, problem.dt) and loaded.problem.N == problem.N):
        raise _InputError(f"--guess {path}: its horizon and dt are {loaded.problem.horizon:g} s and "
                          f"{loaded.problem.dt:g} s, the problem's {problem.horizon:g} s and {problem.dt:g} s")
    same = (solver in ("ip", "ipopt") and loaded.solver == solver
            and loaded.problem.fingerprint() == problem.fingerprint())
    return (shifted(problem, loaded), loaded.us), loaded.duals if same else None


def _solve(problem: Problem, options: SolverOptions, compiled: bool, starts: int, seed: int, symmetric: bool,
           mirrored_hind: bool, guess: tuple[np.ndarray, np.ndarray] | None,
           duals: tuple[np.ndarray, ...] | None) -> Solution:
    if starts or symmetric or mirrored_hind:
        return solve_multistart(problem, starts, seed, options=options, compiled=compiled, symmetric=symmetric,
                                mirrored_hind=mirrored_hind)
    return solve(problem, options, guess=guess, duals=duals, compiled=compiled)


def json_report(solution: Solution) -> dict:
    """The ``--json`` object: ``Solution.report()`` and what the solve started from.

    For a multi-start, every start's summary (``starts``: name, cost, converged, status, final
    pitch [deg], iterations, solve time [s]), the name of the kept one (``kept_start``) and,
    with random starts, their ``seed``; with ``--guess``, the file and whether its
    multipliers were used (``guess``).
    """
    return {**solution.report(), **{key: solution.stats[key] for key in ("starts", "kept_start", "seed", "guess")
                                    if key in solution.stats}}


def human_report(solution: Solution) -> str:
    """A few lines for people: status, time, cost, final pitch, torques, joint speeds and joint margins."""
    r = solution.report()
    lines = [
        f"{r['solver']}: {r['status']} ({'converged' if r['converged'] else 'NOT converged'}), "
        f"{r['iterations']} iterations, {r['solve_time_s']:.2f} s, cost {r['cost']:.2f}",
        f"pitch {r['initial_pitch_deg']:+.1f} deg -> {r['final_pitch_deg']:+.2f} deg after "
        f"{solution.problem.horizon:g} s",
        "max motor torque / limit [N m]: " + ", ".join(
            f"{name} {tau:.1f}/{lim:.0f}" for name, tau, lim in
            zip(solution.problem.model.joint_names, r["max_motor_torque_nm"], r["motor_torque_limit_nm"],
                strict=True)),
        _speed_text(solution.problem.model.joint_names, r),
        f"smallest joint-limit margin: {r['joint_limit_margin_rad']:.2e} rad (negative: past a bound)",
        _collision_text(solution),
        f"checks: constraint violation {r['max_constraint_violation']:.1e}, re-simulation gap "
        f"{r['resimulation_gap_deg']:.1e} deg, angular momentum drift {r['angular_momentum_drift']:.1e} kg m^2/s",
    ]
    if "guess" in solution.stats:
        guess = solution.stats["guess"]
        lines.append(f"started from {guess['file']} ("
                     + ("states, torques and multipliers)" if guess["multipliers"] else
                        "states and torques; no multipliers of this solver and problem)"))
    if "starts" in solution.stats:  # a multi-start: every start's optimum, the kept one marked
        lines.append("starts (cost, final pitch; * kept, ! not converged):")
        lines += [f"  {'*' if run['start'] == solution.stats.get('kept_start') else ' '}"
                  f"{'!' if not run['converged'] else ' '} {run['start']:<24}{run['cost']:>12.2f}"
                  f"{run['final_pitch_deg']:>+9.2f} deg" for run in solution.stats["starts"]]
    return "\n".join(lines)


def _speed_text(names: tuple[str, ...], report: dict) -> str:
    """The joint speeds against their limits [rad/s], those past them marked, and whether they were bounded."""
    kind = ("bounded" if report["joint_speed_limits_enforced"] else
            "the URDF's, not bounded: --speed-limits bounds them")
    return f"max joint speed / limit [rad/s] ({kind}): " + ", ".join(
        f"{name} {speed:.1f}/{limit:.0f}{' EXCEEDED' if speed > limit * (1 + 1e-6) else ''}"
        for name, speed, limit in zip(names, report["max_joint_speed_rad_s"], report["joint_speed_limit_rad_s"],
                                      strict=True))


def _collision_text(solution: Solution) -> str:
    clearance = solution.problem.limits.self_collision_clearance
    constraint = "none, the joint box" if clearance is None else f"keep {1e3 * clearance:g} mm"
    if not math.isfinite(solution.min_link_distance):
        return f"self-collision: not measured (constraint: {constraint})"
    return (f"self-collision: closest links {' / '.join(solution.closest_links)} at "
            f"{1e3 * solution.min_link_distance:.2f} mm (coal; constraint: {constraint})")


@contextmanager
def _signals(signums: tuple[int, ...], handler: object) -> Iterator[None]:
    """Within the block, the signals (those not ignored) go to ``handler``.

    While the output files are written: ``_exit``, which raises ``SystemExit(128 + signal)``:
    the system's default would end the process at once, leaving the temporary file of an
    ``atomic_write`` under way, and Python's for SIGINT prints a traceback; ``SystemExit``
    removes the file. While a solve runs: ``signal.SIG_DFL``, which ends it at once (CasADi
    catches Python's KeyboardInterrupt and Ipopt goes on); nothing is written yet. Only the
    main thread may set signal handlers: in another, the block runs as it is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, handler) for signum in signums
                if signal.getsignal(signum) is not signal.SIG_IGN}  # as nohup leaves SIGHUP: ignored still
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _exit(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 converged, 1 not or the solver raised, 2 bad input or output).

    While the output files are written, SIGTERM, SIGHUP and SIGINT raise ``SystemExit(128 +
    signal number)``, which leaves no temporary file behind; while a solve runs, SIGINT ends
    the process at once, as SIGTERM does (nothing is written yet).
    """
    try:
        args = build_parser().parse_args(_attach_negative_values(sys.argv[1:] if argv is None else argv))
        if not -180.0 <= args.pitch <= 180.0:
            raise _InputError(f"--pitch {args.pitch!r} deg is outside [-180, 180]")
        if abs(args.pitch_rate) > MAX_PITCH_RATE_DEG_S:
            raise _InputError(f"--pitch-rate {args.pitch_rate!r} deg/s is outside "
                              f"[-{MAX_PITCH_RATE_DEG_S:g}, {MAX_PITCH_RATE_DEG_S:g}]")
        if args.solver not in SOLVERS:
            raise _InputError(f"unknown --solver '{args.solver}' (expected one of: {', '.join(SOLVERS)})")
        if args.model not in VARIANTS:
            raise _InputError(f"unknown --model '{args.model}' (expected one of: {', '.join(VARIANTS)})")
        if not 0 <= args.starts <= MAX_STARTS or (args.starts and args.solver == "ddp"):
            raise _InputError(f"--starts {args.starts}: must be from 0 to {MAX_STARTS}, and 0 with --solver ddp")
        if args.seed < 0 or (args.seed and not args.starts):
            raise _InputError(f"--seed {args.seed}: must be an integer >= 0, with --starts")
        for flag, given in (("--symmetric", args.symmetric), ("--mirrored-hind", args.mirrored_hind)):
            if given and args.solver == "ddp":
                raise _InputError(f"{flag}: not with --solver ddp (it takes no multi-start)")
        if not 0 <= getattr(args, "max_iter", 0) <= MAX_ITER:
            raise _InputError(f"--max-iter {args.max_iter}: must be from 0 to {MAX_ITER}")
        if args.box not in JOINT_BOXES:
            raise _InputError(f"unknown --box '{args.box}' (expected one of: {', '.join(JOINT_BOXES)})")
        _check_writable(args.out, "--out", ".npz")
        _check_writable(args.plot, "--plot", ".png")
        model = load_planar_model(args.model)
        problem = Problem(
            model=model,
            limits=Limits.for_model(model, args.box, speed_limits=args.speed_limits),
            horizon=args.horizon,
            dt=args.dt,
            x0=standing_state(np.deg2rad(args.pitch), np.deg2rad(args.pitch_rate)),
        )
        if args.symmetric:
            check_symmetric_box(problem)
        if args.mirrored_hind:
            check_mirrored_hind(problem)
        if args.guess is not None and (args.starts or args.symmetric or args.mirrored_hind):
            raise _InputError("--guess: not with --starts, --symmetric or --mirrored-hind "
                              "(they choose their own starts)")
        guess, duals = (None, None) if args.guess is None else _guess(args.guess, problem, args.solver)
        options = _options(args)
    except (_InputError, CheetahOcpError) as exc:
        _error(exc)
        return 2

    try:
        # Ctrl-C ends a solve at once: CasADi catches Python's KeyboardInterrupt and Ipopt goes on.
        with _signals((signal.SIGINT,), signal.SIG_DFL):
            solution = _solve(problem, options, compiled=not args.no_compile, starts=args.starts, seed=args.seed,
                              symmetric=args.symmetric, mirrored_hind=args.mirrored_hind, guess=guess, duals=duals)
        if args.guess is not None:
            solution = dataclasses.replace(solution, stats={
                **solution.stats, "guess": {"file": _text(args.guess), "multipliers": duals is not None}})
    except SolverFailedError as exc:
        _error(exc)
        return 1
    except GuessError as exc:  # the --guess file's trajectory or multipliers
        _error(f"--guess {args.guess}: {exc}")
        return 2
    except CheetahOcpError as exc:
        _error(exc)
        return 2
    failure, code = None, 0 if solution.converged else 1
    try:
        # Not during the solve: CasADi catches an exception raised in a signal handler while
        # Ipopt runs, and goes on (a SIGTERM was ignored for 80 s); no output is being written then.
        with _signals(_TERMINATING, _exit):
            if args.out is not None:
                save_solution(solution, args.out)
            if args.plot is not None:
                from cheetah_ocp.plotting import plot_solution

                plot_solution(solution, args.plot)
    except CheetahOcpError as exc:  # a diverged solve's trajectory, not finite, is refused too
        failure, code = ((exc, 2) if solution.converged else
                         (f"{exc} (the solve did not converge: {solution.status})", 1))
    report = to_json(json_report(solution)) if args.json else None if args.quiet else human_report(solution)
    if report is not None:  # the solve's report, whether or not its files could be written
        try:
            print(report, flush=True)
        except BrokenPipeError:
            raise  # the reader closed the pipe (``| head``): see below
        except OSError as exc:  # a full disk, a closed descriptor
            _error(f"cannot write to standard output ({exc.strerror or exc})")
            code = code or 1
    if failure is not None:
        _error(failure)
    return code


def _error(message: object) -> None:
    r"""Print ``error: message`` on stderr, on one line (a newline in a file name is shown as ``\n``)."""
    print(f"error: {one_line(message)}", file=sys.stderr)


def _text(path: Path) -> str:
    r"""A path as text that strict JSON takes: bytes the file system's encoding does not decode as ``\xNN``."""
    return os.fsencode(path).decode("utf-8", "backslashreplace")


if __name__ == "__main__":
    try:
        code = main()
        sys.stdout.flush()
    except BrokenPipeError:  # the reader closed the pipe (``| head``): no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        code = 1
    raise SystemExit(code)
