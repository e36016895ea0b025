"""The committed URDF: up to date with its generator, valid, and holding the facts."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from cheetah_ocp.model import DEFAULT_URDF, load_robot_model

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "urdf" / "mini_cheetah.urdf"
LEGS = ("fl", "fr", "hl", "hr")
KINDS = ("abad", "hip", "knee")


@pytest.fixture(scope="module")
def make_urdf():
    spec = importlib.util.spec_from_file_location("make_urdf", ROOT / "tools" / "make_urdf.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module", params=["hardware", "paper"])
def full_model(request):
    return request.param, load_robot_model(variant=request.param)


def test_committed_urdf_is_generated(make_urdf):
    assert URDF.read_text() == make_urdf.build_urdf(), "urdf/mini_cheetah.urdf is stale: run python tools/make_urdf.py"
    assert DEFAULT_URDF.read_text() == URDF.read_text()  # the file the package loads


def test_loads_with_free_flyer(full_model):
    _, model = full_model
    assert (model.nq, model.nv) == (19, 18)
    assert model.joints[1].shortname() == "JointModelFreeFlyer"
    names = list(model.names)[2:]
    assert names == [f"{leg}_{kind}" for leg in LEGS for kind in KINDS]
    for name in names:
        expected = "JointModelRX" if name.endswith("abad") else "JointModelRY"  # hip, knee about +y
        assert model.joints[model.getJointId(name)].shortname() == expected


def test_yourdfpy_validates():
    yourdfpy = pytest.importorskip("yourdfpy")
    robot = yourdfpy.URDF.load(str(URDF), load_meshes=False)
    assert robot.validate() is True
    assert len([j for j in robot.robot.joints if j.type == "revolute"]) == 12


def test_total_mass(full_model):
    variant, model = full_model
    boot = 0.532 if variant == "hardware" else 0.5
    assert pin.computeTotalMass(model) == pytest.approx(8.252 + 4 * boot, abs=1e-12)
    if variant == "hardware":
        assert pin.computeTotalMass(model) == pytest.approx(10.380, abs=1e-12)


def _link_inertial(name: str) -> tuple[float, np.ndarray, np.ndarray]:
    link = ET.parse(URDF).getroot().find(f"link[@name='{name}']")
    inertial = link.find("inertial")
    mass = float(inertial.find("mass").get("value"))
    com = np.array([float(c) for c in inertial.find("origin").get("xyz").split()])
    el = inertial.find("inertia")
    i = {k: float(el.get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    inertia = np.array([[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]], [i["ixz"], i["iyz"], i["izz"]]])
    return mass, com, inertia


def test_boots():
    """The boot: 532 g, rotational inertia above the shank's own, COM 15 mm beyond the foot."""
    mass, com, inertia = _link_inertial("fl_boot")
    assert mass == pytest.approx(0.532)
    np.testing.assert_allclose(com, [0.0, 0.0, -0.015])
    # the rolls (two solid cylinders along z at y = +-r) by the textbook formulas, and the boot against
    # docs/conventions.md's table (4 digits), not against make_urdf's own function
    m, r, length = 0.200, 0.010605, 0.078
    transverse = m * (3 * r**2 + length**2) / 12
    rolls = [2 * (transverse + m * r**2), 2 * transverse, 2 * (m * r**2 / 2 + m * r**2)]
    np.testing.assert_allclose(rolls, [2.590e-4, 2.140e-4, 6.75e-5], rtol=0, atol=6e-8)
    np.testing.assert_allclose(np.diag(inertia), [4.380e-4, 3.991e-4, 1.658e-4], rtol=0, atol=6e-8)
    _, _, shank_inertia = _link_inertial("fl_shank")
    assert np.diag(inertia)[:2].min() > 1e-4  # about x and y: 0.44e-3 and 0.40e-3 kg m^2
    assert inertia[1, 1] > shank_inertia[1, 1]

    model = load_robot_model(variant="hardware")
    for leg in LEGS:
        knee = model.getJointId(f"{leg}_knee")
        foot, boot = (model.frames[model.getFrameId(f"{leg}_{name}")] for name in ("foot", "boot"))
        assert foot.parentJoint == boot.parentJoint == knee
        np.testing.assert_allclose(foot.placement.translation, [0.0, 0.0, -0.195], atol=1e-15)
        # The knee body is shank + boot; the boot's COM is 15 mm beyond the foot.
        shank = pin.Inertia(*_link_inertial(f"{leg}_shank"))
        boot_com = boot.placement.act(np.array([0.0, 0.0, -0.015]))
        assert boot_com[2] == pytest.approx(-0.210)
        expected = shank + pin.Inertia(0.532, boot_com, inertia)
        np.testing.assert_allclose(model.inertias[knee].matrix(), expected.matrix(), atol=1e-12)
        point_boot = shank + pin.Inertia(0.532, boot_com, np.zeros((3, 3)))
        assert np.abs(model.inertias[knee].inertia - point_boot.inertia).max() > 1e-4


def test_paper_boots_are_point_masses_at_the_foot():
    model = load_robot_model(variant="paper")
    for leg in LEGS:
        knee = model.getJointId(f"{leg}_knee")
        shank = pin.Inertia(*_link_inertial(f"{leg}_shank"))
        expected = shank + pin.Inertia(0.5, np.array([0.0, 0.0, -0.195]), np.zeros((3, 3)))
        np.testing.assert_allclose(model.inertias[knee].matrix(), expected.matrix(), atol=1e-12)


def test_limits(full_model):
    _, model = full_model
    expected = {"abad": (18.0, 40.0, 1.6), "hip": (18.0, 40.0, 2.6), "knee": (26.0, 26.0, 2.6)}
    for leg in LEGS:
        for kind, (effort, velocity, bound) in expected.items():
            jid = model.getJointId(f"{leg}_{kind}")
            iq, iv = model.idx_qs[jid], model.idx_vs[jid]
            assert model.effortLimit[iv] == effort
            assert model.velocityLimit[iv] == velocity
            assert (model.lowerPositionLimit[iq], model.upperPositionLimit[iq]) == (-bound, bound)


def test_mirror_symmetry():
    """Right legs mirror left legs in y: placements, COMs and the signs of Ixy, Iyz."""
    model = load_robot_model()
    mirror = np.diag([1.0, -1.0, 1.0])
    for front, (left, right) in (("front", ("fl", "fr")), ("hind", ("hl", "hr"))):
        for kind in KINDS:
            jl, jr = model.getJointId(f"{left}_{kind}"), model.getJointId(f"{right}_{kind}")
            np.testing.assert_allclose(model.jointPlacements[jr].translation,
                                       mirror @ model.jointPlacements[jl].translation, atol=1e-15, err_msg=front)
            il, ir = model.inertias[jl], model.inertias[jr]
            assert il.mass == ir.mass
            np.testing.assert_allclose(ir.lever, mirror @ il.lever, atol=1e-15)
            np.testing.assert_allclose(ir.inertia, mirror @ il.inertia @ mirror, atol=1e-15)
