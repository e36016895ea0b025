"""Several starts for one drop, and the best optimum they reach.

The falling-cat problem with the self-collision constraint has many local optima
(the legs can pass each other in several orders, each knee can fold either way); a
local solver reaches one per start. ``solve_multistart`` solves from the default start,
from starts whose knees fold the other way (``symmetric_starts``: the robot reflected
front to back) and from random collision-free starts, with Ipopt or the Riccati
interior point, and returns the converged solution of lowest cost, with every start's
result in its ``stats``. Measured on the +-90 deg drops (docs/solver.md): at +90 deg,
with seed 0, one of four random starts found an optimum 12 % below the default start's
(landing +3.61 deg against +4.39), with seed 1 none of eight did; of the symmetric
starts, the default optimum's front pair with the reflected hind pair reached that
optimum (+3.61 deg with the interior point, +3.55 with Ipopt), and at -90 deg optima
below the default start's (1301.84, -3.61 deg) were found: 1301.38 (-3.19 deg, the
interior point) and 1241.58 (-2.91 deg, Ipopt, from the reflected start).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cheetah_ocp.checks import check_count, check_flags, check_type, is_real
from cheetah_ocp.collision import collision_checker
from cheetah_ocp.exceptions import SolverError
from cheetah_ocp.guesses import BoxStart, Guess, repaired
from cheetah_ocp.interior_point import InteriorPointOptions
from cheetah_ocp.ocp_functions import ocp_functions
from cheetah_ocp.problem import JOINT_ANGLES, STATE_NAMES, Problem
from cheetah_ocp.shooting import ShootingOptions
from cheetah_ocp.solvers import collision_free_box_start, solve
from cheetah_ocp.trajectory import Solution


def _swapped(name: str) -> str:
    return name.replace("front", "#").replace("hind", "front").replace("#", "hind")


#: The joints, in the order of the joint angles and of the pair torques.
_JOINTS = STATE_NAMES[JOINT_ANGLES]
#: The front-to-back reflection (x -> -x in the sagittal plane) of the state: the front and
#: hind pairs swap, and every angle (about y) and rate changes sign.
_REFLECTED_STATE = [STATE_NAMES.index(_swapped(name)) for name in STATE_NAMES]
#: The same of the pair torques and of the joint angles.
_REFLECTED_PAIRS = [_JOINTS.index(_swapped(name)) for name in _JOINTS]
#: The front pair's states and torques.
_FRONT_STATE = [k for k, name in enumerate(STATE_NAMES) if name.startswith("front")]
_FRONT_INPUT = [k for k, name in enumerate(_JOINTS) if name.startswith("front")]


def reflected(xs: np.ndarray, us: np.ndarray) -> Guess:
    """A trajectory reflected front to back: states (N+1, 10) and pair torques (N, 4).

    The mirror image in the sagittal plane (x -> -x): the front and hind pairs swap, and
    the pitch, every joint angle [rad], rate [rad/s] and torque [N m] change sign, so a
    knee that folds backwards folds forwards. Its own inverse. The model's dynamics are
    symmetric under it (the reflected state and torques give the reflected derivative,
    tested), and so is its collision geometry; the constraint's smooth self-collision
    bounds nearly (within 12 mm); the cost's desired pose and the drop's initial pose are
    not, so a reflected optimum is a start, not a solution.
    """
    return -xs[:, _REFLECTED_STATE], -us[:, _REFLECTED_PAIRS]


def opposite_drop(problem: Problem) -> Problem:
    """The drop turned the other way: pitch and pitch rate negated, the joints as they are.

    Its optimum reflected by ``reflected`` starts at the problem's pitch and pitch rate,
    with the legs in the reflected pose (each knee folding the other way).
    """
    x0 = problem.x0.copy()
    x0[:2] = -x0[:2]
    return problem.with_initial_state(x0)


def check_symmetric_box(problem: Problem, what: str = "symmetric starts") -> None:
    """Refuse joint, torque or speed bounds that ``reflected`` does not map onto themselves (a SolverError naming them).

    The symmetric starts fold the knees the other way; in a box that allows one way only
    (``paper``: knees <= -0.4 rad; ``collision_free``) every node of them would be
    repaired back to the default optimum, four solves for nothing. ``what`` names the
    starts in the message.
    """
    lim = problem.limits
    if not np.allclose(lim.joint_lower, -lim.joint_upper[_REFLECTED_PAIRS]):
        raise SolverError(f"{what} need a joint box that the front-to-back reflection maps onto "
                          f"itself (the mechanical box); this one is {np.round(lim.joint_lower, 3).tolist()} to "
                          f"{np.round(lim.joint_upper, 3).tolist()} rad")
    for name, bound, unit in (("torque", lim.torque, "N m"), ("joint speed", lim.joint_speed, "rad/s")):
        if bound is not None and not np.allclose(bound, bound[_REFLECTED_PAIRS]):
            raise SolverError(f"{what} need the same {name} bounds on the front and hind pairs, got "
                              f"{np.round(bound, 3).tolist()} {unit}")


def symmetric_starts(problem: Problem, default: Solution, opposite: Solution,
                     compiled: bool = True) -> list[tuple[str, Guess, int]]:
    """Starts whose knees fold the other way, from the default optimum and the opposite drop's.

    Where a start's joint angles leave the problem's box or bring links closer than the
    self-collision constraint allows (its margins, ``ocp_functions``), its state is the
    default optimum's, and its first state is x0. Measured on the +-90 deg drops: the
    lower legs of ``front + reflected hind`` overlap at 55 of 501 nodes (the reflected
    start's at 3 at +90 deg, the other's at none); the Riccati interior point, which has
    no restoration phase, fails from it as it is, and reaches from it repaired its
    lowest optima found (1360.95, +3.61 deg; 1301.38, -3.19 deg).

    Args:
        problem: the drop (its joint box symmetric, ``check_symmetric_box``).
        default: an optimum of the drop (its default start's).
        opposite: an optimum of ``opposite_drop(problem)``.
        compiled: of the problem's stage functions (shared with the solves).

    Returns:
        Triples (name, (states (N+1, 10) [rad, rad/s], pair torques (N, 4) [N m]),
        number of repaired nodes): ``reflected``, the opposite optimum reflected;
        ``front + reflected hind`` and ``reflected front + hind``, one leg pair from the
        default optimum and the other from the reflected one (the pitch from the default
        optimum). They are starts, not solutions.
    """
    check_symmetric_box(problem)
    _check_of_drop("default", default, problem, Solution)
    _check_of_drop("opposite", opposite, opposite_drop(problem), Solution)
    own, mirror = (default.xs, default.us), reflected(opposite.xs, opposite.us)
    combined = {"reflected": mirror,
                "front + reflected hind": _front_and_hind(own, mirror, default.xs),
                "reflected front + hind": _front_and_hind(mirror, own, default.xs)}
    return [(name, *_feasible_start(problem, guess, default.xs, compiled)) for name, guess in combined.items()]


def _check_of_drop(name: str, run: object, drop: Problem, kind: type) -> None:
    """Refuse a ``run`` (Solution or BoxStart) not of ``kind`` or not of ``drop`` (its horizon, its first state)."""
    check_type(name, run, kind)
    if run.xs.shape != (drop.N + 1, drop.nx) or not np.allclose(run.xs[0], drop.x0, rtol=0.0, atol=1e-6):
        raise SolverError(f"{name} is not of the drop it must be of (pitch {np.rad2deg(drop.x0[0]):.6g} deg, "
                          f"{drop.N} intervals): its first state or its horizon differs")


def _front_and_hind(front: Guess, hind: Guess, pitch_from: np.ndarray) -> Guess:
    """The front pair's states and torques of one trajectory, the hind pair's of another, pitch and rate of a third."""
    xs, us = hind[0].copy(), hind[1].copy()
    xs[:, _FRONT_STATE], us[:, _FRONT_INPUT] = front[0][:, _FRONT_STATE], front[1][:, _FRONT_INPUT]
    xs[:, :2] = pitch_from[:, :2]
    return xs, us


def _feasible_start(problem: Problem, guess: Guess, fallback: np.ndarray, compiled: bool) -> tuple[Guess, int]:
    """A guess with x0 first, its nodes outside the box or the margins set to ``fallback``'s; the count of those."""
    xs = guess[0].copy()
    xs[0] = problem.x0
    xs, count = repaired(problem, xs, fallback, box=True, compiled=compiled)
    return (xs, guess[1]), count


def check_mirrored_hind(problem: Problem) -> None:
    """Refuse a drop that ``mirrored_hind_start`` cannot start (a SolverError naming why).

    It needs the box conditions of ``check_symmetric_box`` and x0's joint angles inside
    the collision-free box (``Problem.in_collision_free_box``), whose optima it combines.
    """
    check_symmetric_box(problem, "mirrored-hind starts")
    if problem.in_collision_free_box() is None:
        raise SolverError("the mirrored-hind start needs the self-collision constraint and x0's joint angles "
                          f"inside the collision-free box, got {np.round(problem.x0[JOINT_ANGLES], 3).tolist()} rad")


def mirrored_hind_start(problem: Problem, box: BoxStart, opposite_box: BoxStart,
                        compiled: bool = True) -> tuple[Guess, int]:
    """A start whose hind knees fold forwards, from two optima in the collision-free box.

    The front pair (and the pitch) of the drop's optimum in the collision-free box, the
    hind pair of the opposite drop's (``opposite_drop``) reflected (``reflected``): its
    front pair's motion, mirrored. The box keeps the knees folding backwards, so the
    default start, which begins at the drop's box optimum, keeps the hind knee below
    +0.1 rad; the lowest optima found at the large drops bend it forwards, up to +2.6
    rad. Measured with the interior point (2026-12-22, default problem, ``mu_box_start``):
    from this start it reached 1361.04 (+3.57 deg) at +90 deg, against 1555.72 (+4.43)
    from the default start, and 1301.38 (-3.19) against 1301.84 (-3.61) at -90 deg, the
    lowest optima of the symmetric starts; also at -75, +60 and +75 deg; at -60 to +45
    deg it reached optima above the default start's (498.66 against 450.51 at -60 deg).

    Args:
        problem: the drop (``check_mirrored_hind``).
        box: the drop's optimum in the collision-free box (``solvers.collision_free_box_start``).
        opposite_box: the same of ``opposite_drop(problem)``.
        compiled: of the problem's stage functions (shared with the solves).

    Returns:
        The start (states (N+1, 10) [rad, rad/s], pair torques (N, 4) [N m]), x0 its
        first state, and the number of its nodes that left the joint box or the
        self-collision margins and took the box optimum's state instead.
    """
    check_mirrored_hind(problem)
    _check_of_drop("box", box, problem, BoxStart)
    _check_of_drop("opposite_box", opposite_box, opposite_drop(problem), BoxStart)
    guess = _front_and_hind((box.xs, box.us), reflected(opposite_box.xs, opposite_box.us), box.xs)
    return _feasible_start(problem, guess, box.xs, compiled)


def random_starts(problem: Problem, count: int, seed: int = 0, clearance: float = 0.006,
                  torque_fraction: float = 0.1, max_draws: int = 2000,
                  compiled: bool = True) -> list[Guess]:
    """Random dynamically feasible, collision-free guesses for a drop.

    Each is the rollout (the problem's RK4 step) of smooth random torques, three
    sinusoids over the horizon per joint pair of amplitudes up to ``torque_fraction``
    of the bounds (so within the bounds for fractions up to 1/3); rollouts that leave
    the joint box or bring two links closer than ``clearance`` at one of every 10th
    node (coal) are drawn again. They are starts, not feasible points of the
    self-collision constraint, which is conservative.

    Args:
        problem: the drop.
        count: number of guesses.
        seed: of the random generator.
        clearance: distance the guesses keep between links [m].
        torque_fraction: amplitude of each sinusoid, as a fraction of the torque bounds.
        max_draws: give up after this many rollouts.
        compiled: of the problem's stage functions (``ocp_functions.ocp_functions``, shared
            with the solves), whose RK4 step rolls the torques out.

    Returns:
        ``count`` pairs of states (N+1, 10) [rad, rad/s] and pair torques (N, 4) [N m].

    Raises:
        SolverError: fewer than ``count`` acceptable rollouts in ``max_draws``, a ``count``,
            ``seed`` or ``max_draws`` not an integer >= 0, a ``clearance`` not a number in
            [0, 0.1) m, or a ``torque_fraction`` not a number in (0, 1/3].
    """
    check_count("count", count)
    check_count("seed", seed)
    check_count("max_draws", max_draws)
    if not (is_real(clearance) and 0.0 <= clearance < 0.1):
        raise SolverError(f"clearance must be in [0, 0.1) m, got {clearance!r}")
    if not (is_real(torque_fraction) and 0.0 < torque_fraction <= 1.0 / 3.0):
        raise SolverError(f"torque_fraction must be in (0, 1/3] (three sinusoids stay within the bounds), "
                          f"got {torque_fraction!r}")
    rng = np.random.default_rng(seed)
    rollout = ocp_functions(problem, compiled).step.mapaccum(problem.N)
    checker = collision_checker(problem.model.urdf)
    t = problem.times[:-1, None]
    lim = problem.limits
    starts: list[Guess] = []
    for _ in range(max_draws):
        if len(starts) == count:
            return starts
        us = sum(rng.uniform(-torque_fraction, torque_fraction, (1, 4)) * lim.torque
                 * np.sin(2 * np.pi * (k + 1) * t / problem.horizon + rng.uniform(0, 2 * np.pi, (1, 4)))
                 for k in range(3))
        xs = np.vstack([problem.x0, np.asarray(rollout(problem.x0, us.T)).T])
        joints = xs[:, JOINT_ANGLES]
        if np.any(joints < lim.joint_lower) or np.any(joints > lim.joint_upper):
            continue
        if min(checker.min_distance(q) for q in joints[::10]) < clearance:
            continue
        starts.append((xs, us))
    if len(starts) < count:
        raise SolverError(f"only {len(starts)} of {count} random starts kept the joint box and "
                          f"{1e3 * clearance:g} mm clearance in {max_draws} draws")
    return starts


def _run_summary(name: str, run: Solution | BoxStart) -> dict:
    return {"start": name, "cost": run.cost, "converged": run.converged, "status": run.status,
            "final_pitch_deg": float(np.rad2deg(run.final_pitch)), "iterations": run.iterations,
            "solve_time_s": run.solve_time}


#: The options ``solve_multistart`` takes.
MultistartOptions = ShootingOptions | InteriorPointOptions


def solve_multistart(problem: Problem, starts: int = 4, seed: int = 0,
                     options: MultistartOptions | None = None, compiled: bool = True,
                     symmetric: bool = False, mirrored_hind: bool = False) -> Solution:
    """Solve a drop from the default start and others; keep the best optimum.

    Args:
        problem: the drop.
        starts: number of random starts besides the default one (``random_starts``).
        seed: of the random starts.
        options: of every solve: ``ShootingOptions`` (Ipopt or FATROP, the default) or
            ``InteriorPointOptions`` (the Riccati interior point; the starts from a guess,
            symmetric and random, begin at its ``mu_init`` instead of ``mu_warm``).
        compiled: compile the stage functions (cached on disk).
        symmetric: also solve ``opposite_drop`` (from its default start; the drop's own
            solution when the drop is its own opposite) and start from the three
            ``symmetric_starts``: four more solves, seed-free. They are left out when
            the default or the opposite solve did not converge.
        mirrored_hind: also start from ``mirrored_hind_start``, built from the drop's and
            the opposite drop's optima in the collision-free box
            (``solvers.collision_free_box_start``), each solved once: with
            ``options.start`` ``"collision_free_box"`` the drop's is the first stage of its
            default start (and the opposite drop's that of its solve for ``symmetric``). One
            solve more (the interior point at ``mu_box_start``), left out when a box solve
            did not converge.

    Returns:
        The converged solution of lowest cost (the lowest-cost one, not converged, when
        none converged); ``solve_time`` and ``iterations`` add up all solves (the
        opposite drop's too). ``stats["starts"]`` lists each start's cost, final pitch
        [deg], status, iterations and time (a symmetric or mirrored-hind start's also its
        repaired nodes), ``stats["kept_start"]`` the name of the kept one, ``stats["seed"]`` the
        seed when there are random starts;
        ``stats["opposite_drop"]`` the same of the opposite drop's solve, with ``used``,
        whether the symmetric starts were solved; ``stats["opposite_box"]`` that of the
        opposite drop's box solve, with ``used``, whether the mirrored-hind start was solved.

    Raises:
        SolverError: ``starts`` or ``seed`` not an integer >= 0, options of another type,
            ``symmetric`` or ``mirrored_hind`` not True or False, ``symmetric`` with a joint
            box the reflection does not map onto itself (``check_symmetric_box``),
            ``mirrored_hind`` with a drop ``check_mirrored_hind`` refuses, or as
            ``random_starts`` and ``solve`` raise; all but ``solve``'s before any solve.
    """
    check_count("starts", starts)
    check_count("seed", seed)
    options = options if options is not None else ShootingOptions()
    if not isinstance(options, MultistartOptions):
        raise SolverError(f"options must be ShootingOptions or InteriorPointOptions, got {type(options).__name__}")
    check_flags(symmetric=symmetric, mirrored_hind=mirrored_hind, compiled=compiled)
    if symmetric:
        check_symmetric_box(problem)
    if mirrored_hind:
        check_mirrored_hind(problem)
    randoms = random_starts(problem, starts, seed, compiled=compiled)  # drawn before any solve: they may fail
    # The interior point starts a guess at mu_warm, meant for a neighbour's optimum; these
    # starts are none: they start at mu_init (measured on the +90 deg drop, seed 0: at a small
    # weight, 1e-3, two of four random starts ended in line-search failures; at mu_init none did).
    start_options = (dataclasses.replace(options, mu_warm=options.mu_init)
                     if isinstance(options, InteriorPointOptions) else options)
    mirror_problem = opposite_drop(problem)
    own_opposite = np.array_equal(mirror_problem.x0, problem.x0)  # a level drop at rest
    shared = options.start == "collision_free_box"  # a cold start begins at its box start
    box = opposite_box = None
    side: list[BoxStart] = []  # box solves that start no solve below (counted once)
    if mirrored_hind:
        box = collision_free_box_start(problem, options, compiled)
        opposite_box = box if own_opposite else collision_free_box_start(mirror_problem, options, compiled)
        if not shared:  # the default start begins elsewhere
            side.append(box)
        if not (own_opposite or (shared and symmetric)):  # no solve of the opposite drop begins at it
            side.append(opposite_box)

    def cold(drop: Problem, box_start: BoxStart | None) -> Solution:
        """The drop's default cold start, from its box start when solved already."""
        return solve(drop, options, compiled=compiled, box_start=box_start if shared else None)

    default = cold(problem, box)
    solutions, summary, stats, extra = [default], [_run_summary("default", default)], {}, []
    if mirrored_hind:
        used = box.converged and opposite_box.converged
        stats["opposite_box"] = {**_run_summary("opposite drop in the collision-free box", opposite_box),
                                 "used": used}
        if used:
            guess, count = mirrored_hind_start(problem, box, opposite_box, compiled)
            # from box optima, as the default start after its first stage: the IP at mu_box_start
            mirrored_options = (dataclasses.replace(options, mu_warm=options.mu_box_start)
                                if isinstance(options, InteriorPointOptions) else options)
            solutions.append(solve(problem, mirrored_options, guess=guess, compiled=compiled))
            summary.append({**_run_summary("mirrored hind", solutions[-1]), "repaired_nodes": count})
    if symmetric:
        opposite = default
        if not own_opposite:
            opposite = cold(mirror_problem, opposite_box)
            extra.append(opposite)
        used = default.converged and opposite.converged
        stats["opposite_drop"] = {**_run_summary("opposite drop", opposite), "used": used}
        for name, guess, count in symmetric_starts(problem, default, opposite, compiled) if used else []:
            solutions.append(solve(problem, start_options, guess=guess, compiled=compiled))
            summary.append({**_run_summary(name, solutions[-1]), "repaired_nodes": count})
    for i, guess in enumerate(randoms, start=1):
        solutions.append(solve(problem, start_options, guess=guess, compiled=compiled))
        summary.append(_run_summary(f"random {i}", solutions[-1]))
    converged = [k for k, s in enumerate(solutions) if s.converged]
    kept = min(converged or range(len(solutions)), key=lambda k: solutions[k].cost)
    best, every = solutions[kept], solutions + extra
    return dataclasses.replace(best, solve_time=sum(s.solve_time for s in every + side),
                               iterations=sum(s.iterations for s in every + side),
                               stats={**best.stats, "starts": summary, "kept_start": summary[kept]["start"],
                                      **({"seed": seed} if starts else {}), **stats})
