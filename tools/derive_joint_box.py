"""Derive the collision-free joint box (``JOINT_BOXES["collision_free"]``): the largest box free of self-collision.

The box is [hip_lo, hip_hi] x [knee_lo, knee_hi] per leg pair (front and hind may
differ), in the sagittal joint angles of ``cheetah_ocp.model`` [rad]. Steps:

1. Each leg pair against the trunk body (trunk, ab/ad housings, hip modules) and
   against its own mirror image: its smallest distance on a grid over the search
   domain (the mechanical range less a margin; the knee kept bent, below
   ``--knee-max``, so the leg cannot straighten through its thigh line and flip).
2. Per leg pair, the box of largest area (rad^2) whose grid points all keep the
   clearance, and that holds the standing pose with ``--stand-margin`` on every side.
3. The product of the two boxes (4D: the front legs can meet the hind legs) is
   certified by branch and bound (``SelfCollisionChecker.certify_box``: a cell of
   the joint space whose centre has distance d is free down to
   d - rate_bounds @ half_widths; cells are split until each is certified to keep
   ``--clearance`` metres, or one is found that does not).
   The 4D check first finds, on a grid, the front-hind conflicts (a capsule bound
   prunes the pairs of leg poses that are far apart), then cuts the box to the
   largest 4D volume without conflicts (see ``best_coupled_box``); a conflict that
   the branch and bound finds between grid points is added, and so on.
4. Each bound is pushed out again by 0.01 rad while the added slab is certified
   (the 4D cut was on a coarser grid).
5. The paper-like conservative box (hip [-1.5, 1.5], knee [-2.6, -0.4]) for
   comparison, and distance statistics of random samples in both boxes.

Run from the repository root: ``python tools/derive_joint_box.py``. The numbers it
prints are the defaults in ``cheetah_ocp.collision`` (``COLLISION_FREE_LOWER`` and
``COLLISION_FREE_UPPER``), on a 0.01 rad grid. About two minutes.
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import sys
import time
from pathlib import Path

import numpy as np

from cheetah_ocp.collision import SelfCollisionChecker

sys.path.insert(0, str(Path(__file__).resolve().parent))
import make_urdf as geo

STAND = np.array([0.778, -1.578, 0.778, -1.578])  # front hip, front knee, hind hip, hind knee [rad]
MECHANICAL = 2.6  # hip and knee range of the authors' URDF [rad]
PAPER_LIKE = (np.array([-1.5, -2.6, -1.5, -2.6]), np.array([1.5, -0.4, 1.5, -0.4]))


def leg_maps(checker: SelfCollisionChecker, hips: np.ndarray, knees: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest distance [m] of the front and of the hind pairs that depend on one leg pair only."""
    rates = checker.rate_bounds
    front_only = (rates[:, 2:].max(axis=1) == 0) & (rates[:, :2].max(axis=1) > 0)
    hind_only = (rates[:, :2].max(axis=1) == 0) & (rates[:, 2:].max(axis=1) > 0)
    front = np.empty((hips.size, knees.size))
    hind = np.empty_like(front)
    for i, h in enumerate(hips):
        for j, k in enumerate(knees):
            d = checker.distances(np.array([h, k, h, k]))
            front[i, j], hind[i, j] = d[front_only].min(), d[hind_only].min()
    return front, hind


def largest_box(free: np.ndarray, hips: np.ndarray, knees: np.ndarray, stand: np.ndarray,
                margin: float) -> tuple[float, float, float, float]:
    """Largest-area box of free grid points holding [stand - margin, stand + margin]."""
    need_h = np.flatnonzero(np.abs(hips - stand[0]) <= margin + 1e-9)
    need_k = np.flatnonzero(np.abs(knees - stand[1]) <= margin + 1e-9)
    k0, k1 = need_k[0], need_k[-1]
    best, box = -1.0, None
    for i0 in range(need_h[0] + 1):
        cols = np.all(free[i0:need_h[-1] + 1], axis=0)
        for i1 in range(need_h[-1], hips.size):
            if i1 > need_h[-1]:
                cols &= free[i1]
            if not cols[k0:k1 + 1].all():
                break
            lo, hi = k0, k1
            while lo > 0 and cols[lo - 1]:
                lo -= 1
            while hi < knees.size - 1 and cols[hi + 1]:
                hi += 1
            area = (hips[i1] - hips[i0]) * (knees[hi] - knees[lo])
            if area > best:
                best, box = area, (hips[i0], hips[i1], knees[lo], knees[hi])
    if box is None:
        raise SystemExit("no free box holds the standing pose with that margin")
    return box


def _segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distance between 2D segments p1-q1 and p2-q2 (arrays (..., 2)), of positive length."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = np.sum(d1 * d1, -1), np.sum(d2 * d2, -1)
    b, c, f = np.sum(d1 * d2, -1), np.sum(d1 * r, -1), np.sum(d2 * r, -1)
    denom = a * e - b * b
    s = np.where(denom > 1e-12, np.clip((b * f - c * e) / np.where(denom > 1e-12, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e
    s = np.where(t < 0.0, np.clip(-c / a, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(p1 + d1 * s[..., None] - p2 - d2 * t[..., None], axis=-1)


def leg_capsules(hip_x: float, joints: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Capsules (start, end, radius) in the leg plane (x, z) that contain the leg's shapes.

    Each shape of a leg (thigh box, shank rod, foot ball, boot box) lies inside its
    capsule, so capsule distances are lower bounds of the true ones: a pre-filter.
    """
    h, k = joints[:, 0], joints[:, 1]
    u1 = np.stack([-np.sin(h), -np.cos(h)], -1)  # thigh direction: rotation about +y of (0, -1) in (x, z)
    u2 = np.stack([-np.sin(h + k), -np.cos(h + k)], -1)
    hip = np.broadcast_to(np.array([hip_x, 0.0]), u1.shape)
    knee = hip + geo.THIGH_LENGTH * u1
    foot = knee + geo.SHANK_LENGTH * u2
    boot = foot + geo.BOOT_BEYOND_FOOT * u2
    half = geo.BOOT_SHELL_SIZE[2] / 2  # a capsule of the box's half-width holds the box if this long
    return [
        (hip, knee, geo.THIGH_BOX[0] / 2),
        (knee, foot, geo.SHANK_RADIUS),
        (foot, foot + 1e-9 * u2, geo.FOOT_RADIUS),
        (boot - half * u2, boot + half * u2, geo.BOOT_SHELL_SIZE[0] / 2),
    ]


def capsule_distance(front: np.ndarray, hind: np.ndarray) -> np.ndarray:
    """Lower bound [m] of the front-hind distance, shape (len(front), len(hind))."""
    fc, hc = leg_capsules(geo.HIP_X, front), leg_capsules(-geo.HIP_X, hind)
    out = np.full((len(front), len(hind)), np.inf)
    for p1, q1, r1 in fc:
        for p2, q2, r2 in hc:
            d = _segment_distance(p1[:, None], q1[:, None], p2[None], q2[None]) - r1 - r2
            np.minimum(out, d, out=out)
    return out


def grid(lo: float, hi: float, step: float) -> np.ndarray:
    """Grid lo, lo + step, ... and hi [rad]."""
    return np.unique(np.round(np.concatenate([np.arange(lo, hi, step), [hi]]), 9))


def coupled_conflicts(checker: SelfCollisionChecker, lower: np.ndarray, upper: np.ndarray, step: float,
                      clearance: float) -> np.ndarray:
    """Grid points of the 4D box where a front-hind pair is closer than ``clearance`` [m]."""
    axes = [grid(lower[i], upper[i], step) for i in range(4)]
    front = np.array(np.meshgrid(axes[0], axes[1], indexing="ij")).reshape(2, -1).T
    hind = np.array(np.meshgrid(axes[2], axes[3], indexing="ij")).reshape(2, -1).T
    rates = checker.rate_bounds
    coupled = (rates[:, :2].max(axis=1) > 0) & (rates[:, 2:].max(axis=1) > 0)
    conflicts = []
    for chunk in np.array_split(np.arange(len(front)), max(1, len(front) // 200)):
        i, j = np.nonzero(capsule_distance(front[chunk], hind) < clearance)
        for a, b in zip(chunk[i], j, strict=True):
            q = np.concatenate([front[a], hind[b]])
            if checker.distances(q)[coupled].min() < clearance:
                conflicts.append(q)
    return np.array(conflicts).reshape(-1, 4)


def best_coupled_box(conflicts: np.ndarray, lower: np.ndarray, upper: np.ndarray, step: float,
                     keep_lo: np.ndarray, keep_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest-volume box without conflict points, cutting the four bounds that bring the legs together.

    The front legs reach back with a larger hip and a straighter knee, the hind legs
    reach forward with a smaller hip and a more bent knee; so the cuts are the front
    hip and knee upper bounds and the hind hip and knee lower bounds (the other four
    stay as step 2 left them). The search is exhaustive over grid values of those
    four; ``keep_lo``/``keep_hi`` is the standing-pose margin the box must hold.
    """
    axes = [grid(lower[i], upper[i], step) for i in range(4)]  # the grid of ``coupled_conflicts``
    hf, kf = axes[0][axes[0] >= keep_hi[0]], axes[1][axes[1] >= keep_hi[1]]
    hh, kh = axes[2][axes[2] <= keep_lo[2]], axes[3][axes[3] <= keep_lo[3]]
    best, box = -1.0, (lower, upper)
    for a in hf:
        for b in kf:
            inside = conflicts[(conflicts[:, 0] <= a + 1e-9) & (conflicts[:, 1] <= b + 1e-9)]
            front_volume = (a - lower[0]) * (b - lower[1])
            for c in hh:
                # The hind knee's lower bound must pass every conflict left with hind hip >= c.
                left = inside[inside[:, 2] >= c - 1e-9, 3]
                need = kh[kh > left.max() + 1e-9] if left.size else kh
                if need.size == 0:
                    continue
                volume = front_volume * (upper[2] - c) * (upper[3] - need[0])
                if volume > best:
                    best = volume
                    box = (np.array([lower[0], lower[1], c, need[0]]), np.array([a, b, upper[2], upper[3]]))
    if best < 0:
        raise SystemExit("cannot remove the conflicts without cutting into the standing-pose margin")
    return box


def regrow(checker: SelfCollisionChecker, lower: np.ndarray, upper: np.ndarray, domain_lo: np.ndarray,
           domain_hi: np.ndarray, step: float, clearance: float) -> tuple[np.ndarray, np.ndarray]:
    """Push each bound out by ``step`` [rad] while the added slab is certified to keep ``clearance`` [m]."""
    lower, upper = lower.copy(), upper.copy()
    grown = True
    while grown:
        grown = False
        for bound in range(8):
            axis, is_upper = bound % 4, bound >= 4
            current = upper[axis] if is_upper else lower[axis]
            new = min(current + step, domain_hi[axis]) if is_upper else max(current - step, domain_lo[axis])
            if abs(new - current) < 1e-9:
                continue
            slab_lo, slab_hi = lower.copy(), upper.copy()
            if is_upper:
                slab_lo[axis], slab_hi[axis] = current, new
            else:
                slab_lo[axis], slab_hi[axis] = new, current
            if checker.certify_box(slab_lo, slab_hi, clearance, max_cells=50_000).free:
                (upper if is_upper else lower)[axis] = new
                grown = True
    return lower, upper


def global_min(checker: SelfCollisionChecker, lower: np.ndarray, upper: np.ndarray, tol: float = 5e-4,
               max_cells: int = 400_000) -> dict:
    """Branch and bound for the smallest distance [m] in a box [rad], to within ``tol`` [m].

    Returns ``value`` (the smallest distance found, at ``argmin``, between links ``pair``),
    ``bound`` (a certified lower bound: the true minimum is in [bound, value]) and ``cells``.
    """
    rates = checker.rate_bounds
    counter = itertools.count()
    best = {"value": np.inf, "argmin": None, "pair": None}

    def push(heap: list, lo: np.ndarray, hi: np.ndarray) -> None:
        centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        d = checker.distances(centre)
        k = int(np.argmin(d))
        if d[k] < best["value"]:
            best.update(value=float(d[k]), argmin=centre, pair=checker.pairs[k])
        bounds = d - rates @ half
        worst = int(np.argmin(bounds))
        heapq.heappush(heap, (float(bounds[worst]), next(counter), lo, hi, worst))

    heap: list = []
    push(heap, lower.astype(float), upper.astype(float))
    cells = 1
    while heap and heap[0][0] < best["value"] - tol and cells < max_cells:
        _, _, lo, hi, worst = heapq.heappop(heap)
        half = 0.5 * (hi - lo)
        axis = int(np.argmax(rates[worst] * half))
        mid = 0.5 * (lo[axis] + hi[axis])
        a_hi, b_lo = hi.copy(), lo.copy()
        a_hi[axis], b_lo[axis] = mid, mid
        push(heap, lo, a_hi)
        push(heap, b_lo, hi)
        cells += 2
    bound = min(heap[0][0], best["value"]) if heap else best["value"]
    return {**best, "bound": bound, "cells": cells}


def sample_box(lower: np.ndarray, upper: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Random samples, all 16 corners and the midpoints of all edges of a 4D box [rad]."""
    corners = np.array([[upper[i] if (c >> i) & 1 else lower[i] for i in range(4)] for c in range(16)])
    edges = []
    for corner in corners:
        for i in range(4):
            if corner[i] == lower[i]:
                e = corner.copy()
                e[i] = 0.5 * (lower[i] + upper[i])
                edges.append(e)
    return np.vstack([corners, edges, rng.uniform(lower, upper, size=(n, 4))])


def describe(name: str, checker: SelfCollisionChecker, lower: np.ndarray, upper: np.ndarray, n: int,
             threshold: float) -> None:
    """Print a box, its sampled distance statistics and its branch-and-bound verdict."""
    rng = np.random.default_rng(0)
    samples = sample_box(lower, upper, n, rng)
    dmin = np.array([checker.min_distance(q) for q in samples])
    print(f"\n{name}: lower {np.round(lower, 3).tolist()} upper {np.round(upper, 3).tolist()} rad")
    print(f"  {samples.shape[0]} samples (corners, edge midpoints, random): min distance "
          f"{1e3 * dmin.min():.1f} mm, 1% {1e3 * np.percentile(dmin, 1):.1f} mm, "
          f"median {1e3 * np.median(dmin):.1f} mm; colliding {int((dmin <= 0).sum())}")
    if (dmin <= 0).any():
        worst = samples[int(np.argmin(dmin))]
        print(f"  worst sample {np.round(worst, 3).tolist()}: {checker.colliding_pairs(worst)}")
    if (dmin <= threshold).any():
        return
    t0 = time.perf_counter()
    result = global_min(checker, lower, upper)
    print(f"  branch and bound: smallest distance in the whole box {1e3 * result['value']:.2f} mm "
          f"(certified >= {1e3 * result['bound']:.2f} mm), {result['pair'][0]} - {result['pair'][1]} at "
          f"{np.round(result['argmin'], 3).tolist()}; {result['cells']} cells, {time.perf_counter() - t0:.1f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clearance", type=float, default=0.005, help="distance certified in the whole box [m]")
    parser.add_argument("--slack", type=float, default=0.002, help="extra clearance asked of grid points [m]")
    parser.add_argument("--step", type=float, default=0.02, help="grid step per leg pair [rad]")
    parser.add_argument("--coupled-step", type=float, default=0.04, help="grid step of the front-hind check [rad]")
    parser.add_argument("--stand-margin", type=float, default=0.3, help="margin around the standing pose [rad]")
    parser.add_argument("--stop-margin", type=float, default=0.1, help="margin from the mechanical stops [rad]")
    parser.add_argument("--knee-max", type=float, default=-0.2, help="largest knee angle allowed [rad]")
    parser.add_argument("--samples", type=int, default=4000, help="random samples per box for the statistics")
    args = parser.parse_args()
    grid_clearance = args.clearance + args.slack

    t_start = time.perf_counter()
    checker = SelfCollisionChecker()
    print(f"{len(checker.pairs)} checked pairs of shapes; joints {checker.joint_names}")
    limit = MECHANICAL - args.stop_margin
    hips = np.round(np.arange(-limit, limit + 1e-9, args.step), 6)
    knees = np.round(np.arange(-limit, args.knee_max + 1e-9, args.step), 6)
    t0 = time.perf_counter()
    front_map, hind_map = leg_maps(checker, hips, knees)
    print(f"step 1: {hips.size} x {knees.size} grid per leg pair, {time.perf_counter() - t0:.1f} s")

    lower, upper = np.empty(4), np.empty(4)
    for leg, dist_map in ((0, front_map), (1, hind_map)):
        stand = STAND[2 * leg:2 * leg + 2]
        h0, h1, k0, k1 = largest_box(dist_map >= grid_clearance, hips, knees, stand, args.stand_margin)
        lower[2 * leg:2 * leg + 2], upper[2 * leg:2 * leg + 2] = (h0, k0), (h1, k1)
        print(f"step 2 ({'front' if leg == 0 else 'hind'} alone): hip [{h0:+.2f}, {h1:+.2f}], "
              f"knee [{k0:+.2f}, {k1:+.2f}] rad, area {(h1 - h0) * (k1 - k0):.2f} rad^2")

    t0 = time.perf_counter()
    conflicts = coupled_conflicts(checker, lower, upper, args.coupled_step, grid_clearance)
    lower0, upper0 = lower.copy(), upper.copy()
    keep_lo, keep_hi = STAND - args.stand_margin, STAND + args.stand_margin
    while True:
        lower, upper = best_coupled_box(conflicts, lower0, upper0, args.coupled_step, keep_lo, keep_hi)
        lower, upper = np.ceil(lower * 100 - 1e-6) / 100, np.floor(upper * 100 + 1e-6) / 100
        result = checker.certify_box(lower, upper, args.clearance)
        if result.free:
            break
        conflicts = np.vstack([conflicts, result.closest_joints])
        print(f"  branch and bound: {result.closest_pair} at {np.round(result.closest_joints, 3).tolist()}, "
              f"{1e3 * result.closest_distance:.1f} mm: one more conflict")
    print(f"step 3 (front against hind): {len(conflicts)} conflicts on the {args.coupled_step} rad grid, "
          f"{time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    domain_lo = np.array([-limit, -limit, -limit, -limit])
    domain_hi = np.array([limit, args.knee_max, limit, args.knee_max])
    lower, upper = regrow(checker, lower, upper, domain_lo, domain_hi, 0.01, grid_clearance)
    lower, upper = np.round(lower, 2), np.round(upper, 2)
    print(f"step 4 (regrow by 0.01 rad while certified): {time.perf_counter() - t0:.1f} s")
    for name, lo, hi, dlo, dhi in zip(checker.joint_names, lower, upper, domain_lo, domain_hi, strict=True):
        print(f"  {name:<11} [{lo:+.2f}, {hi:+.2f}]" + ("  lower at the search limit" if lo <= dlo + 1e-9 else "")
              + ("  upper at the search limit" if hi >= dhi - 1e-9 else ""))

    describe("derived box", checker, lower, upper, args.samples, args.clearance)
    describe("paper-like box", checker, *PAPER_LIKE, args.samples, 0.0)
    print("\nCOLLISION_FREE_LOWER =", tuple(float(x) for x in lower))
    print("COLLISION_FREE_UPPER =", tuple(float(x) for x in upper))
    print(f"total {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main()
