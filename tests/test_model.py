"""The sagittal reduction: coordinates, limits, armature, and that it is the exact
projection of the 3D dynamics under symmetric motion (Mini Cheetah and two other
quadrupeds from example-robot-data); the CLI; wrong inputs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from cheetah_ocp.exceptions import ModelError
from cheetah_ocp.model import (
    COORDINATES,
    DEFAULT_URDF,
    GEAR_RATIOS,
    MINI_CHEETAH,
    ROTOR_INERTIA,
    SagittalSpec,
    load_planar_model,
    load_robot_model,
    main,
    reduce_to_sagittal,
)

N_STATES = 20


def _symmetric(M: np.ndarray) -> np.ndarray:
    """Pinocchio's CRBA fills the upper triangle only."""
    return np.triu(M) + np.triu(M, 1).T


def _embedding(model3: pin.Model, spec: SagittalSpec, q2: np.ndarray, v2: np.ndarray):
    """Map a sagittal state to the 3D model's symmetric state.

    Returns q3, v3 = J v2, J (nv3 x nv2) and Jdot v2. The 3D free flyer's velocity
    is in its local frame: v_lin = R(pitch)^T [xd, 0, zd], omega = [0, pitchd, 0];
    each URDF joint of a pair gets the pair's angle and rate; locked joints stay at 0.
    """
    x, z, pitch = q2[:3]
    R = pin.utils.rotate("y", pitch)
    q3 = pin.neutral(model3)
    q3[:3] = [x, 0.0, z]
    q3[3:7] = pin.Quaternion(R).coeffs()  # (x, y, z, w), Pinocchio's order
    J = np.zeros((model3.nv, 3 + len(spec.pairs)))
    J[0:3, 0] = R.T @ [1.0, 0.0, 0.0]
    J[0:3, 1] = R.T @ [0.0, 0.0, 1.0]
    J[4, 2] = 1.0  # angular velocity about local y = world y
    for k, (_, left, right) in enumerate(spec.pairs):
        for name in (left, right):
            jid = model3.getJointId(name)
            q3[model3.idx_qs[jid]] = q2[3 + k]
            J[model3.idx_vs[jid], 3 + k] = 1.0
    v3 = J @ v2
    # Only the free flyer's linear part of J depends on q: d/dt (R^T p_dot) at fixed
    # p_dot (the part of d/dt v3 that J a2 does not hold) is Rdot^T p_dot
    # = (R [omega]x)^T p_dot = -[omega]x R^T p_dot = -omega x v_lin, omega = [0, pitchd, 0].
    jdot_v = np.zeros(model3.nv)
    jdot_v[:3] = -np.cross([0.0, v2[2], 0.0], v3[:3])
    return q3, v3, J, jdot_v


def _assert_projection(model3: pin.Model, model2: pin.Model, spec: SagittalSpec, tol: float = 1e-10) -> None:
    """M2 = J^T M3 J and nle2 = J^T (nle3 + M3 Jdot v2) at random states.

    Under the constraint v3 = J v2, a3 = J a2 + Jdot v2; projecting the 3D equations
    of motion on the admissible velocities (the constraint forces do no work) gives
    J^T M3 J a2 + J^T (M3 Jdot v2 + nle3) = J^T tau3.
    """
    rng = np.random.default_rng(0)
    data3, data2 = model3.createData(), model2.createData()
    for _ in range(N_STATES):
        q2 = np.concatenate([rng.uniform(-1.0, 1.0, 2), rng.uniform(-np.pi, np.pi, model2.nq - 2)])
        v2 = rng.uniform(-5.0, 5.0, model2.nv)
        q3, v3, J, jdot_v = _embedding(model3, spec, q2, v2)
        M3 = _symmetric(pin.crba(model3, data3, q3))
        M2 = _symmetric(pin.crba(model2, data2, q2))
        nle3 = pin.nonLinearEffects(model3, data3, q3, v3)
        nle2 = pin.nonLinearEffects(model2, data2, q2, v2)
        np.testing.assert_allclose(M2, J.T @ M3 @ J, rtol=0, atol=tol)
        np.testing.assert_allclose(nle2, J.T @ (nle3 + M3 @ jdot_v), rtol=0, atol=tol)


# --- Mini Cheetah ------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["hardware", "paper"])
def test_mass_preserved(variant):
    full = load_robot_model(variant=variant)
    planar = load_planar_model(variant)
    assert planar.total_mass == pytest.approx(pin.computeTotalMass(full), abs=1e-12)
    expected = 8.252 + 4 * (0.532 if variant == "hardware" else 0.5)
    assert planar.total_mass == pytest.approx(expected, abs=1e-9)


def test_coordinates(planar_model):
    model = planar_model.model
    assert model.nq == model.nv == 7
    assert COORDINATES == ("x", "z", "pitch", "front_hip", "front_knee", "hind_hip", "hind_knee")
    assert planar_model.joint_names == COORDINATES[3:]
    assert list(model.names) == ["universe", "root_joint", *COORDINATES[3:]]
    assert [model.idx_qs[model.getJointId(n)] for n in COORDINATES[3:]] == [3, 4, 5, 6]
    assert planar_model.summary()["coordinates"] == list(COORDINATES)
    assert planar_model.urdf_joints == (("fl_hip", "fr_hip"), ("fl_knee", "fr_knee"),
                                        ("hl_hip", "hr_hip"), ("hl_knee", "hr_knee"))


def test_root_order_and_pitch_sign(planar_model):
    """q[0] moves the trunk along x, q[1] along z; positive pitch (about +y) puts the nose down."""
    model, data = planar_model.model, planar_model.model.createData()
    trunk = model.getFrameId("trunk")

    def trunk_pose(q):
        pin.framesForwardKinematics(model, data, q)
        return data.oMf[trunk]

    np.testing.assert_allclose(trunk_pose(np.r_[0.3, 0, 0, 0, 0, 0, 0]).translation, [0.3, 0, 0], atol=1e-15)
    np.testing.assert_allclose(trunk_pose(np.r_[0, 0.3, 0, 0, 0, 0, 0]).translation, [0, 0, 0.3], atol=1e-15)
    pitch = 0.4
    pose = trunk_pose(np.r_[0, 0, pitch, 0, 0, 0, 0])
    np.testing.assert_allclose(pose.rotation, pin.utils.rotate("y", pitch), atol=1e-15)
    nose = pose.act(np.array([0.19, 0.0, 0.0]))
    assert nose[2] == pytest.approx(-0.19 * np.sin(pitch))


def test_pair_limits(planar_model):
    np.testing.assert_array_equal(planar_model.motor_torque_limit, [18.0, 26.0, 18.0, 26.0])
    np.testing.assert_array_equal(planar_model.pair_torque_limit, 2 * planar_model.motor_torque_limit)
    np.testing.assert_array_equal(planar_model.velocity_limit, [40.0, 26.0, 40.0, 26.0])
    np.testing.assert_array_equal(planar_model.joint_lower, [-2.6] * 4)
    np.testing.assert_array_equal(planar_model.joint_upper, [2.6] * 4)
    joints = planar_model.summary()["joints"]
    assert [j["pair_torque_limit_nm"] for j in joints] == [36.0, 52.0, 36.0, 52.0]


def test_armature(planar_model, paper_model):
    per_pair = [2 * GEAR_RATIOS[kind] ** 2 * ROTOR_INERTIA for kind in ("hip", "knee", "hip", "knee")]
    np.testing.assert_allclose(planar_model.model.armature, [0, 0, 0, *per_pair], rtol=1e-15)
    assert per_pair[0] == pytest.approx(2 * 2.268e-3, rel=1e-3)
    assert per_pair[1] == pytest.approx(2 * 5.484e-3, rel=1e-3)
    assert planar_model.armature
    np.testing.assert_array_equal(paper_model.model.armature, np.zeros(7))
    assert not paper_model.armature
    # Explicit switches override the variant's default.
    assert not load_planar_model("hardware", armature=False).model.armature.any()
    np.testing.assert_allclose(load_planar_model("paper", armature=True).model.armature[3:], per_pair)


@pytest.mark.parametrize("variant", ["hardware", "paper"])
def test_projection_mini_cheetah(variant):
    full = load_robot_model(variant=variant)
    _assert_projection(full, reduce_to_sagittal(full, MINI_CHEETAH, armature=False), MINI_CHEETAH)


@pytest.mark.parametrize("variant", ["hardware", "paper"])
def test_symmetric_motion_solves_3d_dynamics(variant):
    """The sagittal motion is a motion of the free 3D robot: each motor gives half the
    pair torque, no external wrench, and the ab/ad motors hold mirror torques.

    The projection identity holds for any robot; this needs the left/right inertias
    to be mirror images, which the Mini Cheetah URDF has exactly.
    """
    full = load_robot_model(variant=variant)
    planar = reduce_to_sagittal(full, MINI_CHEETAH, armature=False)
    data3, data2 = full.createData(), planar.createData()
    rng = np.random.default_rng(0)
    for _ in range(N_STATES):
        q2, v2 = rng.uniform(-2.0, 2.0, 7), rng.uniform(-5.0, 5.0, 7)
        tau2 = np.r_[0.0, 0.0, 0.0, rng.uniform(-30.0, 30.0, 4)]
        a2 = pin.aba(planar, data2, q2, v2, tau2)
        q3, v3, J, jdot_v = _embedding(full, MINI_CHEETAH, q2, v2)
        tau3 = pin.rnea(full, data3, q3, v3, J @ a2 + jdot_v)
        np.testing.assert_allclose(tau3[:6], 0.0, atol=1e-10)
        for k, (_, left, right) in enumerate(MINI_CHEETAH.pairs):
            for name in (left, right):
                assert tau3[full.idx_vs[full.getJointId(name)]] == pytest.approx(tau2[3 + k] / 2, abs=1e-10)
        abad = {name: tau3[full.idx_vs[full.getJointId(name)]] for name in MINI_CHEETAH.locked}
        assert abad["fl_abad"] == pytest.approx(-abad["fr_abad"], abs=1e-10)
        assert abad["hl_abad"] == pytest.approx(-abad["hr_abad"], abs=1e-10)


def test_feet_frames(planar_model):
    """The sagittal foot frames sit 0.195 m below the knees, midway between the URDF feet."""
    model = planar_model.model
    for end in ("front", "hind"):
        frame = model.frames[model.getFrameId(f"{end}_foot")]
        assert model.names[frame.parentJoint] == f"{end}_knee"
        np.testing.assert_allclose(frame.placement.translation, [0.0, 0.0, -0.195], atol=1e-15)


# --- Other quadrupeds from example-robot-data ---------------------------------------


def _spec(locked: str, names: dict[str, str], legs: tuple[str, str, str, str], foot: str) -> SagittalSpec:
    fl, fr, hl, hr = legs
    pairs = tuple((f"{end}_{kind}", f"{left}_{names[kind]}", f"{right}_{names[kind]}")
                  for end, left, right in (("front", fl, fr), ("hind", hl, hr)) for kind in ("hip", "knee"))
    return SagittalSpec(
        locked=tuple(f"{leg}_{locked}" for leg in legs),
        pairs=pairs,
        feet=(("front_foot", f"{fl}_{foot}", f"{fr}_{foot}"), ("hind_foot", f"{hl}_{foot}", f"{hr}_{foot}")),
    )


OTHER_ROBOTS = {
    # Solo12: HAA ab/ad, HFE hip, KFE knee; frames FL_FOOT, ...
    "solo12": _spec("HAA", {"hip": "HFE", "knee": "KFE"}, ("FL", "FR", "HL", "HR"), "FOOT"),
    # Go1: *_hip_joint is the ab/ad; thigh and calf are hip and knee; rear legs RL/RR.
    "go1": _spec("hip_joint", {"hip": "thigh_joint", "knee": "calf_joint"}, ("FL", "FR", "RL", "RR"), "foot"),
}


@pytest.fixture(scope="module", params=sorted(OTHER_ROBOTS))
def other_robot(request):
    example_robot_data = pytest.importorskip("example_robot_data")
    return request.param, example_robot_data.load(request.param).model


def test_other_robot_reduction(other_robot):
    name, full = other_robot
    spec = OTHER_ROBOTS[name]
    planar = reduce_to_sagittal(full, spec)
    assert planar.nq == planar.nv == 7
    assert pin.computeTotalMass(planar) == pytest.approx(pin.computeTotalMass(full), abs=1e-12)
    np.testing.assert_array_equal(planar.armature, np.zeros(7))
    for end in ("front", "hind"):
        assert planar.existFrame(f"{end}_foot")
    _assert_projection(full, planar, spec)


# --- The command line ----------------------------------------------------------------


def test_cli_text(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "variant=hardware" in out
    assert "total mass: 10.3800 kg" in out
    assert "x, z, pitch, front_hip, front_knee, hind_hip, hind_knee" in out


def test_cli_json(capsys):
    assert main(["--model", "paper", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["variant"] == "paper"
    assert summary["nq"] == summary["nv"] == 7
    assert summary["total_mass_kg"] == pytest.approx(10.252)
    assert [j["armature_kgm2"] for j in summary["joints"]] == [0.0] * 4


def test_cli_errors(tmp_path, capsys):
    missing = tmp_path / "missing.urdf"
    assert main(["--urdf", str(missing)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == f"error: {missing}: URDF file not found\n"

    with pytest.raises(SystemExit) as exit_info:
        main(["--model", "cat"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'cat'" in err
    assert "'hardware'" in err and "'paper'" in err


def test_cli_module_error_is_one_line(tmp_path):
    """``python -m cheetah_ocp.model`` on a URDF that Pinocchio rejects: one line, exit 2."""
    bad = tmp_path / "bad.urdf"
    bad.write_text(DEFAULT_URDF.read_text().replace('<mass value="0.064"/>', '<mass value="abc"/>', 1))
    result = subprocess.run([sys.executable, "-m", "cheetah_ocp.model", "--urdf", str(bad)],
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 2
    assert result.stdout == ""
    assert result.stderr == f"error: {bad}: malformed URDF (Inertial: mass [abc] is not a float)\n"


# --- Wrong inputs -------------------------------------------------------------------


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_missing_urdf(tmp_path):
    path = tmp_path / "nowhere.urdf"
    with pytest.raises(ModelError, match="URDF file not found") as info:
        load_planar_model(urdf=path)
    assert str(info.value) == f"{path}: URDF file not found"


def test_a_urdf_name_too_long(tmp_path):
    path = tmp_path / ("a" * 300 + ".urdf")
    with pytest.raises(ModelError) as info:
        load_planar_model("hardware", path)
    assert str(info.value) == f"{path}: cannot read the URDF (File name too long)"


def test_malformed_xml(tmp_path):
    path = _write(tmp_path, "bad.urdf", "<robot name='x'><link name='a'></robot>")
    with pytest.raises(ModelError) as info:
        load_planar_model(urdf=path)
    assert str(info.value).startswith(f"{path}: malformed URDF (mismatched tag: line 1")


def test_not_a_robot(tmp_path):
    path = _write(tmp_path, "html.urdf", "<html></html>")
    with pytest.raises(ModelError, match=r"root element is <html>, expected <robot>"):
        load_planar_model(urdf=path)


def test_unknown_variant():
    with pytest.raises(ModelError) as info:
        load_planar_model("cat")
    assert str(info.value) == "unknown model variant 'cat' (expected one of: hardware, paper)"


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"variant": ["paper"]}, r"unknown model variant \['paper'\]"),
    ({"armature": "no"}, "armature must be True, False or None, got 'no'"),
    ({"spec": "mini cheetah"}, "spec must be a SagittalSpec, got str"),
    ({"urdf": 5}, "urdf must be a file path or None, got int"),
])
def test_arguments_of_other_types_are_refused(kwargs, message):
    """Not a string for the variant, a truthy string for a flag: refused in one line, not taken as True."""
    with pytest.raises(ModelError, match=message):
        load_planar_model(**kwargs)


@pytest.mark.parametrize("variant", ["hardware", "paper"])
@pytest.mark.parametrize(
    ("old", "new", "problem"),
    [
        ('<mass value="0.064"/>', '<mass value="abc"/>', "Inertial: mass [abc] is not a float"),
        ('<child link="fl_shank"/>', '<child link="fl_shin"/>',
         "Failed to build tree: child link [fl_shin] of joint [fl_knee] not found"),
        ('type="revolute"', 'type="wobbly"', "Joint [fl_abad] has no known type [wobbly]"),
    ],
)
def test_urdf_that_pinocchio_rejects(tmp_path, capfd, variant, old, new, problem):
    """Valid XML, invalid URDF: the file and urdfdom's reason in one line, nothing on stderr."""
    path = _write(tmp_path, "bad.urdf", DEFAULT_URDF.read_text().replace(old, new, 1))
    with pytest.raises(ModelError) as info:
        load_planar_model(variant, urdf=path)
    assert str(info.value) == f"{path}: malformed URDF ({problem})"
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize("variant", ["hardware", "paper"])
def test_urdf_without_boots(tmp_path, variant):
    text = DEFAULT_URDF.read_text()
    for leg in ("fl", "fr", "hl", "hr"):
        text = text.replace(f'"{leg}_boot"', f'"{leg}_weight"')
    path = _write(tmp_path, "bootless.urdf", text)
    with pytest.raises(ModelError) as info:
        load_planar_model(variant, urdf=path)
    assert str(info.value) == (f"{path}: the URDF lacks the boot link(s) fl_boot, fr_boot, hl_boot, hr_boot "
                               "that the spec names")


def test_urdf_without_spec_joint(tmp_path):
    path = _write(tmp_path, "renamed.urdf", DEFAULT_URDF.read_text().replace('"fl_abad"', '"fl_hip_aa"'))
    with pytest.raises(ModelError) as info:
        load_planar_model(urdf=path)
    assert str(info.value) == f"{path}: model 'mini_cheetah' has no joint 'fl_abad'"


def test_reduction_rejects_non_mirror_pair():
    full = load_robot_model()
    spec = SagittalSpec(locked=MINI_CHEETAH.locked,
                        pairs=(("hip", "fl_hip", "hl_hip"), *MINI_CHEETAH.pairs[1:]))
    with pytest.raises(ModelError, match="'fl_hip' and 'hl_hip' are not mirror images in x and z"):
        reduce_to_sagittal(full, spec)


def test_reduction_rejects_left_over_joints():
    """A joint neither locked nor paired would drop its bodies (and their mass)."""
    full = load_robot_model()
    spec = SagittalSpec(locked=MINI_CHEETAH.locked, pairs=MINI_CHEETAH.pairs[:2])
    with pytest.raises(ModelError, match="joints hl_hip, hl_knee, hr_hip, hr_knee are neither locked nor in a pair"):
        reduce_to_sagittal(full, spec)


def test_reduction_rejects_fixed_base():
    fixed = pin.buildModelFromUrdf(str(DEFAULT_URDF))
    with pytest.raises(ModelError, match="has no free-flyer root joint"):
        reduce_to_sagittal(fixed, MINI_CHEETAH)
