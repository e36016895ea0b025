"""Write ``urdf/mini_cheetah.urdf``: MIT Mini Cheetah with the paper's heavy boots.

Every number of the robot lives here, taken from
``shared/reference/mini_cheetah_facts.md`` (MIT Cheetah-Software ``MiniCheetah.h``
for the links, the authors' URDF for limits, the paper for the boots). The URDF
in the repository is this script's output; ``tests/test_urdf.py`` checks that it
is up to date. Run ``python tools/make_urdf.py`` after changing a number.

Choices made where the sources disagree or are silent:

* lower link (knee to foot) 0.195 m, the MATLAB model of one of the paper's
  authors (MIT's C++ model says 0.175 m); with 0.195 m the standing pose puts
  the foot under the hip;
* hip and knee axes along +y, so a joint angle equals the paper's number
  (standing pose hip 0.778 rad, knee -1.578 rad);
* the boot: two rolls of 40 US nickels (200 g each, 21.21 mm diameter, 78 mm
  long) side by side along the shank, in a 132 g printed shell (thin-walled box,
  52 x 48 x 92 mm), 532 g in all, centred 15 mm beyond the foot.

Collision geometry (visual = collision; it only feeds ``cheetah_ocp.collision``,
never the inertias, which stay MIT's CAD values):

* trunk: 0.30 x 0.19 x 0.093 m box, the simplified collision box of the public
  Mini Cheetah descriptions (the hips at x = +-0.19 stand 40 mm beyond its ends);
* actuators: 96 mm diameter (radius 48 mm), the Mini Cheetah module (from the
  actuator thesis, as remembered: not re-checked against a drawing). Each ab/ad
  actuator is an 80 mm cylinder along x on the trunk, ending at the hip axis;
  the hip and knee actuators are stacked along y on the ab/ad link, an 80 mm
  cylinder whose outer face is the hip joint's plane;
* thigh: 40 mm (x) by 32 mm (y) box from hip to knee, outboard of the hip plane
  (the thigh COM is 16 mm outboard: its centre);
* shank: 22 mm diameter rod from knee to foot, in the hip plane; foot: 40 mm
  squash ball; boot: the shell box above (the nickel rolls are inside it).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from xml.dom import minidom
from xml.etree import ElementTree as ET

OUT = Path(__file__).resolve().parents[1] / "urdf" / "mini_cheetah.urdf"

# Geometry of the legs [m].
HIP_X, HIP_Y = 0.19, 0.049  # ab/ad axes in the trunk frame
THIGH_OFFSET_Y = 0.062  # hip joint, outward from the ab/ad axis
THIGH_LENGTH = 0.209  # hip to knee
SHANK_LENGTH = 0.195  # knee to foot

# Links: mass [kg], COM [m], inertia about the COM [kg m^2] (Ixx Ixy Ixz Iyy Iyz Izz),
# left-side legs; right-side legs mirror y.
TRUNK = (3.3, (0.0, 0.0, 0.0), (11253e-6, 0.0, 0.0, 36203e-6, 0.0, 42673e-6))
ABAD = (0.54, (0.0, 0.036, 0.0), (381e-6, 58e-6, 0.45e-6, 560e-6, 0.95e-6, 444e-6))
THIGH = (0.634, (0.0, 0.016, -0.02), (1983e-6, 245e-6, 13e-6, 2103e-6, 1.5e-6, 408e-6))
SHANK = (0.064, (0.0, 0.0, -0.061), (245e-6, 0.0, 0.0, 248e-6, 0.0, 6e-6))

# Limits per joint (per motor): effort [N m], velocity [rad/s], range [rad].
LIMITS = {
    "abad": (18.0, 40.0, 1.6),
    "hip": (18.0, 40.0, 2.6),
    "knee": (26.0, 26.0, 2.6),
}

# Boot [kg, m].
NICKEL_ROLL_MASS, NICKEL_RADIUS, NICKEL_ROLL_LENGTH = 0.200, 0.021_21 / 2, 0.078
BOOT_MASS = 0.532
BOOT_SHELL_SIZE = (0.052, 0.048, 0.092)  # x, y, z (z along the shank)
BOOT_BEYOND_FOOT = 0.015  # boot centre beyond the foot, along the shank

# Collision and visual primitives [m] (see the module docstring for the sources).
TRUNK_BOX = (0.30, 0.19, 0.093)  # x, y, z, centred on the trunk frame
ACTUATOR_RADIUS = 0.048  # 96 mm actuator housing
ABAD_HOUSING = (ACTUATOR_RADIUS, 0.08)  # ab/ad motor: radius, length along x, on the trunk, ends at the hip axis
HIP_MODULE = (ACTUATOR_RADIUS, 0.08)  # hip + knee motors: radius, length along y, outer face at the hip plane
THIGH_BOX = (0.040, 0.032, THIGH_LENGTH)  # x, y (outboard of the hip plane), z (hip to knee)
SHANK_RADIUS = 0.011  # rod from knee to foot, in the hip plane
FOOT_RADIUS = 0.020  # squash ball

LEGS = {"fl": (1, 1), "fr": (1, -1), "hl": (-1, 1), "hr": (-1, -1)}  # (x sign, y sign)


def _f(*values: float) -> str:
    return " ".join(f"{v:.9g}" if abs(v) > 1e-15 else "0" for v in values)


def box_shell_inertia(mass: float, size: tuple[float, float, float]) -> tuple[float, float, float]:
    """Principal inertia [kg m^2] of a thin-walled closed box of uniform areal density."""
    a, b, c = size
    faces = [  # (area, face dims, normal axis)
        (b * c, (0.0, b, c), 0),
        (a * c, (a, 0.0, c), 1),
        (a * b, (a, b, 0.0), 2),
    ]
    sigma = mass / (2.0 * sum(area for area, _, _ in faces))
    inertia = [0.0, 0.0, 0.0]
    for area, dims, normal in faces:
        m = sigma * area
        offset = size[normal] / 2.0
        for axis in range(3):
            others = [dims[k] for k in range(3) if k != axis]
            plate = m * (others[0] ** 2 + others[1] ** 2) / 12.0
            shift = m * offset**2 if axis != normal else 0.0
            inertia[axis] += 2.0 * (plate + shift)
    return inertia[0], inertia[1], inertia[2]


def boot_inertia() -> tuple[float, float, float]:
    """Principal inertia [kg m^2] of a boot about its COM (z along the shank)."""
    m, r, length = NICKEL_ROLL_MASS, NICKEL_RADIUS, NICKEL_ROLL_LENGTH
    transverse = m * (3 * r**2 + length**2) / 12.0
    axial = 0.5 * m * r**2
    # Two rolls side by side along y, each at y = +-r.
    rolls = (2 * (transverse + m * r**2), 2 * transverse, 2 * (axial + m * r**2))
    shell = box_shell_inertia(BOOT_MASS - 2 * m, BOOT_SHELL_SIZE)
    return tuple(x + y for x, y in zip(rolls, shell, strict=True))  # type: ignore[return-value]


def _inertial(link: ET.Element, mass: float, com, inertia) -> None:
    el = ET.SubElement(link, "inertial")
    ET.SubElement(el, "origin", xyz=_f(*com), rpy="0 0 0")
    ET.SubElement(el, "mass", value=_f(mass))
    names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    ET.SubElement(el, "inertia", {k: _f(v) for k, v in zip(names, inertia, strict=True)})


def _mirror(body, y_sign: int):
    mass, (cx, cy, cz), (ixx, ixy, ixz, iyy, iyz, izz) = body
    return mass, (cx, y_sign * cy, cz), (ixx, y_sign * ixy, ixz, iyy, y_sign * iyz, izz)


def _shape(link: ET.Element, kind: str, xyz, rpy, geometry: ET.Element, material: str | None) -> None:
    el = ET.SubElement(link, kind)
    ET.SubElement(el, "origin", xyz=_f(*xyz), rpy=_f(*rpy))
    geo = ET.SubElement(el, "geometry")
    geo.append(geometry)
    if material is not None:
        ET.SubElement(el, "material", name=material)


def _both(link: ET.Element, xyz, rpy, geometry: ET.Element, material: str) -> None:
    _shape(link, "visual", xyz, rpy, geometry, material)
    _shape(link, "collision", xyz, rpy, geometry, None)


def _box(size) -> ET.Element:
    return ET.Element("box", size=_f(*size))


def _cylinder(radius: float, length: float) -> ET.Element:
    return ET.Element("cylinder", radius=_f(radius), length=_f(length))


def _sphere(radius: float) -> ET.Element:
    return ET.Element("sphere", radius=_f(radius))


def _joint(robot, name, kind, parent, child, xyz, axis=None, limit=None) -> None:
    el = ET.SubElement(robot, "joint", name=name, type=kind)
    ET.SubElement(el, "origin", xyz=_f(*xyz), rpy="0 0 0")
    ET.SubElement(el, "parent", link=parent)
    ET.SubElement(el, "child", link=child)
    if axis is not None:
        ET.SubElement(el, "axis", xyz=_f(*axis))
    if limit is not None:
        effort, velocity, bound = limit
        ET.SubElement(el, "limit", lower=_f(-bound), upper=_f(bound), effort=_f(effort), velocity=_f(velocity))


def build_urdf() -> str:
    """Return the URDF text of Mini Cheetah with heavy boots."""
    robot = ET.Element("robot", name="mini_cheetah")
    for name, rgba in (("body", "0.2 0.2 0.22 1"), ("motor", "0.55 0.55 0.6 1"),
                       ("link", "0.8 0.45 0.1 1"), ("boot", "0.1 0.45 0.8 1")):
        mat = ET.SubElement(robot, "material", name=name)
        ET.SubElement(mat, "color", rgba=rgba)

    trunk = ET.SubElement(robot, "link", name="trunk")
    _inertial(trunk, *TRUNK)
    _both(trunk, (0, 0, 0), (0, 0, 0), _box(TRUNK_BOX), "body")
    for sx, sy in LEGS.values():
        radius, length = ABAD_HOUSING
        xyz = (sx * (HIP_X - length / 2), sy * HIP_Y, 0.0)
        _both(trunk, xyz, (0, math.pi / 2, 0), _cylinder(radius, length), "motor")

    boot_i = boot_inertia()
    for leg, (sx, sy) in LEGS.items():
        abad, thigh, shank = (f"{leg}_abad_link", f"{leg}_thigh", f"{leg}_shank")
        foot, boot = f"{leg}_foot", f"{leg}_boot"

        link = ET.SubElement(robot, "link", name=abad)
        _inertial(link, *_mirror(ABAD, sy))
        radius, length = HIP_MODULE
        _both(link, (0, sy * (THIGH_OFFSET_Y - length / 2), 0), (math.pi / 2, 0, 0), _cylinder(radius, length),
              "motor")
        _joint(robot, f"{leg}_abad", "revolute", "trunk", abad, (sx * HIP_X, sy * HIP_Y, 0),
               (1, 0, 0), LIMITS["abad"])

        link = ET.SubElement(robot, "link", name=thigh)
        _inertial(link, *_mirror(THIGH, sy))
        _both(link, (0, sy * THIGH_BOX[1] / 2, -THIGH_LENGTH / 2), (0, 0, 0), _box(THIGH_BOX), "link")
        _joint(robot, f"{leg}_hip", "revolute", abad, thigh, (0, sy * THIGH_OFFSET_Y, 0),
               (0, 1, 0), LIMITS["hip"])

        link = ET.SubElement(robot, "link", name=shank)
        _inertial(link, *_mirror(SHANK, sy))
        _both(link, (0, 0, -SHANK_LENGTH / 2), (0, 0, 0), _cylinder(SHANK_RADIUS, SHANK_LENGTH), "link")
        _joint(robot, f"{leg}_knee", "revolute", thigh, shank, (0, 0, -THIGH_LENGTH),
               (0, 1, 0), LIMITS["knee"])

        link = ET.SubElement(robot, "link", name=foot)
        _both(link, (0, 0, 0), (0, 0, 0), _sphere(FOOT_RADIUS), "boot")
        _joint(robot, f"{leg}_foot_fixed", "fixed", shank, foot, (0, 0, -SHANK_LENGTH))

        link = ET.SubElement(robot, "link", name=boot)
        _inertial(link, BOOT_MASS, (0, 0, -BOOT_BEYOND_FOOT),
                  (boot_i[0], 0.0, 0.0, boot_i[1], 0.0, boot_i[2]))
        _both(link, (0, 0, -BOOT_BEYOND_FOOT), (0, 0, 0), _box(BOOT_SHELL_SIZE), "boot")
        _joint(robot, f"{leg}_boot_fixed", "fixed", foot, boot, (0, 0, 0))

    text = minidom.parseString(ET.tostring(robot)).toprettyxml(indent="  ")
    header = (
        "<!-- Generated by tools/make_urdf.py from shared/reference/mini_cheetah_facts.md;"
        " edit that script, not this file. Lower link 0.195 m; hip and knee about +y;"
        " boots 0.532 kg (two nickel rolls in a printed shell), COM 15 mm beyond the foot. -->\n"
    )
    return text.replace('<?xml version="1.0" ?>\n', '<?xml version="1.0" ?>\n' + header, 1)


def main() -> None:
    """Write the URDF, or with ``--check`` exit 1 if the file on disk is stale."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check that the file is up to date")
    args = parser.parse_args()
    text = build_urdf()
    if args.check:
        raise SystemExit(0 if OUT.read_text() == text else 1)
    tmp = OUT.with_suffix(".urdf.tmp")
    tmp.write_text(text)
    tmp.replace(OUT)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
