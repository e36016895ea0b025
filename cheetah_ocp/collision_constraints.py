"""Self-collision as smooth constraints on the sagittal joint angles, in CasADi.

The optimizer cannot call coal, so this module builds, from the same URDF
collision geometry that ``collision.SelfCollisionChecker`` checks, CasADi
expressions ``B(q)``, one per pair of bodies, with the guarantee: the distance
between any two links of those bodies is at least ``min(B(q), clearance)``. So a
trajectory that keeps ``B >= clearance`` keeps every pair at least ``clearance``
apart. (``B`` itself is not a lower bound of the distance where it exceeds the
clearance: shapes farther apart in y than the clearance, and the parts of round
shapes outside the slab that matters, are left out.) How:

1. Every link moves in the sagittal (x, z) plane and keeps its y extent, so a
   shape is replaced by the prism along y over its section: boxes and cylinders
   about the y axis stay as they are, a cylinder across y becomes the box around
   it, a sphere the cylinder around it. Prisms whose y intervals overlap are as
   far apart as their sections; shapes farther apart in y than the clearance
   need no constraint. Of a sphere or a cylinder across y only the slab within
   the clearance of the other shape's y interval counts, so its section is the
   widest chord over that slab (the trunk's motor housings reach the boots' y
   by 2 mm only, where they are 29 mm high instead of 48).
2. Of each pair of sections, the one that needs fewer is covered by discs (a
   rectangle by a row of discs along its long axis, at most ``max_excess``
   outside it), and the bound is the smallest signed distance from the other
   section (a rectangle, or a disc) to these discs. Past a rectangle's short ends
   the discs bulge out (by up to 19 mm for a boot), so between two rectangles the
   bound is the larger of that one and the largest gap between their projections
   on the four edge normals (separating axes), exact where a corner meets an edge.
3. The terms of all shape pairs between two bodies (trunk, front thigh, front
   lower leg, hind thigh, hind lower leg) become one number by a soft minimum,
   which lies below the true minimum (by at most ``log(terms) / sharpness``).

Bodies that share a joint (the trunk and a thigh, a thigh and its lower leg) are
not constrained, as in the checker. Left and right legs have the same section,
so the right side adds no constraint. ``tests/test_collision_constraints.py``
checks the kinematics against Pinocchio, the bounds against coal, and their
derivatives against finite differences.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import coal
import numpy as np
import pinocchio as pin

from cheetah_ocp.collision import SelfCollisionChecker
from cheetah_ocp.exceptions import ModelError
from cheetah_ocp.model import MINI_CHEETAH, SagittalSpec, urdf_path

#: Guard of the square roots at zero distance [m]: the bound is lowered by at most this.
_EPS = 1e-6
#: Smoothing of the separating-axis bound: of a projected unit vector, and of distances [m].
_AXIS_EPS = 1e-3
_GAP_EPS = 1e-4


@dataclass(frozen=True)
class _Section:
    """Sagittal section of one collision shape, in its joint's frame.

    ``half`` = half sizes along the frame's x and z after rotating by ``angle``
    about y [m] ((0, 0) for a disc), ``radius`` rounds it (a disc's radius) [m].
    """

    body: int  # index into the body names
    joint: int  # Pinocchio joint id the shape hangs from
    centre: tuple[float, float]
    angle: float
    half: tuple[float, float]
    radius: float
    y: tuple[float, float]  # y interval in the trunk frame [m]
    round_y: tuple[float, float] | None = None  # (y of the centre, radius) of a sphere or a cylinder across y
    anchor: tuple[float, float] = (0.0, 0.0)  # (x, z) of the joint's origin at zero angles, trunk frame [m]

    def within(self, low: float, high: float) -> _Section:
        """The section of the part of the shape between y = low and y = high.

        A sphere or a cylinder across y is narrower away from its centre plane:
        the widest chord over the slab is the section of that part.
        """
        if self.round_y is None:
            return self
        centre, radius = self.round_y
        gap = 0.0 if low <= centre <= high else min(abs(low - centre), abs(high - centre))
        width = math.sqrt(max(radius**2 - gap**2, 0.0))
        if self.is_disc:
            return dataclasses.replace(self, radius=width)
        return dataclasses.replace(self, half=(width, self.half[1]))

    @property
    def is_disc(self) -> bool:
        """The section is a disc (a sphere's, or a cylinder's about y), not a rectangle."""
        return self.half == (0.0, 0.0)

    def planar(self) -> tuple:
        """What the constraint sees of the section (left and right legs coincide)."""
        return self.body, self.anchor, self.centre, self.angle, self.half, self.radius


def _angle_about_y(rotation: np.ndarray, what: str) -> float:
    if not np.allclose(rotation[:, 1], [0.0, 1.0, 0.0], atol=1e-9):
        raise ModelError(f"{what} is not a rotation about the sagittal normal y")
    return math.atan2(rotation[0, 2], rotation[0, 0])


def _section(obj: pin.GeometryObject, body: int, y0: float) -> _Section:
    """Planar section of a box, cylinder or sphere and its y interval."""
    shape, placement = obj.geometry, obj.placement
    rotation, t = placement.rotation, placement.translation
    centre = (float(t[0]), float(t[2]))
    if isinstance(shape, coal.Sphere):
        return _Section(body, obj.parentJoint, centre, 0.0, (0.0, 0.0), shape.radius,
                        (y0 + t[1] - shape.radius, y0 + t[1] + shape.radius), (y0 + t[1], shape.radius))
    if isinstance(shape, coal.Box):
        hx, hy, hz = shape.halfSide
        angle = _angle_about_y(rotation, f"box '{obj.name}'")
        return _Section(body, obj.parentJoint, centre, angle, (hx, hz), 0.0, (y0 + t[1] - hy, y0 + t[1] + hy))
    if isinstance(shape, coal.Cylinder):
        axis = rotation[:, 2]
        r, h = shape.radius, shape.halfLength
        if abs(abs(axis[1]) - 1.0) < 1e-9:  # about y: a disc
            return _Section(body, obj.parentJoint, centre, 0.0, (0.0, 0.0), r, (y0 + t[1] - h, y0 + t[1] + h))
        if abs(axis[1]) < 1e-9:  # across y: the box around it, long side along the axis
            angle = math.atan2(axis[0], axis[2])
            return _Section(body, obj.parentJoint, centre, angle, (r, h), 0.0, (y0 + t[1] - r, y0 + t[1] + r),
                            (y0 + t[1], r))
    raise ModelError(f"collision shape '{obj.name}' ({type(shape).__name__}) is not supported by the "
                     "collision constraints (boxes, spheres, cylinders along or across y are)")


def _rotate(angle, x, z):
    c, s = ca.cos(angle), ca.sin(angle)
    return c * x + s * z, -s * x + c * z


def _cover(section: _Section, max_excess: float) -> list[tuple[tuple[float, float], float]]:
    """Discs (centre in the joint frame, radius) covering a section, at most max_excess outside it."""
    if section.is_disc:
        return [(section.centre, section.radius)]
    hx, hz = section.half
    short, long_ = min(hx, hz), max(hx, hz)
    n = max(1, math.ceil(long_ / math.sqrt(2 * short * max_excess + max_excess ** 2)))
    radius = math.hypot(short, long_ / n) + section.radius
    discs = []
    for i in range(n):
        offset = -long_ + long_ / n * (2 * i + 1)
        ox, oz = (offset, 0.0) if hx >= hz else (0.0, offset)
        dx, dz = _rotate(section.angle, ox, oz)
        discs.append(((section.centre[0] + float(dx), section.centre[1] + float(dz)), radius))
    return discs


class CollisionConstraints:
    """Smooth lower bounds of the distances between a quadruped's bodies, per sagittal joint angles.

    Args:
        urdf: URDF with the collision geometry; the packaged Mini Cheetah when None.
        spec: how the URDF reduces to the sagittal plane.
        clearance: the distance the optimizer will keep [m]; shape pairs farther apart
            than this along y get no constraint.
        sharpness: of the soft minimum [1/m]; it lies at most log(terms)/sharpness
            below the smallest term.
        max_excess: how far a covering disc may reach outside its shape [m].

    Attributes:
        pairs: the constrained pairs of bodies, in the order of ``distance``'s output.
        distance: CasADi Function ``joints (4) -> B (len(pairs))`` [rad] -> [m]; the links
            of a pair are at least ``min(B, clearance)`` apart.
        terms: number of disc-to-shape terms per pair.

    Raises:
        ModelError: the URDF is missing or malformed, has no collision geometry, or
            has a shape or joint that does not move in the sagittal plane.
    """

    def __init__(self, urdf: str | Path | None = None, spec: SagittalSpec = MINI_CHEETAH,
                 clearance: float = 0.005, sharpness: float = 2000.0, max_excess: float = 1.5e-3) -> None:
        if not clearance >= 0.0:
            raise ModelError(f"clearance must be >= 0 m, got {clearance}")
        path = urdf_path(urdf)
        checker = SelfCollisionChecker(path, spec)  # loads and checks the model and its collision geometry
        model, geom = checker.model, checker.geometry
        self._model = model
        self._sagittal = {model.getJointId(j): k for k, (_, left, right) in enumerate(spec.pairs)
                          for j in (left, right)}
        loose = [model.names[j] for j in range(2, model.njoints)
                 if j not in self._sagittal and model.names[j] not in spec.locked]
        if loose:
            raise ModelError(f"{path}: joints neither sagittal nor locked by the spec: {', '.join(loose)}")
        # Bodies: the trunk (root and locked joints), then one per sagittal joint.
        self._body_of = {}
        for jid in range(1, model.njoints):
            parent = model.parents[jid]
            self._body_of[jid] = self._sagittal[jid] + 1 if jid in self._sagittal else (
                0 if jid == 1 else self._body_of[parent])
        names = ("trunk", *(name for name, _, _ in spec.pairs))
        parent_body = {self._sagittal[j] + 1: self._body_of[model.parents[j]] for j in self._sagittal}
        origins = self._joint_origins()
        sections = [dataclasses.replace(_section(obj, self._body_of[obj.parentJoint], origins[obj.parentJoint][1]),
                                        anchor=(origins[obj.parentJoint][0], origins[obj.parentJoint][2]))
                    for obj in geom.geometryObjects]

        q = ca.SX.sym("joints", len(spec.pairs))
        frames = self._frames(q)
        terms: dict[tuple[int, int], list] = {}
        seen: set = set()
        for a, b in itertools.combinations(sections, 2):
            if a.body == b.body or parent_body.get(a.body) == b.body or parent_body.get(b.body) == a.body:
                self._check_skipped(a, b, clearance, path)
                continue
            if max(a.y[0], b.y[0]) - min(a.y[1], b.y[1]) >= clearance:
                continue  # apart along y by the clearance already
            # Only the parts within the clearance of the other's y interval can come closer than it.
            a, b = a.within(b.y[0] - clearance, b.y[1] + clearance), b.within(a.y[0] - clearance, a.y[1] + clearance)
            key = tuple(sorted((a.planar(), b.planar())))
            if key in seen:
                continue  # the mirror pair of the other side
            seen.add(key)
            exact, covered = sorted((a, b), key=lambda s: len(_cover(s, max_excess)), reverse=True)
            pair = tuple(sorted((a.body, b.body)))
            discs = [self._signed_distance(exact, frames, self._point(covered, centre, frames)) - radius
                     for centre, radius in _cover(covered, max_excess)]
            if not (a.is_disc or b.is_disc):
                # Two rectangles: the discs bulge past the covered one's short ends, where the
                # separating axes are exact; either bound holds, so the larger one does.
                discs = [_smooth_max(_soft_min(ca.vertcat(*discs), sharpness), self._separation(a, b, frames))]
            terms.setdefault(pair, []).extend(discs)
        self.pairs: tuple[tuple[str, str], ...] = tuple((names[i], names[j]) for i, j in terms)
        self.terms: tuple[int, ...] = tuple(len(t) for t in terms.values())
        bounds = [_soft_min(ca.vertcat(*t), sharpness) for t in terms.values()]
        self.distance = ca.Function("collision_bounds", [q], [ca.vertcat(*bounds)], ["joints"], ["bounds"])
        links = [model.frames[obj.parentFrame].name for obj in geom.geometryObjects]
        placed = [(link, self._point(section, centre, frames), radius)
                  for link, section in zip(links, sections, strict=True)
                  for centre, radius in _cover(section, max_excess)]
        self._disc_links = tuple(link for link, _, _ in placed)
        self._disc_radii = np.array([radius for _, _, radius in placed])
        self._disc_centres = ca.Function("disc_centres", [q], [ca.horzcat(*[ca.vertcat(*c) for _, c, _ in placed])])

    def _check_skipped(self, a: _Section, b: _Section, clearance: float, path: Path) -> None:
        """Check a pair skipped as one body or adjacent bodies.

        Leg links that share no joint (a left and a right link of one sagittal body, or
        a left thigh and a right lower leg) must be farther apart in y than the clearance.
        """
        parents = self._model.parents
        if 0 in (a.body, b.body) or a.joint == b.joint or parents[a.joint] == b.joint or parents[b.joint] == a.joint:
            return
        if max(a.y[0], b.y[0]) - min(a.y[1], b.y[1]) < clearance:
            names = self._model.names
            raise ModelError(f"{path}: links on joints '{names[a.joint]}' and '{names[b.joint]}' move as one "
                             "sagittal body pair but overlap in y: not supported")

    # -- kinematics -----------------------------------------------------------------------

    def _joint_origins(self) -> dict[int, np.ndarray]:
        """Each joint's origin in the trunk frame at zero angles (its y is constant: all motion is about y)."""
        data = self._model.createData()
        pin.forwardKinematics(self._model, data, pin.neutral(self._model))
        return {jid: np.array(data.oMi[jid].translation) for jid in range(1, self._model.njoints)}

    def _frames(self, q: ca.SX) -> dict[int, tuple]:
        """Pose (x, z, angle) of each joint frame in the trunk frame, as expressions of q."""
        frames: dict[int, tuple] = {1: (0.0, 0.0, 0.0)}
        for jid in range(2, self._model.njoints):
            px, pz, pa = frames[self._model.parents[jid]]
            placement = self._model.jointPlacements[jid]
            name = self._model.names[jid]
            dx, dz = _rotate(pa, placement.translation[0], placement.translation[2])
            angle = pa + _angle_about_y(placement.rotation, f"placement of joint '{name}'")
            if jid in self._sagittal:
                axis = self._model.joints[jid].extract()
                if axis.shortname() != "JointModelRY":
                    raise ModelError(f"sagittal joint '{name}' must rotate about y, it is {axis.shortname()}")
                angle = angle + q[self._sagittal[jid]]
            frames[jid] = (px + dx, pz + dz, angle)
        return frames

    @staticmethod
    def _point(section: _Section, local: tuple[float, float], frames: dict) -> tuple:
        px, pz, pa = frames[section.joint]
        dx, dz = _rotate(pa, local[0], local[1])
        return px + dx, pz + dz

    @classmethod
    def _pose(cls, section: _Section, frames: dict) -> tuple:
        """Centre (x, z) and angle of a section in the trunk frame, as expressions of q."""
        return cls._point(section, section.centre, frames), frames[section.joint][2] + section.angle

    @classmethod
    def _signed_distance(cls, section: _Section, frames: dict, point: tuple):
        """Signed distance from a section (rounded rectangle) to a point [m], negative inside."""
        (cx, cz), angle = cls._pose(section, frames)
        lx, lz = _rotate(-angle, point[0] - cx, point[1] - cz)
        qx, qz = ca.fabs(lx) - section.half[0], ca.fabs(lz) - section.half[1]
        outside = ca.sqrt(ca.fmax(qx, 0) ** 2 + ca.fmax(qz, 0) ** 2 + _EPS ** 2) - _EPS
        return outside + ca.fmin(ca.fmax(qx, qz), 0) - section.radius

    @classmethod
    def _separation(cls, a: _Section, b: _Section, frames: dict):
        """Lower bound of the distance between two rounded rectangles [m], by separating axes.

        The bound is the largest gap between their projections on the four edge normals.
        A projection on a unit axis shortens every distance, so each gap is a lower bound;
        where the rectangles overlap every gap is negative. It is exact where a corner of
        one is closest to an edge of the other. The absolute values are smoothed so that
        the gap only decreases: projected half-widths by ``_AXIS_EPS`` (at most 0.1 mm
        for these shapes), the centres' distance by ``_GAP_EPS``.
        """
        poses = []
        for section in (a, b):
            centre, angle = cls._pose(section, frames)
            c, s = ca.cos(angle), ca.sin(angle)
            poses.append((centre, ((c, -s), (s, c)), section))  # centre, (u, v) axes, section
        (centre_a, axes_a, _), (centre_b, axes_b, _) = poses
        offset = (centre_b[0] - centre_a[0], centre_b[1] - centre_a[1])
        gaps = []
        for normal in (*axes_a, *axes_b):
            centres = _smooth_abs_below(normal[0] * offset[0] + normal[1] * offset[1], _GAP_EPS)
            reach = sum(half * ca.sqrt((normal[0] * axis[0] + normal[1] * axis[1]) ** 2 + _AXIS_EPS ** 2)
                        for _, axes, section in poses for axis, half in zip(axes, section.half, strict=True))
            gaps.append(centres - reach - a.radius - b.radius)
        return _smooth_max(_smooth_max(gaps[0], gaps[1]), _smooth_max(gaps[2], gaps[3]))

    # -- queries --------------------------------------------------------------------------

    def discs(self, joints: np.ndarray) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
        """The discs that cover every collision shape, placed at the given joint angles.

        Args:
            joints: sagittal joint angles [rad], shape (4,).

        Returns:
            The link of each disc, centres (n, 2) as (x, z) in the trunk frame [m], radii (n,) [m].
        """
        return self._disc_links, np.asarray(self._disc_centres(joints)).T, self._disc_radii.copy()


def _smooth_abs_below(value: ca.SX, eps: float) -> ca.SX:
    """Smooth lower bound of |value|, within eps of it."""
    return ca.sqrt(value ** 2 + eps ** 2) - eps


def _smooth_max(a: ca.SX, b: ca.SX) -> ca.SX:
    """Smooth lower bound of max(a, b), within ``_GAP_EPS`` of it: (a + b)/2 + |a - b|/2 smoothed."""
    return (a + b) / 2 + _smooth_abs_below((a - b) / 2, _GAP_EPS)


def _soft_min(values: ca.SX, sharpness: float) -> ca.SX:
    """Smooth lower bound of min(values): -log(sum(exp(-s v))) / s, computed shifted."""
    if values.numel() == 1:
        return values
    low = ca.mmin(values)
    return low - ca.log(ca.sum1(ca.exp(-sharpness * (values - low)))) / sharpness
