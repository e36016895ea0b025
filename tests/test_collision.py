"""Self-collision checker and the default joint box derived from it (tools/derive_joint_box.py)."""

from __future__ import annotations

import itertools
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from cheetah_ocp.collision import (
    CLEARANCE,
    COLLISION_FREE_LOWER,
    COLLISION_FREE_UPPER,
    SelfCollisionChecker,
    collision_checker,
)
from cheetah_ocp.exceptions import ModelError
from cheetah_ocp.model import DEFAULT_URDF, load_planar_model

STAND = np.array([0.778, -1.578, 0.778, -1.578])  # front hip, front knee, hind hip, hind knee [rad]
LOWER, UPPER = np.array(COLLISION_FREE_LOWER), np.array(COLLISION_FREE_UPPER)
PAPER_LOWER, PAPER_UPPER = np.array([-1.5, -2.6, -1.5, -2.6]), np.array([1.5, -0.4, 1.5, -0.4])
LEGS = ("fl", "fr", "hl", "hr")


@pytest.fixture(scope="module")
def checker() -> SelfCollisionChecker:
    return SelfCollisionChecker()


def _corners(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    return np.array([np.where(bits, upper, lower) for bits in itertools.product([False, True], repeat=4)])


def _edges(lower: np.ndarray, upper: np.ndarray, n: int = 9) -> np.ndarray:
    points = []
    for corner in _corners(lower, upper):
        for axis in range(4):
            if corner[axis] == lower[axis]:
                for t in np.linspace(0.0, 1.0, n)[1:-1]:
                    p = corner.copy()
                    p[axis] = lower[axis] + t * (upper[axis] - lower[axis])
                    points.append(p)
    return np.array(points)


def _independent_legs(lower: np.ndarray, upper: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Each leg pair over a grid of its box while the other sits at each corner of its own."""
    points = []
    for moving, still in ((slice(0, 2), slice(2, 4)), (slice(2, 4), slice(0, 2))):
        hips = np.linspace(lower[moving][0], upper[moving][0], 13)
        knees = np.linspace(lower[moving][1], upper[moving][1], 13)
        for corner in itertools.product(*zip(lower[still], upper[still], strict=True)):
            for h, k in itertools.product(hips, knees):
                p = np.empty(4)
                p[moving], p[still] = (h, k), corner
                points.append(p)
    # The hips at their bounds (front low with hind high, and so on), the knees anywhere.
    for front_hip, hind_hip in itertools.product((lower[0], upper[0]), (lower[2], upper[2])):
        knees = rng.uniform(lower[[1, 3]], upper[[1, 3]], size=(150, 2))
        points += [np.array([front_hip, kf, hind_hip, kh]) for kf, kh in knees]
    return np.array(points)


def test_pairs_cover_the_bodies_and_skip_adjacent_ones(checker):
    pairs = {tuple(sorted(p)) for p in checker.pairs}
    trunk_body = {"trunk", *(f"{leg}_abad_link" for leg in LEGS)}
    for leg in LEGS:
        lower_leg = {f"{leg}_shank", f"{leg}_foot", f"{leg}_boot"}
        # Adjacent: the thigh to the trunk body (hip joint) and to its own lower leg (knee).
        assert not any({a, b} <= trunk_body | {f"{leg}_thigh"} for a, b in pairs)
        assert not any({a, b} <= lower_leg | {f"{leg}_thigh"} for a, b in pairs)
        # Not adjacent: the lower leg against the trunk, every ab/ad link and hip module.
        for link, body in itertools.product(lower_leg, trunk_body):
            assert tuple(sorted((link, body))) in pairs
    for front, hind in (("fl", "hl"), ("fr", "hr")):  # front against hind, every link
        for a, b in itertools.product(("thigh", "shank", "foot", "boot"), repeat=2):
            assert tuple(sorted((f"{front}_{a}", f"{hind}_{b}"))) in pairs
    assert ("fl_boot", "fr_boot") in pairs  # left against right


def test_standing_pose_is_free(checker):
    assert checker.colliding_pairs(STAND) == []
    assert checker.min_distance(STAND) > 0.05


def test_default_box_holds_the_standing_pose_inside_the_mechanical_range():
    planar = load_planar_model()
    assert np.all(planar.joint_lower < LOWER) and np.all(planar.joint_upper > UPPER)
    assert np.all(LOWER <= STAND - 0.3) and np.all(STAND + 0.3 <= UPPER)
    assert np.all(UPPER[[1, 3]] < 0.0)  # knees stay bent one way


def test_default_box_is_free_at_corners_edges_and_samples(checker):
    rng = np.random.default_rng(20240521)
    samples = np.vstack([_corners(LOWER, UPPER), _edges(LOWER, UPPER), _independent_legs(LOWER, UPPER, rng),
                         rng.uniform(LOWER, UPPER, size=(3000, 4))])
    distances = np.array([checker.min_distance(q) for q in samples])
    worst = samples[int(np.argmin(distances))]
    assert distances.min() >= CLEARANCE, (worst, checker.closest_pair(worst))
    assert all(checker.colliding_pairs(q) == [] for q in _corners(LOWER, UPPER))


def test_default_box_is_certified_free(checker):
    certificate = checker.certify_box(LOWER, UPPER, CLEARANCE)
    assert certificate.free and certificate.decided
    assert certificate.lower_bound >= CLEARANCE
    assert certificate.closest_distance >= CLEARANCE


@pytest.mark.parametrize(
    ("joints", "expected"),
    [
        # A knee folded past its mechanical range: the foot into its own hip module.
        ([0.778, -3.0, 0.778, -1.578], {("fl_abad_link", "fl_foot"), ("fr_abad_link", "fr_foot")}),
        ([0.778, -1.578, 0.778, -3.0], {("hl_abad_link", "hl_foot"), ("hr_abad_link", "hr_foot")}),
        # A hind shank swung forward under the trunk: the boot into the trunk.
        ([0.778, -1.578, 0.0, -2.5], {("hl_boot", "trunk"), ("hr_boot", "trunk")}),
        # A front leg swung back over the hind hip: its boot into the hind hip module and thigh.
        ([2.0, -1.0, 0.778, -1.578], {("fl_boot", "hl_abad_link"), ("fl_boot", "hl_thigh")}),
        # Front and hind boots swung into each other under the trunk.
        ([1.1, -0.4, 0.46, -1.864], {("fl_boot", "hl_boot"), ("fr_boot", "hr_boot")}),
        # Both legs straight and horizontal, towards each other: thigh into thigh.
        ([1.57, 0.0, -1.57, 0.0], {("fl_thigh", "hl_thigh"), ("fr_thigh", "hr_thigh")}),
    ],
)
def test_known_collisions_are_reported_with_their_links(checker, joints, expected):
    joints = np.array(joints)
    hits = set(checker.colliding_pairs(joints))
    assert expected <= hits, hits
    assert checker.min_distance(joints) < 0.0
    assert checker.closest_pair(joints)[1] < 0.0


def test_paper_like_box_is_not_free(checker):
    rng = np.random.default_rng(1)
    samples = np.vstack([_corners(PAPER_LOWER, PAPER_UPPER), rng.uniform(PAPER_LOWER, PAPER_UPPER, size=(400, 4))])
    colliding = [q for q in samples if checker.min_distance(q) < 0.0]
    assert len(colliding) > 0.2 * len(samples)
    # Its corners: hind hip forward with a straight knee drives the hind boot into the trunk;
    # front hip back with hind hip forward crosses the legs (thigh into shank).
    assert ("hl_boot", "trunk") in checker.colliding_pairs(np.array([-1.5, -2.6, -1.5, -0.4]))
    assert ("fl_thigh", "hl_shank") in checker.colliding_pairs(np.array([1.5, -0.4, -1.5, -0.4]))


def test_margin_counts_close_pairs(checker):
    pair, distance = checker.closest_pair(STAND)
    assert checker.colliding_pairs(STAND, margin=distance - 1e-3) == []
    assert tuple(sorted(pair)) in checker.colliding_pairs(STAND, margin=distance + 1e-3)
    with pytest.raises(ModelError, match="margin must be a finite number >= 0"):
        checker.colliding_pairs(STAND, margin=-0.01)


def test_closest_pair_is_the_smallest_of_all_distances(checker):
    rng = np.random.default_rng(3)
    for q in [STAND, *rng.uniform(-2.6, 2.6, size=(200, 4))]:
        distances = checker.distances(q)
        pair, distance = checker.closest_pair(q)
        # coal's distance of one configuration differs by up to about 1 um from call to call
        # (measured), and mirrored legs tie: the pair returned is one within that of the smallest
        of_pair = min(d for p, d in zip(checker.pairs, distances, strict=True) if p == pair)
        assert distance == pytest.approx(distances.min(), abs=1e-5)
        assert of_pair == pytest.approx(distances.min(), abs=1e-5)
        assert checker.min_distance(q) == pytest.approx(distances.min(), abs=1e-5)


def test_left_and_right_legs_are_mirror_images(checker):
    q = np.array([0.3, -1.2, 1.4, -0.7])
    d: dict[tuple[str, str], float] = {}  # per pair of links, the closest of their shapes
    for pair, value in zip(checker.pairs, checker.distances(q), strict=True):
        d[pair] = min(d.get(pair, np.inf), value)

    def mirror(name: str) -> str:
        return name.replace("fl_", "FR_").replace("fr_", "fl_").replace("FR_", "fr_") \
                   .replace("hl_", "HR_").replace("hr_", "hl_").replace("HR_", "hr_")

    for (a, b), value in d.items():
        other = d.get((mirror(a), mirror(b)), d.get((mirror(b), mirror(a))))
        assert other == pytest.approx(value, abs=1e-6)


def test_rate_bounds_bound_the_change_of_distance(checker):
    rng = np.random.default_rng(7)
    rates = checker.rate_bounds
    assert rates.shape == (len(checker.pairs), 4) and np.all(rates >= 0.0)
    for _ in range(100):
        q = rng.uniform(-2.6, 2.6, size=4)
        dq = rng.uniform(-0.05, 0.05, size=4)
        change = np.abs(checker.distances(q + dq) - checker.distances(q))
        assert np.all(change <= rates @ np.abs(dq) + 1e-6)


def test_malformed_input_is_refused(checker, tmp_path):
    with pytest.raises(ModelError, match=r"joints must have shape \(4,\), got \(3,\)"):
        checker.min_distance(np.zeros(3))
    with pytest.raises(ModelError, match="joints must be finite, got 1 non-finite values"):
        checker.colliding_pairs(np.array([0.0, np.nan, 0.0, 0.0]))
    with pytest.raises(ModelError, match="joints must be real numbers, got dtype <U"):
        checker.distances(["0", "0", "0", "0"])
    with pytest.raises(ModelError, match="margin must be a finite number >= 0, got 'x'"):
        checker.colliding_pairs(STAND, "x")
    with pytest.raises(ModelError, match="clearance must be a finite number >= 0"):
        checker.certify_box(LOWER, UPPER, clearance=float("nan"))
    with pytest.raises(ModelError, match="min_half_width must be a positive finite number"):
        checker.certify_box(LOWER, UPPER, min_half_width=0.0)
    with pytest.raises(ModelError, match=r"max_cells must be an integer >= 1, got 1\.5"):
        checker.certify_box(LOWER, UPPER, max_cells=1.5)
    with pytest.raises(ModelError, match="lower <= upper"):
        checker.certify_box(UPPER, LOWER)
    with pytest.raises(ModelError, match="urdf must be a file path or None, got list"):
        collision_checker(["/tmp"])
    with pytest.raises(ModelError, match="not found"):
        SelfCollisionChecker(tmp_path / "missing.urdf")
    root = ET.parse(DEFAULT_URDF).getroot()
    for link in root.iter("link"):
        for collision in link.findall("collision"):
            link.remove(collision)
    bare = tmp_path / "bare.urdf"
    ET.ElementTree(root).write(bare)
    with pytest.raises(ModelError, match="no collision geometry"):
        SelfCollisionChecker(bare)
