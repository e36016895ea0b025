"""Self-collision of the sagittal configurations of a quadruped.

The check runs on the 3D model and the URDF's collision geometry (boxes,
cylinders and spheres, through Pinocchio and coal), in the configurations that
the sagittal model can reach: trunk at the origin, ab/ad joints at zero, and each
left/right pair of joints at the same angle. Self-collision does not depend on
the trunk's position or pitch, so a configuration is just the sagittal joint
angles ``[front_hip, front_knee, hind_hip, hind_knee]`` [rad].

Which pairs of bodies are checked: every pair of links that are not adjacent.
Adjacent links share a joint (parent and child); the trunk and the locked ab/ad
links count as one body, so a thigh (child of an ab/ad link through its hip
joint) is adjacent to the whole trunk body, and a shank with its rigidly attached
foot and boot is adjacent to its own thigh only. Checked are thus, among others,
the shank, foot and boot of every leg against the trunk, the ab/ad housings and
every hip module, and every link of one leg against every link of the others
(front against hind, left against right).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from cheetah_ocp.checks import check_count, check_nonnegative, check_positive, checked_array
from cheetah_ocp.exceptions import ModelError
from cheetah_ocp.model import MINI_CHEETAH, SagittalSpec, load_robot_model, urdf_path

#: Link names as reported in a pair: ``(link, link)``, in the geometry's order.
LinkPair = tuple[str, str]

#: The collision-free joint box [rad] (``JOINT_BOXES["collision_free"]``, the default cold
#: start's first stage), in the order (front_hip, front_knee, hind_hip, hind_knee): the box
#: that ``tools/derive_joint_box.py`` derives from the URDF's collision geometry (largest 4D
#: volume free of self-collision that holds the standing pose (0.778, -1.578) with 0.3 rad on
#: every side, inside the mechanical +-2.6 rad less 0.1 rad, knees kept bent below -0.2 rad).
#: Its smallest distance between non-adjacent links is 7.9 mm (certified >= 7.4 mm);
#: ``tests/test_collision.py`` checks >= ``CLEARANCE``.
COLLISION_FREE_LOWER: tuple[float, float, float, float] = (-2.5, -2.5, 0.45, -2.46)
COLLISION_FREE_UPPER: tuple[float, float, float, float] = (1.11, -1.1, 2.5, -0.2)
#: Clearance between non-adjacent links [m]: the collision-free box keeps it everywhere, the
#: self-collision constraint at every node.
CLEARANCE = 0.005


@dataclass(frozen=True)
class BoxCertificate:
    """Verdict of ``SelfCollisionChecker.certify_box`` on a box of joint angles.

    Attributes:
        free: the whole box keeps the clearance (proved, not sampled).
        decided: False when the search stopped (cell or budget limit) without a verdict;
            ``free`` is then False too.
        lower_bound: a certified lower bound of the distance in the box when ``free`` [m], else -inf.
        closest_distance: smallest distance evaluated [m]; when the box is decided and not
            free, a configuration that violates the clearance.
        closest_pair: the links of ``closest_distance``.
        closest_joints: the joint angles of ``closest_distance`` [rad].
        cells: number of boxes evaluated.
    """

    free: bool
    decided: bool
    lower_bound: float
    closest_distance: float
    closest_pair: LinkPair
    closest_joints: np.ndarray
    cells: int


class SelfCollisionChecker:
    """Distances between the non-adjacent links of a quadruped in its sagittal configurations.

    Args:
        urdf: path of the URDF with the collision geometry; the packaged Mini
            Cheetah when None.
        spec: how the URDF reduces to the sagittal plane (locked joints and
            left/right pairs); the Mini Cheetah's by default.

    Raises:
        ModelError: the URDF is missing or malformed, a joint of ``spec`` is missing,
            or the URDF has no collision geometry.
    """

    def __init__(self, urdf: str | Path | None = None, spec: SagittalSpec = MINI_CHEETAH) -> None:
        path = urdf_path(urdf)
        self._model = load_robot_model(path, "hardware", spec)
        try:
            self._geom = pin.buildGeomFromUrdf(self._model, str(path), pin.GeometryType.COLLISION)
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"{path}: cannot read the collision geometry ({exc})") from None
        if self._geom.ngeoms == 0:
            raise ModelError(f"{path}: the URDF has no collision geometry")
        self._joint_names = tuple(name for name, _, _ in spec.pairs)
        self._q_index = self._configuration_map(spec)
        groups = self._body_groups(spec)
        links = [self._model.frames[g.parentFrame].name for g in self._geom.geometryObjects]
        pairs: list[LinkPair] = []
        for i in range(self._geom.ngeoms):
            for j in range(i + 1, self._geom.ngeoms):
                if self._adjacent(groups, self._geom.geometryObjects[i].parentJoint,
                                  self._geom.geometryObjects[j].parentJoint):
                    continue
                self._geom.addCollisionPair(pin.CollisionPair(i, j))
                pairs.append((links[i], links[j]))
        self._pairs = tuple(pairs)
        self._rates = self._rate_bounds(spec)
        self._data = self._model.createData()
        self._geom_data = pin.GeometryData(self._geom)

    # -- set-up ---------------------------------------------------------------------------

    def _joint(self, name: str) -> int:
        if not self._model.existJointName(name):
            raise ModelError(f"model '{self._model.name}' has no joint '{name}'")
        return self._model.getJointId(name)

    def _configuration_map(self, spec: SagittalSpec) -> list[tuple[int, int]]:
        """Index in q of the left and right joint of each sagittal joint."""
        for name in spec.locked:
            self._joint(name)
        return [(self._model.idx_qs[self._joint(left)], self._model.idx_qs[self._joint(right)])
                for _, left, right in spec.pairs]

    def _body_groups(self, spec: SagittalSpec) -> dict[int, int]:
        """Rigid body of each joint: the root and the locked joints are one body (id 1)."""
        locked = {self._joint(name) for name in spec.locked}
        groups: dict[int, int] = {0: 0}
        for jid in range(1, self._model.njoints):
            parent = self._model.parents[jid]
            groups[jid] = 1 if jid == 1 or (jid in locked and groups[parent] == 1) else jid
        return groups

    def _rate_bounds(self, spec: SagittalSpec) -> np.ndarray:
        """Upper bound of |d distance / d angle| [m/rad] per pair and sagittal joint.

        A shape moved by a joint moves no faster than its farthest point from the
        joint's origin: the lengths of the joint offsets down the chain, plus the
        offset of the shape's bounding sphere and its radius. Both shapes of a pair
        may move; their speeds add.
        """
        sagittal = {self._joint(name): k for k, (_, left, right) in enumerate(spec.pairs) for name in (left, right)}
        reach = np.zeros((self._geom.ngeoms, len(spec.pairs)))
        for g, obj in enumerate(self._geom.geometryObjects):
            obj.geometry.computeLocalAABB()
            arm = (np.linalg.norm(obj.placement.act(np.asarray(obj.geometry.aabb_center)))
                   + obj.geometry.aabb_radius)
            jid = obj.parentJoint
            while jid > 0:
                if jid in sagittal:
                    reach[g, sagittal[jid]] = max(reach[g, sagittal[jid]], arm)
                arm += np.linalg.norm(self._model.jointPlacements[jid].translation)
                jid = self._model.parents[jid]
        rates = [reach[pair.first] + reach[pair.second] for pair in self._geom.collisionPairs]
        return np.array(rates).reshape(len(rates), len(spec.pairs))

    def _adjacent(self, groups: dict[int, int], a: int, b: int) -> bool:
        ga, gb = groups[a], groups[b]
        if ga == gb:
            return True
        parent_of = {g: groups[self._model.parents[g]] for g in (ga, gb) if g > 1}
        return parent_of.get(ga) == gb or parent_of.get(gb) == ga

    # -- queries --------------------------------------------------------------------------

    @property
    def model(self) -> pin.Model:
        """The 3D Pinocchio model (free-flyer root) whose geometry is checked."""
        return self._model

    @property
    def geometry(self) -> pin.GeometryModel:
        """The collision geometry, with the checked pairs."""
        return self._geom

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Sagittal joint names, in the order of the ``joints`` argument."""
        return self._joint_names

    @property
    def pairs(self) -> tuple[LinkPair, ...]:
        """Checked pairs of links, one entry per pair of collision shapes, in the order of ``distances``."""
        return self._pairs

    @property
    def rate_bounds(self) -> np.ndarray:
        """Upper bounds of how fast each pair's distance changes with each joint [m/rad].

        Shape (len(pairs), n_joints); entry (p, i) bounds |d distance_p / d joints_i|
        (0 when joint i moves neither link of pair p). A distance ``d`` at the centre
        of a box of half-widths ``w`` [rad] is thus at least ``d - rate_bounds[p] @ w``
        anywhere in the box, which lets a search certify a whole box.
        """
        return self._rates.copy()

    def configuration(self, joints: np.ndarray) -> np.ndarray:
        """Return the 3D configuration q for sagittal joint angles.

        Args:
            joints: sagittal joint angles [rad], shape (n_joints,).

        Returns:
            q of the 3D model: trunk at the origin and level, ab/ad at 0, each left
            and right joint at its pair's angle.

        Raises:
            ModelError: ``joints`` is not an array of that shape of finite real numbers.
        """
        joints = checked_array("joints", joints, (len(self._q_index),), ModelError)
        q = pin.neutral(self._model)
        for angle, (left, right) in zip(joints, self._q_index, strict=True):
            q[left] = q[right] = angle
        return q

    def distances(self, joints: np.ndarray) -> np.ndarray:
        """Return the distance of each checked pair (see ``pairs``) [m].

        Args:
            joints: sagittal joint angles [rad], shape (n_joints,).

        Returns:
            Distances [m], shape (len(pairs),); negative when the shapes overlap
            (an estimate of the penetration depth).
        """
        pin.computeDistances(self._model, self._data, self._geom, self._geom_data, self.configuration(joints))
        return np.array([r.min_distance for r in self._geom_data.distanceResults])

    def min_distance(self, joints: np.ndarray) -> float:
        """Return the smallest distance between non-adjacent links [m], negative when some overlap.

        Args:
            joints: sagittal joint angles [rad], shape (n_joints,).
        """
        return self.closest_pair(joints)[1]

    def closest_pair(self, joints: np.ndarray) -> tuple[LinkPair, float]:
        """Return the closest pair of links and its distance [m] (the first of equals, as ``np.argmin``).

        Reads only that pair's result: Pinocchio returns its index, and reading all of
        ``distances`` takes longer than computing them.

        Args:
            joints: sagittal joint angles [rad], shape (n_joints,).
        """
        k = pin.computeDistances(self._model, self._data, self._geom, self._geom_data, self.configuration(joints))
        return self._pairs[k], float(self._geom_data.distanceResults[k].min_distance)

    def colliding_pairs(self, joints: np.ndarray, margin: float = 0.0) -> list[LinkPair]:
        """Return the pairs of links that touch or overlap, or come closer than ``margin``.

        Args:
            joints: sagittal joint angles [rad], shape (n_joints,).
            margin: clearance below which a pair counts as colliding [m], >= 0.

        Returns:
            Distinct ``(link, link)`` pairs, sorted; empty when the configuration is free.

        Raises:
            ModelError: ``margin`` is not a finite number >= 0, or ``joints`` is malformed.
        """
        check_nonnegative(ModelError, margin=margin)
        q = self.configuration(joints)
        for request in self._geom_data.collisionRequests:
            request.security_margin = margin
        pin.computeCollisions(self._model, self._data, self._geom, self._geom_data, q, False)
        hits = {tuple(sorted(pair)) for pair, result in zip(self._pairs, self._geom_data.collisionResults,
                                                               strict=True) if result.isCollision()}
        return sorted(hits)  # type: ignore[arg-type]

    def certify_box(self, lower: np.ndarray, upper: np.ndarray, clearance: float = 0.0,
                    min_half_width: float = 1e-3, max_cells: int = 400_000) -> BoxCertificate:
        """Prove that every configuration in a box keeps a clearance, by branch and bound.

        A box whose centre has pair distances ``d`` is free of contact closer than
        ``d - rate_bounds @ half_widths`` (see ``rate_bounds``); boxes that this does not
        settle are halved along the joint that matters most, until each is settled,
        or one has a centre closer than ``clearance`` (a violation: the search stops);
        a box that cannot be split further leaves the verdict undecided.

        Args:
            lower: lower joint angles of the box [rad], shape (n_joints,).
            upper: upper joint angles of the box [rad], shape (n_joints,), >= lower.
            clearance: distance to keep between non-adjacent links [m].
            min_half_width: smallest half-width of a box along a joint [rad].
            max_cells: budget of boxes to evaluate.

        Returns:
            The verdict, with the closest configuration seen.

        Raises:
            ModelError: the bounds are not two arrays of joint angles with lower <= upper,
                ``clearance`` is not a finite number >= 0, ``min_half_width`` not positive or
                ``max_cells`` not an integer >= 1.
        """
        n = len(self._q_index)
        lower, upper = checked_array("lower", lower, (n,), ModelError), checked_array("upper", upper, (n,), ModelError)
        if np.any(upper < lower):
            raise ModelError(f"need lower <= upper, got {lower.tolist()} and {upper.tolist()}")
        check_nonnegative(ModelError, clearance=clearance)
        check_positive(ModelError, min_half_width=min_half_width)
        check_count("max_cells", max_cells, 1, ModelError)
        stack = [(lower, upper)]
        closest: tuple[float, LinkPair, np.ndarray] = (np.inf, ("", ""), lower)
        bound, cells, unsettled = np.inf, 0, False

        def verdict(free: bool, decided: bool) -> BoxCertificate:
            return BoxCertificate(free, decided, bound if free else -np.inf, closest[0], closest[1], closest[2], cells)

        while stack:
            lo, hi = stack.pop()
            centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
            d = self.distances(centre)
            cells += 1
            k = int(np.argmin(d))
            if d[k] < closest[0]:
                closest = (float(d[k]), self._pairs[k], centre)
            if d[k] < clearance:
                return verdict(False, True)
            lower_bounds = d - self._rates @ half
            worst = int(np.argmin(lower_bounds))
            if lower_bounds[worst] >= clearance:
                bound = min(bound, float(lower_bounds[worst]))
                continue
            if cells >= max_cells:
                return verdict(False, False)
            axis = int(np.argmax(self._rates[worst] * half))
            if half[axis] < min_half_width:
                unsettled = True  # go on: another box may still show a violation
                continue
            first_hi, second_lo = hi.copy(), lo.copy()
            first_hi[axis] = second_lo[axis] = centre[axis]
            stack += [(lo, first_hi), (second_lo, hi)]
        return verdict(not unsettled, not unsettled)


def collision_checker(urdf: str | Path | None = None) -> SelfCollisionChecker:
    """The checker of a URDF with the Mini Cheetah's sagittal spec, built once per process and file.

    Args:
        urdf: path of the URDF; the packaged Mini Cheetah when None.

    Raises:
        ModelError: ``urdf`` is not a path or None, or as ``SelfCollisionChecker``.
    """
    return _checker(urdf_path(urdf))  # checked before the cache, which needs a hashable key


@functools.lru_cache(maxsize=4)
def _checker(urdf: Path) -> SelfCollisionChecker:
    return SelfCollisionChecker(urdf)
