"""Derive the default joint box of the optimizer: the largest box free of self-collision.

The box is [hip_lo, hip_hi] x [knee_lo, knee_hi] per leg pair (front and hind may
differ), in the sagittal joint angles of ``cheetah_ocp.model`` [rad]. Steps:

1. Each leg pair against the trunk body (trunk, ab/ad housings, hip modules) and
   against its own mirror image: its smallest distance on a grid over the search
   domain (the mechanical range less a margin; the knee kept bent, below
   ``--knee-max``, so the leg cannot straighten through its thigh line and flip).
2. Per leg pair, the box of largest area (rad^2) whose grid points all keep the
   clearance, and that holds the standing pose with ``--stand-margin`` on every side.
3. The product of the two boxes (4D: the front legs can meet the hind legs) is
   certified by branch and bound: a cell of the joint space whose centre has
   distance d is free down to d - rate_bounds @ half_widths; cells are split until
   each is certified to keep ``--certify`` metres, or one is found that does not.
   If so, the box is shrunk at the offending bound and certified again.
4. The same for the paper-like conservative box (hip [-1.5, 1.5], knee [-2.6, -0.4]),
   for comparison, and distance statistics of random samples in both boxes.

Run from the repository root: ``python tools/derive_joint_box.py``. The numbers it
prints are the defaults in ``cheetah_ocp.collision`` (``COLLISION_FREE_LOWER`` and
``COLLISION_FREE_UPPER``), rounded inwards to 0.01 rad.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cheetah_ocp.collision import SelfCollisionChecker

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


def certify(checker: SelfCollisionChecker, lower: np.ndarray, upper: np.ndarray, threshold: float,
            min_width: float = 1e-3, max_cells: int = 400_000) -> dict:
    """Branch and bound: is the distance >= threshold [m] everywhere in the box [rad]?

    Returns a dict with ``ok``, the smallest distance seen (``min_seen`` [m], with its
    ``argmin`` joints and ``pair``), the certified lower bound (``bound`` [m]) and the
    number of cells evaluated. When ``ok`` is False, ``argmin`` violates the threshold.
    """
    rates = checker.rate_bounds
    stack = [(lower.astype(float), upper.astype(float))]
    seen, arg, pair, bound, cells = np.inf, None, None, np.inf, 0
    while stack:
        lo, hi = stack.pop()
        centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        d = checker.distances(centre)
        cells += 1
        k = int(np.argmin(d))
        if d[k] < seen:
            seen, arg, pair = float(d[k]), centre, checker.pairs[k]
        if d[k] < threshold:
            return {"ok": False, "min_seen": seen, "argmin": arg, "pair": pair, "bound": -np.inf, "cells": cells}
        lower_bounds = d - rates @ half
        worst = int(np.argmin(lower_bounds))
        if lower_bounds[worst] >= threshold:
            bound = min(bound, float(lower_bounds[worst]))
            continue
        axis = int(np.argmax(rates[worst] * half))
        if half[axis] < min_width or cells > max_cells:
            return {"ok": False, "min_seen": seen, "argmin": centre, "pair": checker.pairs[worst],
                    "bound": float(lower_bounds[worst]), "cells": cells, "undecided": True}
        mid = centre[axis]
        a_hi, b_lo = hi.copy(), lo.copy()
        a_hi[axis], b_lo[axis] = mid, mid
        stack += [(lo, a_hi), (b_lo, hi)]
    return {"ok": True, "min_seen": seen, "argmin": arg, "pair": pair, "bound": bound, "cells": cells}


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
    t0 = time.perf_counter()
    result = certify(checker, lower, upper, threshold)
    verdict = "certified" if result["ok"] else ("undecided" if result.get("undecided") else "VIOLATED")
    print(f"  branch and bound (distance >= {1e3 * threshold:.1f} mm): {verdict}, {result['cells']} cells, "
          f"{time.perf_counter() - t0:.1f} s; smallest distance seen {1e3 * result['min_seen']:.2f} mm "
          f"({result['pair'][0]} - {result['pair'][1]}) at {np.round(result['argmin'], 3).tolist()}"
          + (f"; certified lower bound {1e3 * result['bound']:.2f} mm" if result["ok"] else ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.02, help="grid step of step 1 [rad]")
    parser.add_argument("--clearance", type=float, default=0.005, help="clearance on the grid [m]")
    parser.add_argument("--certify", type=float, default=0.004, help="distance certified in the whole box [m]")
    parser.add_argument("--stand-margin", type=float, default=0.3, help="margin around the standing pose [rad]")
    parser.add_argument("--stop-margin", type=float, default=0.1, help="margin from the mechanical stops [rad]")
    parser.add_argument("--knee-max", type=float, default=-0.2, help="largest knee angle allowed [rad]")
    parser.add_argument("--samples", type=int, default=4000, help="random samples per box for the statistics")
    args = parser.parse_args()

    checker = SelfCollisionChecker()
    print(f"{len(checker.pairs)} checked pairs of shapes; joints {checker.joint_names}")
    limit = MECHANICAL - args.stop_margin
    hips = np.round(np.arange(-limit, limit + 1e-9, args.step), 6)
    knees = np.round(np.arange(-limit, args.knee_max + 1e-9, args.step), 6)
    t0 = time.perf_counter()
    front_map, hind_map = leg_maps(checker, hips, knees)
    print(f"step 1: {hips.size} x {knees.size} grid per leg pair in {time.perf_counter() - t0:.1f} s")

    lower, upper = np.empty(4), np.empty(4)
    for leg, dist_map in ((0, front_map), (1, hind_map)):
        stand = STAND[2 * leg:2 * leg + 2]
        h0, h1, k0, k1 = largest_box(dist_map >= args.clearance, hips, knees, stand, args.stand_margin)
        lower[2 * leg:2 * leg + 2], upper[2 * leg:2 * leg + 2] = (h0, k0), (h1, k1)
        print(f"step 2 ({'front' if leg == 0 else 'hind'}): hip [{h0:+.2f}, {h1:+.2f}], knee [{k0:+.2f}, {k1:+.2f}]"
              f" rad, area {(h1 - h0) * (k1 - k0):.2f} rad^2")

    # Step 3: certify the 4D product; shrink the offending bound until it holds.
    while True:
        result = certify(checker, lower, upper, args.certify)
        if result["ok"]:
            break
        q = result["argmin"]
        # Shrink the bound nearest to the offending configuration (relative to the box size).
        rel = np.concatenate([(q - lower), (upper - q)]) / np.tile(upper - lower, 2)
        k = int(np.argmin(rel))
        if k < 4:
            lower[k] = min(q[k] + args.step, STAND[k] - args.stand_margin)
        else:
            upper[k - 4] = max(q[k - 4] - args.step, STAND[k - 4] + args.stand_margin)
        print(f"step 3: {result['pair']} at {np.round(q, 3).tolist()} ({1e3 * result['min_seen']:.1f} mm): "
              f"{'lower' if k < 4 else 'upper'} bound of {checker.joint_names[k % 4]} shrunk")

    lower, upper = np.ceil(lower * 100 - 1e-6) / 100, np.floor(upper * 100 + 1e-6) / 100
    describe("derived box (rounded inwards to 0.01 rad)", checker, lower, upper, args.samples, args.certify)
    describe("paper-like box", checker, *PAPER_LIKE, args.samples, 0.0)
    print("\nCOLLISION_FREE_LOWER =", tuple(float(x) for x in lower))
    print("COLLISION_FREE_UPPER =", tuple(float(x) for x in upper))


if __name__ == "__main__":
    main()
