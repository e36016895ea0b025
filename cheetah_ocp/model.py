"""Robot models: load a quadruped URDF and reduce it to a sagittal Pinocchio model.

The sagittal (planar) model keeps the trunk's pitch and one leg per pair of legs
that move in unison: ab/ad joints are locked at zero and each left/right pair is
merged into one planar leg whose body is the sum of the two (boots included).
The root is one composite joint (x, z, pitch) named ``root_joint``, so that
floating-base tooling which asks for the root's ``nv`` (Crocoddyl's actuation
models) applies. Generalised coordinates::

    q = [x, z, pitch, front_hip, front_knee, hind_hip, hind_knee]   (nq = nv = 7)

Positive pitch is the trunk's rotation about +y (nose down). Each sagittal joint
angle equals the URDF angle of both joints of its pair; the pair's torque is the
sum of its two motors' torques.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal
from xml.etree import ElementTree as ET

import numpy as np
import pinocchio as pin

from cheetah_ocp.exceptions import CheetahOcpError, ModelError


def _default_urdf() -> Path:
    # A wheel carries urdf/ inside the package; a source checkout has it beside it.
    here = Path(__file__).resolve().parent
    for candidate in (here / "urdf", here.parent / "urdf"):
        if (candidate / "mini_cheetah.urdf").is_file():
            return candidate / "mini_cheetah.urdf"
    return here.parent / "urdf" / "mini_cheetah.urdf"


DEFAULT_URDF = _default_urdf()


def urdf_path(urdf: str | os.PathLike | None) -> Path:
    """The path of a URDF argument: the packaged Mini Cheetah's for None; a ModelError for what is not a path."""
    if urdf is None:
        return DEFAULT_URDF
    if not isinstance(urdf, str | os.PathLike):
        raise ModelError(f"urdf must be a file path or None, got {type(urdf).__name__}")
    return Path(urdf)

Variant = Literal["hardware", "paper"]
VARIANTS: tuple[str, ...] = ("hardware", "paper")

#: Point mass that replaces each boot in the paper's simulation model [kg].
PAPER_BOOT_MASS = 0.5
#: Rotor inertia about its spin axis [kg m^2] and gear ratios of the Mini Cheetah actuators.
ROTOR_INERTIA = 63e-6
GEAR_RATIOS = {"abad": 6.0, "hip": 6.0, "knee": 9.33}


@dataclass(frozen=True)
class SagittalSpec:
    """How a quadruped's 3D model reduces to the sagittal plane.

    Attributes:
        locked: joints locked at zero (the ab/ad joints).
        pairs: ``(sagittal name, left joint, right joint)``, parents before children.
        feet: ``(sagittal frame, left frame, right frame)`` for the foot frames.
        boots: links that the paper variant rewrites as point masses at their origin.
        armature: reflected rotor inertia per URDF joint [kg m^2] (hardware variant).
    """

    locked: tuple[str, ...]
    pairs: tuple[tuple[str, str, str], ...]
    feet: tuple[tuple[str, str, str], ...] = ()
    boots: tuple[str, ...] = ()
    armature: dict[str, float] = field(default_factory=dict)


def _mini_cheetah_spec() -> SagittalSpec:
    pairs, feet, armature = [], [], {}
    for end, (left, right) in (("front", ("fl", "fr")), ("hind", ("hl", "hr"))):
        for joint in ("hip", "knee"):
            pairs.append((f"{end}_{joint}", f"{left}_{joint}", f"{right}_{joint}"))
            for side in (left, right):
                armature[f"{side}_{joint}"] = GEAR_RATIOS[joint] ** 2 * ROTOR_INERTIA
        feet.append((f"{end}_foot", f"{left}_foot", f"{right}_foot"))
    return SagittalSpec(
        locked=("fl_abad", "fr_abad", "hl_abad", "hr_abad"),
        pairs=tuple(pairs),
        feet=tuple(feet),
        boots=("fl_boot", "fr_boot", "hl_boot", "hr_boot"),
        armature=armature,
    )


MINI_CHEETAH = _mini_cheetah_spec()
SAGITTAL_JOINTS: tuple[str, ...] = tuple(name for name, _, _ in MINI_CHEETAH.pairs)
COORDINATES: tuple[str, ...] = ("x", "z", "pitch", *SAGITTAL_JOINTS)


def _read_urdf(path: Path) -> ET.Element:
    try:
        if not path.is_file():
            raise ModelError(f"{path}: URDF file not found")
        root = ET.parse(path).getroot()
    except OSError as exc:  # a name too long, no permission...: ``is_file`` raises some
        raise ModelError(f"{path}: cannot read the URDF ({exc.strerror or exc})") from None
    except ET.ParseError as exc:
        raise ModelError(f"{path}: malformed URDF ({exc})") from None
    if root.tag != "robot":
        raise ModelError(f"{path}: malformed URDF (root element is <{root.tag}>, expected <robot>)")
    return root


def _check_boots(root: ET.Element, boots: tuple[str, ...], path: Path) -> None:
    names = {link.get("name") for link in root.iter("link")}
    missing = [name for name in boots if name not in names]
    if missing:
        raise ModelError(f"{path}: the URDF lacks the boot link(s) {', '.join(missing)} that the spec names")


def _boots_as_point_masses(root: ET.Element, boots: tuple[str, ...]) -> None:
    links = {link.get("name"): link for link in root.iter("link")}
    for name in boots:
        link = links[name]
        for old in link.findall("inertial"):
            link.remove(old)
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=repr(PAPER_BOOT_MASS))
        ET.SubElement(inertial, "inertia", ixx="0", ixy="0", ixz="0", iyy="0", iyz="0", izz="0")


@contextmanager
def _native_stderr() -> Iterator[list[str]]:
    """Capture what native code writes to file descriptor 2 (urdfdom logs its parse errors there).

    Yields a list that holds the captured lines once the block exits.
    """
    lines: list[str] = []
    try:
        saved = os.dup(2)
    except OSError:  # no file descriptor 2: nothing to capture
        yield lines
        return
    with tempfile.TemporaryFile() as tmp:
        sys.stderr.flush()
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines.extend(tmp.read().decode(errors="replace").splitlines())


def load_robot_model(
    urdf: str | Path | None = None,
    variant: Variant = "hardware",
    spec: SagittalSpec = MINI_CHEETAH,
) -> pin.Model:
    """Load the full 3D model (free-flyer root) of a URDF, in the given variant.

    Args:
        urdf: path of the URDF; the packaged Mini Cheetah when None.
        variant: ``"hardware"`` keeps the URDF's boots (0.532 kg, with their
            rotational inertia); ``"paper"`` replaces each boot link of ``spec``
            by a 0.5 kg point mass at its origin (the foot), as in the paper.
        spec: names the boot links, which the URDF must have (the paper variant
            rewrites them).

    Returns:
        The Pinocchio model; masses in [kg], lengths in [m].

    Raises:
        ModelError: the file is missing or cannot be read, is not XML, is a URDF that Pinocchio (urdfdom)
            rejects or that lacks the spec's boot links, the variant is unknown, or an
            argument is of another type. The message names the file and urdfdom's reason, in one line.
    """
    if not isinstance(variant, str) or variant not in VARIANTS:
        raise ModelError(f"unknown model variant {variant!r} (expected one of: {', '.join(VARIANTS)})")
    path = urdf_path(urdf)
    if not isinstance(spec, SagittalSpec):
        raise ModelError(f"spec must be a SagittalSpec, got {type(spec).__name__}")
    root = _read_urdf(path)
    model = _build_model(root, path)  # the file as written must be valid, whatever the variant
    _check_boots(root, spec.boots, path)
    if variant == "paper":
        _boots_as_point_masses(root, spec.boots)
        model = _build_model(root, path)
    return model


def _build_model(root: ET.Element, path: Path) -> pin.Model:
    model, message = None, None
    with _native_stderr() as logged:
        try:
            model = pin.buildModelFromXML(ET.tostring(root, encoding="unicode"), pin.JointModelFreeFlyer())
        except (RuntimeError, ValueError) as exc:
            message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    # urdfdom reports the actual problem on stderr ("Error:   <what>" then "at line ..."),
    # and for some problems (a mass that is not a number) still returns a model.
    errors = [line.removeprefix("Error:").strip() for line in logged if line.startswith("Error:")]
    if errors:
        raise ModelError(f"{path}: malformed URDF ({errors[0]})")
    if logged:
        print("\n".join(logged), file=sys.stderr)
    if model is None:
        raise ModelError(f"{path}: malformed URDF ({message})")
    return model


def planar_root_joint() -> pin.JointModelComposite:
    """Return the composite root joint: translation x, translation z, rotation about y."""
    root = pin.JointModelComposite()
    root.addJoint(pin.JointModelPX())
    root.addJoint(pin.JointModelPZ())
    root.addJoint(pin.JointModelRY())
    return root


def _joint_id(model: pin.Model, name: str) -> int:
    if not model.existJointName(name):
        raise ModelError(f"model '{model.name}' has no joint '{name}'")
    return model.getJointId(name)


def _check_sagittal(condition: bool, what: str) -> None:
    if not condition:
        raise ModelError(f"cannot reduce to the sagittal plane: {what}")


def _is_about_y(rotation: np.ndarray) -> bool:
    return bool(np.allclose(rotation[:, 1], [0.0, 1.0, 0.0], atol=1e-9))


def reduce_to_sagittal(model: pin.Model, spec: SagittalSpec, armature: bool = False) -> pin.Model:
    """Reduce a 3D quadruped model to its sagittal model.

    The spec's ``locked`` joints are locked at zero; each pair's two joints must
    rotate about the same axis, the sagittal normal (y), with frames that differ
    only by a translation along it, so that under equal angles the two bodies
    move as one rigid body; the merged body carries both inertias.

    Args:
        model: 3D model with a free-flyer root (see ``load_robot_model``).
        spec: locked joints, pairs and foot frames.
        armature: add the spec's reflected rotor inertias (both motors of a pair).

    Returns:
        A Pinocchio model with ``nq = nv = 3 + len(spec.pairs)``.

    Raises:
        ModelError: a named joint or frame is missing, or the pairs are not mirror images.
    """
    _check_sagittal(model.njoints > 1 and model.joints[1].shortname() == "JointModelFreeFlyer",
                    f"model '{model.name}' has no free-flyer root joint")
    locked = [_joint_id(model, name) for name in spec.locked]
    locked_model = pin.buildReducedModel(model, locked, pin.neutral(model))

    planar = pin.Model()
    planar.name = f"{model.name}_sagittal"
    planar.gravity = locked_model.gravity
    root = planar.addJoint(0, planar_root_joint(), pin.SE3.Identity(), "root_joint")
    planar.appendBodyToJoint(root, locked_model.inertias[1], pin.SE3.Identity())
    planar.addBodyFrame("trunk", root, pin.SE3.Identity(), 0)

    # For each merged joint: its id in the planar model and the lateral offsets of
    # the left and right joint frames from the merged frame (along y).
    merged: dict[int, tuple[int, float]] = {1: (root, 0.0)}
    lower = [-np.inf, -np.inf, -np.inf]
    upper = [np.inf, np.inf, np.inf]
    effort, velocity, arm = [0.0, 0.0, 0.0], [np.inf, np.inf, np.inf], [0.0, 0.0, 0.0]
    for name, left_name, right_name in spec.pairs:
        left, right = _joint_id(locked_model, left_name), _joint_id(locked_model, right_name)
        jl, jr = locked_model.joints[left], locked_model.joints[right]
        _check_sagittal(jl.shortname() == jr.shortname() == "JointModelRY",
                        f"'{left_name}' and '{right_name}' must both be revolute about y "
                        f"(got {jl.shortname()}, {jr.shortname()})")
        pl, pr = locked_model.parents[left], locked_model.parents[right]
        _check_sagittal(pl in merged and pr in merged and merged[pl][0] == merged[pr][0],
                        f"the parents of '{left_name}' and '{right_name}' are not one merged joint")
        parent_id = merged[pl][0]
        ml, mr = locked_model.jointPlacements[left], locked_model.jointPlacements[right]
        _check_sagittal(np.allclose(ml.rotation, mr.rotation, atol=1e-9) and _is_about_y(ml.rotation),
                        f"'{left_name}' and '{right_name}' are not rotated alike about y")
        # Joint frame origins expressed in the merged parent frame.
        origin_l = ml.translation + np.array([0.0, merged[pl][1], 0.0])
        origin_r = mr.translation + np.array([0.0, merged[pr][1], 0.0])
        _check_sagittal(np.allclose(origin_l[[0, 2]], origin_r[[0, 2]], atol=1e-9),
                        f"'{left_name}' and '{right_name}' are not mirror images in x and z")
        middle = 0.5 * (origin_l + origin_r)
        placement = pin.SE3(ml.rotation, middle)
        # Offsets along y are unchanged by a rotation about y.
        offset_l, offset_r = origin_l[1] - middle[1], origin_r[1] - middle[1]
        jid = planar.addJoint(parent_id, pin.JointModelRY(), placement, name)
        inertia = (pin.SE3(np.eye(3), np.array([0.0, offset_l, 0.0])).act(locked_model.inertias[left])
                   + pin.SE3(np.eye(3), np.array([0.0, offset_r, 0.0])).act(locked_model.inertias[right]))
        planar.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        planar.addBodyFrame(name, jid, pin.SE3.Identity(), 0)
        merged[left], merged[right] = (jid, offset_l), (jid, offset_r)
        il, ir = locked_model.idx_qs[left], locked_model.idx_qs[right]
        lower.append(max(locked_model.lowerPositionLimit[il], locked_model.lowerPositionLimit[ir]))
        upper.append(min(locked_model.upperPositionLimit[il], locked_model.upperPositionLimit[ir]))
        vl, vr = locked_model.idx_vs[left], locked_model.idx_vs[right]
        effort.append(locked_model.effortLimit[vl] + locked_model.effortLimit[vr])
        velocity.append(min(locked_model.velocityLimit[vl], locked_model.velocityLimit[vr]))
        arm.append(spec.armature.get(left_name, 0.0) + spec.armature.get(right_name, 0.0) if armature else 0.0)

    # A joint that is neither locked nor in a pair would silently lose its bodies.
    left_over = [locked_model.names[j] for j in range(2, locked_model.njoints) if j not in merged]
    _check_sagittal(not left_over, f"joints {', '.join(left_over)} are neither locked nor in a pair")

    for name, left_frame, right_frame in spec.feet:
        frames = []
        for frame_name in (left_frame, right_frame):
            if not locked_model.existFrame(frame_name):
                raise ModelError(f"model '{model.name}' has no frame '{frame_name}'")
            frames.append(locked_model.frames[locked_model.getFrameId(frame_name)])
        fl, fr = frames
        _check_sagittal(fl.parentJoint in merged and fr.parentJoint in merged
                        and merged[fl.parentJoint][0] == merged[fr.parentJoint][0],
                        f"frames '{left_frame}' and '{right_frame}' are not on one merged joint")
        jid = merged[fl.parentJoint][0]
        tl = fl.placement.translation + np.array([0.0, merged[fl.parentJoint][1], 0.0])
        tr = fr.placement.translation + np.array([0.0, merged[fr.parentJoint][1], 0.0])
        _check_sagittal(np.allclose(tl[[0, 2]], tr[[0, 2]], atol=1e-9)
                        and np.allclose(fl.placement.rotation, fr.placement.rotation, atol=1e-9),
                        f"frames '{left_frame}' and '{right_frame}' are not mirror images")
        planar.addFrame(pin.Frame(name, jid, pin.SE3(fl.placement.rotation, 0.5 * (tl + tr)),
                                  pin.FrameType.OP_FRAME))

    planar.lowerPositionLimit = np.array(lower)
    planar.upperPositionLimit = np.array(upper)
    planar.effortLimit = np.array(effort)
    planar.velocityLimit = np.array(velocity)
    planar.armature = np.array(arm)
    return planar


@dataclass(frozen=True, eq=False)
class PlanarModel:
    """The sagittal model of a quadruped and where it came from.

    Attributes:
        model: Pinocchio model, ``q = [x, z, pitch, *joint_names]``, nq = nv.
        variant: ``"hardware"`` or ``"paper"``.
        urdf: the URDF file it was built from.
        joint_names: sagittal joint names, in coordinate order.
        urdf_joints: the two URDF joints behind each sagittal joint.
        armature: whether reflected rotor inertia is included.
    """

    model: pin.Model
    variant: str
    urdf: Path
    joint_names: tuple[str, ...]
    urdf_joints: tuple[tuple[str, str], ...]
    armature: bool

    @property
    def n_joints(self) -> int:
        """Number of sagittal leg joints (4 for a quadruped)."""
        return len(self.joint_names)

    @property
    def joint_lower(self) -> np.ndarray:
        """Lower mechanical joint limits [rad], shape (n_joints,)."""
        return np.array(self.model.lowerPositionLimit[3:])

    @property
    def joint_upper(self) -> np.ndarray:
        """Upper mechanical joint limits [rad], shape (n_joints,)."""
        return np.array(self.model.upperPositionLimit[3:])

    @property
    def pair_torque_limit(self) -> np.ndarray:
        """Torque bound of each sagittal joint, the sum of its two motors [N m]."""
        return np.array(self.model.effortLimit[3:])

    @property
    def motor_torque_limit(self) -> np.ndarray:
        """Torque bound of one motor of each pair [N m]."""
        return self.pair_torque_limit / 2.0

    @property
    def velocity_limit(self) -> np.ndarray:
        """Joint speed limits [rad/s], shape (n_joints,)."""
        return np.array(self.model.velocityLimit[3:])

    @property
    def total_mass(self) -> float:
        """Total mass [kg]."""
        return float(pin.computeTotalMass(self.model))

    @functools.cached_property
    def urdf_sha256(self) -> str:
        """SHA-256 of the URDF file's bytes, read once."""
        return hashlib.sha256(self.urdf.read_bytes()).hexdigest()

    def dynamics_numbers(self) -> dict[str, list[float]]:
        """What the dynamics are computed from, read from the Pinocchio model: name -> numbers.

        Per joint, named by its index, name, type and parent's index (so the order and the
        tree are in the names): its placement (rotation row by row, then the translation
        [m]) and its body's mass [kg], centre of mass [m] and rotational inertia (row by
        row) [kg m^2]; then the armature [kg m^2], the position limits [m, rad; infinite
        where none], the effort [N, N m] and velocity [m/s, rad/s] limits and gravity [m/s^2].
        Two models of one URDF built with other options (``SagittalSpec``), or a model edited
        after loading, differ in it.
        """
        model, numbers = self.model, {}
        for jid in range(model.njoints):
            inertia, placement = model.inertias[jid], model.jointPlacements[jid]
            name = f"joint {jid} {model.names[jid]} {model.joints[jid].shortname()} parent {model.parents[jid]}"
            numbers[name] = np.concatenate([
                np.ravel(placement.rotation), placement.translation, [inertia.mass], inertia.lever,
                np.ravel(inertia.inertia)]).tolist()
        for name, values in (("armature", model.armature), ("lower_position_limit", model.lowerPositionLimit),
                             ("upper_position_limit", model.upperPositionLimit), ("effort_limit", model.effortLimit),
                             ("velocity_limit", model.velocityLimit), ("gravity", model.gravity.linear)):
            numbers[name] = np.asarray(values, dtype=float).tolist()
        return numbers

    @property
    def dynamics_sha256(self) -> str:
        """SHA-256 of ``dynamics_numbers`` (exactly: JSON writes each float so that it reads back the same)."""
        return hashlib.sha256(json.dumps(self.dynamics_numbers(), sort_keys=True).encode()).hexdigest()

    def summary(self) -> dict:
        """Return masses [kg], inertias [kg m^2] of the merged bodies, limits and variant."""
        model = self.model
        bodies = []
        for jid in range(1, model.njoints):
            inertia = model.inertias[jid]
            bodies.append({
                "joint": model.names[jid],
                "mass_kg": float(inertia.mass),
                "com_m": [float(c) for c in inertia.lever],
                "inertia_about_com_kgm2": np.asarray(inertia.inertia).round(9).tolist(),
            })
        return {
            "model": model.name,
            "variant": self.variant,
            "urdf": str(self.urdf),
            "armature": self.armature,
            "nq": model.nq,
            "nv": model.nv,
            "coordinates": list(COORDINATES[:3]) + list(self.joint_names),
            "total_mass_kg": self.total_mass,
            "bodies": bodies,
            "joints": [
                {
                    "name": name,
                    "urdf_joints": list(urdf_joints),
                    "lower_rad": float(lo),
                    "upper_rad": float(hi),
                    "motor_torque_limit_nm": float(tau),
                    "pair_torque_limit_nm": float(2 * tau),
                    "velocity_limit_rad_s": float(vel),
                    "armature_kgm2": float(arm),
                }
                for name, urdf_joints, lo, hi, tau, vel, arm in zip(
                    self.joint_names, self.urdf_joints, self.joint_lower, self.joint_upper,
                    self.motor_torque_limit, self.velocity_limit, model.armature[3:], strict=True)
            ],
        }


def load_planar_model(
    variant: Variant = "hardware",
    urdf: str | Path | None = None,
    armature: bool | None = None,
    spec: SagittalSpec = MINI_CHEETAH,
) -> PlanarModel:
    """Load a URDF and reduce it to the sagittal model.

    Args:
        variant: ``"hardware"`` (real boots, armature on by default) or
            ``"paper"`` (0.5 kg point-mass boots, no armature), see ``load_robot_model``.
        urdf: path of the URDF; the packaged Mini Cheetah when None.
        armature: include reflected rotor inertia; the variant's default when None.
        spec: how the URDF reduces (the Mini Cheetah's by default).

    Returns:
        The sagittal ``PlanarModel``.

    Raises:
        ModelError: missing, unreadable or malformed URDF, unknown variant, impossible reduction.
    """
    if armature is not None and not isinstance(armature, bool):
        raise ModelError(f"armature must be True, False or None, got {armature!r}")
    full = load_robot_model(urdf, variant, spec)
    path = urdf_path(urdf)
    use_armature = (variant == "hardware") if armature is None else armature
    try:
        planar = reduce_to_sagittal(full, spec, armature=use_armature)
    except ModelError as exc:
        raise ModelError(f"{path}: {exc}") from None
    return PlanarModel(
        model=planar,
        variant=variant,
        urdf=path,
        joint_names=tuple(name for name, _, _ in spec.pairs),
        urdf_joints=tuple((left, right) for _, left, right in spec.pairs),
        armature=use_armature,
    )


def summary_text(summary: dict) -> str:
    """Format a model summary (``PlanarModel.summary()``) for people."""
    lines = [
        f"{summary['model']}  variant={summary['variant']}  armature={summary['armature']}",
        f"urdf: {summary['urdf']}",
        f"nq = nv = {summary['nq']}: {', '.join(summary['coordinates'])}",
        f"total mass: {summary['total_mass_kg']:.4f} kg",
        "",
        f"{'body (joint)':<14}{'mass kg':>9}{'com x,z m':>18}{'Iyy kg m^2':>13}",
    ]
    for body in summary["bodies"]:
        com = body["com_m"]
        iyy = body["inertia_about_com_kgm2"][1][1]
        lines.append(f"{body['joint']:<14}{body['mass_kg']:>9.4f}{com[0]:>9.4f}{com[2]:>9.4f}{iyy:>13.3e}")
    lines += ["", f"{'joint':<12}{'range rad':>18}{'motor N m':>11}{'pair N m':>10}{'rad/s':>7}{'armature':>10}"]
    for j in summary["joints"]:
        lines.append(
            f"{j['name']:<12}{j['lower_rad']:>9.3f}{j['upper_rad']:>9.3f}{j['motor_torque_limit_nm']:>11.1f}"
            f"{j['pair_torque_limit_nm']:>10.1f}{j['velocity_limit_rad_s']:>7.1f}{j['armature_kgm2']:>10.2e}"
        )
    return "\n".join(lines)


def summary_json(summary: dict) -> str:
    """Format a model summary as JSON."""
    return json.dumps(summary, indent=2)


def main(argv: list[str] | None = None) -> int:
    """Print the sagittal model's summary: ``python -m cheetah_ocp.model``.

    Args:
        argv: command-line arguments (``sys.argv[1:]`` when None).

    Returns:
        The exit status: 0, or 2 when the model cannot be loaded (the reason on stderr).
    """
    parser = argparse.ArgumentParser(
        prog="python -m cheetah_ocp.model",
        description="Load the Mini Cheetah URDF, reduce it to the sagittal model and print its summary.",
    )
    parser.add_argument("--model", choices=VARIANTS, default="hardware",
                        help="hardware: real boots and rotor inertia; paper: 0.5 kg point-mass boots "
                             "(default: %(default)s)")
    parser.add_argument("--urdf", type=Path, default=None, help=f"URDF file (default: {DEFAULT_URDF})")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args(argv)
    try:
        planar = load_planar_model(args.model, urdf=args.urdf)
    except CheetahOcpError as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    summary = planar.summary()
    print(summary_json(summary) if args.json else summary_text(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
