import dataclasses
import io
import json
import math
import os
import shutil
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cheetah_ocp.exceptions import OutputFileError, TrajectoryFileError
from cheetah_ocp.files import to_json
from cheetah_ocp.model import DEFAULT_URDF, load_planar_model
from cheetah_ocp.ocp_functions import ocp_functions
from cheetah_ocp.plotting import plot_solution
from cheetah_ocp.problem import Limits, Problem
from cheetah_ocp.shooting import solve_shooting
from cheetah_ocp.trajectory import evaluate, load_solution, save_solution

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def solution(planar_model):
    """A 20 ms drop from rest in 10 intervals: solved in about a second."""
    return solve_shooting(Problem(model=planar_model, horizon=0.02, dt=0.002), compiled=False)


@pytest.fixture(scope="module")
def saved(solution, tmp_path_factory):
    """The arrays and the meta dict of ``solution`` as ``save_solution`` writes them."""
    return _arrays_and_meta(save_solution(solution, tmp_path_factory.mktemp("saved") / "drop.npz"))


def _strict_json(text):
    def refuse(constant):
        raise ValueError(f"not JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def _with(path, arrays, **changes):
    np.savez(path, **{**arrays, **changes})


def _arrays_and_meta(path):
    """The arrays of a saved file and its meta, parsed."""
    with np.load(path) as data:
        arrays = {key: data[key] for key in data.files}
    return arrays, json.loads(str(arrays["meta"]))


def _with_meta(path, arrays, meta, edit):
    meta = json.loads(json.dumps(meta))
    edit(meta)
    _with(path, arrays, meta=np.array(json.dumps(meta)))


def _empty(path, arrays, meta):
    path.write_bytes(b"")


def _npy(path, arrays, meta):
    with open(path, "wb") as handle:
        np.save(handle, arrays["x"])


def _text(path, arrays, meta):
    path.write_text("t, pitch\n0.0, 0.5\n")


def _directory(path, arrays, meta):
    path.mkdir()


def _corrupt_compressed(path, arrays, meta):
    np.savez_compressed(path, **arrays)
    with zipfile.ZipFile(path) as archive:
        offset = archive.getinfo("x.npy").header_offset
    data = bytearray(path.read_bytes())
    name_length, extra_length = struct.unpack("<HH", data[offset + 26:offset + 30])
    data[offset + 30 + name_length + extra_length] = 0xFF  # a deflate block of the reserved type
    path.write_bytes(bytes(data))


def _header_only(key, descr, shape, data=b""):
    """An npz whose member ``key`` is a .npy header announcing ``descr`` and ``shape``, and ``data``."""
    def build(path, arrays, meta):
        np.savez(path, **{k: v for k, v in arrays.items() if k != key})
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(header, {"descr": descr, "fortran_order": False, "shape": shape})
        with zipfile.ZipFile(path, "a") as archive:
            archive.writestr(f"{key}.npy", header.getvalue() + data)

    return build


def _central_directory(offset, value):
    """An npz whose every member's central-directory header has ``value`` (2 bytes) at ``offset``:
    8 holds the flags (bit 0: encrypted), 10 the compression method."""
    def build(path, arrays, meta):
        np.savez(path, **arrays)
        data = bytearray(path.read_bytes())
        start = data.find(b"PK\x01\x02")
        while start != -1:
            data[start + offset:start + offset + 2] = value.to_bytes(2, "little")
            start = data.find(b"PK\x01\x02", start + 1)
        path.write_bytes(bytes(data))

    return build


def _drop(section, key):
    def edit(meta):
        del _section(meta, section)[key]

    return edit


def _set(section, key, value):
    def edit(meta):
        _section(meta, section)[key] = value

    return edit


def _section(meta, section):
    """The object of meta at a dotted path ("problem.limits"), meta itself for None."""
    for key in section.split(".") if section else ():
        meta = meta[key]
    return meta


MALFORMED = {
    "empty file": (_empty, "not an npz/zip archive"),
    "npy renamed npz": (_npy, "not an npz/zip archive"),
    "text file": (_text, "not an npz/zip archive"),
    "directory": (_directory, "is a directory"),
    "corrupt compressed member": (_corrupt_compressed, "invalid block type"),
    "meta a number": (lambda p, a, m: _with(p, a, meta=np.array("5")), "meta is 5, expected an object"),
    "meta an array": (lambda p, a, m: _with(p, a, meta=np.array("[1,2]")), "meta is [1, 2], expected an object"),
    "meta not a string": (lambda p, a, m: _with(p, a, meta=np.array(5.0)), "'meta' has dtype float64"),
    "solver a string": (lambda p, a, m: _with_meta(p, a, m, _set(None, "solver", "ipopt")),
                        "meta 'solver' is \"ipopt\", expected an object"),
    "no solver.cost": (lambda p, a, m: _with_meta(p, a, m, _drop("solver", "cost")), "meta lacks 'solver.cost'"),
    "no optimal": (lambda p, a, m: _with_meta(p, a, m, _drop(None, "optimal")), "meta lacks 'optimal'"),
    "optimal a string": (lambda p, a, m: _with_meta(p, a, m, _set(None, "optimal", "false")),
                         "meta 'optimal' is \"false\", expected true or false"),
    "horizon a word": (lambda p, a, m: _with_meta(p, a, m, _set("problem", "horizon_s", "long")),
                       "malformed meta 'problem'"),
    "cost a word": (lambda p, a, m: _with_meta(p, a, m, _set("solver", "cost", "low")),
                    "meta 'solver.cost' is \"low\", expected a number or null"),
    "cost too large": (lambda p, a, m: _with_meta(p, a, m, _set("solver", "cost", 10**400)),
                       "meta 'solver.cost' is 1000"),
    "horizon too large": (lambda p, a, m: _with_meta(p, a, m, _set("problem", "horizon_s", 10**400)),
                          "malformed meta 'problem'"),
    "horizon a numeric string": (lambda p, a, m: _with_meta(p, a, m, _set("problem", "horizon_s", "0.02")),
                                 "horizon_s must be a number"),
    "x0 booleans": (lambda p, a, m: _with_meta(p, a, m, _set("problem", "x0", [False] * 10)),
                    "x0 must be a list of numbers"),
    "armature a string": (lambda p, a, m: _with_meta(p, a, m, lambda meta: meta["problem"]["model"].update(
        armature="false")), "model.armature must be true or false"),
    "clearance false": (lambda p, a, m: _with_meta(p, a, m, lambda meta: meta["problem"]["limits"].update(
        self_collision_clearance_m=False)), "self_collision_clearance_m must be a number"),
    "another format version": (lambda p, a, m: _with_meta(p, a, m, _set(None, "format_version", 3)),
                               "format version 3, this package reads 1 and 2"),
    "format 1 with format 2's fingerprint": (lambda p, a, m: _with_meta(p, a, m, _set(None, "format_version", 1)),
                                             "the file's problem no longer matches the one it was saved with"),
    "integer of 5000 digits": (lambda p, a, m: _with(p, a, meta=np.array('{"a": ' + "9" * 5000 + "}")),
                               "malformed meta (ValueError"),
    "deeply nested": (lambda p, a, m: _with(p, a, meta=np.array("[" * 100_000 + "]" * 100_000)),
                      "malformed meta (RecursionError"),
    "x strings": (lambda p, a, m: _with(p, a, x=a["x"].astype(str)), "expected real floating point"),
    "x complex": (lambda p, a, m: _with(p, a, x=a["x"].astype(complex)),
                  "'x' has dtype complex128, expected real floating point"),
    "multipliers not finite": (lambda p, a, m: _with(p, a, duals_0=np.full_like(a["duals_0"], np.nan)),
                               "'duals_0' holds non-finite values"),
    "multipliers strings": (lambda p, a, m: _with(p, a, duals_1=a["duals_1"].astype(str)),
                            "'duals_1' has dtype <U32, expected real floating point"),
    "multipliers from 1": (lambda p, a, m: np.savez(p, **{k: v for k, v in a.items() if k != "duals_0"}),
                           "multipliers duals_1, expected duals_0 to duals_0"),
    "limits an array": (lambda p, a, m: _with_meta(p, a, m, _set("problem", "limits", [])),
                        "problem description: limits must be an object, got list"),
    "model a string": (lambda p, a, m: _with_meta(p, a, m, _set("problem", "model", "x")),
                       "problem description: model must be an object, got str"),
    "weights a number": (lambda p, a, m: _with_meta(p, a, m, _set("problem", "weights", 3)),
                         "problem description: weights must be an object, got int"),
    "no clearance": (lambda p, a, m: _with_meta(p, a, m, _drop("problem.limits", "self_collision_clearance_m")),
                     "lacks or garbles field 'self_collision_clearance_m'"),
    "urdf null": (lambda p, a, m: _with_meta(p, a, m, _set("problem.model", "urdf", None)),
                  "model.urdf must be a file name, got None"),
    "no fingerprint": (lambda p, a, m: _with_meta(p, a, m, _drop(None, "fingerprint")), "meta lacks 'fingerprint'"),
    "weights edited": (lambda p, a, m: _with_meta(p, a, m, _set("problem.weights", "R", [2.0] * 4)),
                       "the file's problem no longer matches the one it was saved with"),
    "optimal, not converged": (lambda p, a, m: _with_meta(p, a, m, _set("solver", "converged", False)),
                               "meta 'optimal' is true, but 'solver.converged' false"),
    "iterations negative": (lambda p, a, m: _with_meta(p, a, m, _set("solver", "iterations", -3)),
                            "meta 'solver.iterations' must be an integer >= 0, got -3"),
    "t reversed": (lambda p, a, m: _with(p, a, t=a["t"][::-1]), "'t' is not the problem's node times"),
    "x header announcing 8 TB": (_header_only("x", "<f8", (10**12,), bytes(80)),
                                 "'x' announces 8000000000000 bytes, its member holds 80"),
    "x header without data": (_header_only("x", "<f8", (11, 10)), "'x' announces 880 bytes, its member holds 0"),
    "meta header announcing 4 TB": (_header_only("meta", "<U1", (10**12,)), "'meta' announces 4000000000000"),
    "meta of a million and one characters": (_header_only("meta", "<U1000001", (), bytes(4_000_004)),
                                             "'meta' announces 1000001 characters, more than the 1000000"),
    "multipliers too many": (lambda p, a, m: _with(p, a, duals_0=np.zeros(1101)),
                             "'duals_0' has shape (1101,), more than 1100 multipliers (100 a node)"),
    "URDF path too long": (lambda p, a, m: _with_meta(p, a, m, lambda meta: meta["problem"]["model"].update(
        urdf="/x/" + "a" * 5000 + "/robot.urdf")), "/robot.urdf is not on this machine"),
    "URDF path with a line break": (lambda p, a, m: _with_meta(p, a, m, lambda meta: meta["problem"]["model"].update(
        urdf="/gone/my\ncheckout/robot.urdf")), "its URDF /gone/my\\ncheckout/robot.urdf is not on this machine"),
    "URDF path a directory": (lambda p, a, m: _with_meta(p, a, m, lambda meta: meta["problem"]["model"].update(
        urdf=str(p.parent))), "malformed meta 'problem' ("),
    "members encrypted": (_central_directory(8, 1), "not a cheetah_ocp trajectory file (File "),
    "members of an unknown compression": (_central_directory(10, 99), "That compression method is not supported"),
    "a member name with a line break": (lambda p, a, m: _with(p, a, **{"duals_x\nerror: no": np.zeros(3)}),
                                        "duals_x\\nerror: no"),
    "format 1 without model.urdf": (lambda p, a, m: _with_meta(p, a, m, lambda meta: (
        meta.update(format_version=1), meta["problem"]["model"].pop("urdf"))),
        "malformed meta 'problem' (model.urdf must be a file name, got null)"),
}


@pytest.mark.parametrize("case", MALFORMED)
def test_malformed_file_is_a_one_line_trajectory_file_error(case, saved, tmp_path):
    build, message = MALFORMED[case]
    path = tmp_path / "bad.npz"
    build(path, *saved)
    with pytest.raises(TrajectoryFileError) as info:
        load_solution(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text


def test_a_format_1_file_without_its_urdf_path_is_refused_with_a_model_too(saved, tmp_path):
    """Its fingerprint hashed that path: without it the file cannot be checked, whichever model is given."""
    path = tmp_path / "bad.npz"
    _with_meta(path, *saved, lambda meta: (meta.update(format_version=1), meta["problem"]["model"].update(urdf=5)))
    with pytest.raises(TrajectoryFileError, match=r"malformed meta 'problem' \(model.urdf must be a file name, got 5"):
        load_solution(path, model=load_planar_model("hardware"))


@pytest.mark.parametrize(("path", "message"), [
    (None, "a file path must be a str or a Path, got NoneType"),
    (b"drop.npz", "a file path must be a str or a Path, got bytes"),
    ("drop\0.npz", r"drop\\x00.npz: a file path cannot hold a NUL character"),
])
def test_paths_of_other_types_or_with_a_nul_are_refused_in_one_line(solution, path, message):
    """Saving, loading and plotting take a str or a Path; what else they are given is named in one line."""
    from cheetah_ocp.exceptions import OutputFileError
    from cheetah_ocp.plotting import plot_solution

    for call, error in ((lambda: save_solution(solution, path), TrajectoryFileError),
                        (lambda: load_solution(path), TrajectoryFileError),
                        (lambda: plot_solution(solution, path), OutputFileError)):
        with pytest.raises(error, match=message):
            call()
    with pytest.raises(TrajectoryFileError, match="solution must be a Solution, got str"):
        save_solution("x", "drop.npz")


def test_a_name_too_long_is_a_one_line_trajectory_file_error(tmp_path):
    path = tmp_path / ("a" * 300 + ".npz")
    with pytest.raises(TrajectoryFileError) as info:
        load_solution(path)
    assert str(info.value) == f"{path}: cannot read (File name too long)"


def test_a_file_whose_urdf_changed_since_it_was_saved_is_refused(solution, tmp_path):
    urdf = tmp_path / "robot.urdf"
    shutil.copy(DEFAULT_URDF, urdf)
    problem = dataclasses.replace(solution.problem, model=load_planar_model("hardware", urdf))
    path = save_solution(dataclasses.replace(solution, problem=problem), tmp_path / "drop.npz")
    assert load_solution(path).problem.fingerprint() == problem.fingerprint()
    urdf.write_text(urdf.read_text().replace('<mass value="0.064"/>', '<mass value="0.065"/>', 1))
    with pytest.raises(TrajectoryFileError) as info:
        load_solution(path)
    text = str(info.value)
    assert text.startswith(f"{path}: the file's problem no longer matches the one it was saved with")
    assert f"its URDF {urdf} changed since it was saved" in text and "\n" not in text


def _copied_model(directory, name="mini_cheetah.urdf", edit=None):
    """The hardware model of a copy of the package's URDF in ``directory``, edited by ``edit(text)``."""
    directory.mkdir(parents=True, exist_ok=True)
    urdf = directory / name
    text = DEFAULT_URDF.read_text()
    urdf.write_text(edit(text) if edit else text)
    return load_planar_model("hardware", urdf)


def test_the_fingerprints_do_not_depend_on_where_the_urdf_lies(tmp_path):
    """A copy of the URDF elsewhere, under another name, is the same robot: the same fingerprints
    (and so one dataset, and the compiled functions' keys); an edited copy is another."""
    default = Problem()
    for directory, name in ((tmp_path / "a", "mini_cheetah.urdf"), (tmp_path / "b" / "c", "robot.urdf")):
        copy = Problem(model=_copied_model(directory, name))
        assert copy.model.urdf != default.model.urdf
        assert copy.fingerprint() == default.fingerprint()
        assert copy.model_fingerprint() == default.model_fingerprint()
        assert copy.dynamics_fingerprint() == default.dynamics_fingerprint()
        assert copy.structure_fingerprint() == default.structure_fingerprint()
        # format 1 hashed the path too
        assert copy.fingerprint(urdf_path=str(copy.model.urdf)) != default.fingerprint(urdf_path=str(DEFAULT_URDF))
    heavier = Problem(model=_copied_model(tmp_path / "d", edit=lambda text: text.replace(
        '<mass value="0.064"/>', '<mass value="0.065"/>', 1)))
    assert heavier.fingerprint() != default.fingerprint()
    assert heavier.model_fingerprint() != default.model_fingerprint()


def test_a_file_of_another_checkout_loads_with_the_packages_urdf(solution, tmp_path):
    """A file whose URDF is not on this machine, and has the package's name and content, loads
    with the package's URDF; under another name, or with other content, it is refused in one line."""
    checkout = tmp_path / "elsewhere" / "urdf"
    problem = dataclasses.replace(solution.problem, model=_copied_model(checkout))
    path = save_solution(dataclasses.replace(solution, problem=problem), tmp_path / "drop.npz")
    shutil.rmtree(tmp_path / "elsewhere")
    loaded = load_solution(path)
    assert loaded.problem.model.urdf == DEFAULT_URDF
    assert loaded.problem.fingerprint() == solution.problem.fingerprint()
    np.testing.assert_array_equal(loaded.xs, solution.xs)
    np.testing.assert_array_equal(loaded.us, solution.us)
    # a path this machine cannot even look up (too long) is not here either
    arrays, meta = _arrays_and_meta(path)
    meta["problem"]["model"]["urdf"] = "/x/" + "a" * 5000 + "/mini_cheetah.urdf"
    _with(tmp_path / "long.npz", arrays, meta=np.array(json.dumps(meta)))
    assert load_solution(tmp_path / "long.npz").problem.model.urdf == DEFAULT_URDF

    renamed = dataclasses.replace(solution.problem, model=_copied_model(checkout, "robot.urdf"))
    path = save_solution(dataclasses.replace(solution, problem=renamed), tmp_path / "renamed.npz")
    shutil.rmtree(checkout)
    with pytest.raises(TrajectoryFileError) as info:
        load_solution(path)
    assert str(info.value) == (f"{path}: its URDF {checkout / 'robot.urdf'} is not on this machine "
                               "(load_solution(path, model=...) takes the model)")
    assert load_solution(path, model=load_planar_model("hardware")).problem.fingerprint() == \
        solution.problem.fingerprint()

    edited = _copied_model(checkout, edit=lambda text: text.replace('<mass value="0.064"/>',
                                                                     '<mass value="0.065"/>', 1))
    path = save_solution(dataclasses.replace(solution, problem=dataclasses.replace(solution.problem, model=edited)),
                         tmp_path / "edited.npz")
    shutil.rmtree(checkout)
    with pytest.raises(TrajectoryFileError) as info:
        load_solution(path)
    text = str(info.value)
    assert text.startswith(f"{path}: the file's problem no longer matches the one it was saved with")
    assert f"read in place of {checkout / 'mini_cheetah.urdf'} (not on this machine)" in text and "\n" not in text


def test_a_format_1_file_of_a_deleted_checkout_loads():
    """``tests/data/format1_drop.npz``: written by the package before 2026-12-22 (format 1, whose
    fingerprint hashed the URDF's path), from a copy of the URDF in a directory deleted since
    (``/tmp/format1_checkout``): a converged 20 ms drop from 30 deg, solved by the IP."""
    path = Path(__file__).parent / "data" / "format1_drop.npz"
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
    assert meta["format_version"] == 1 and not Path(meta["urdf"]).exists()
    loaded = load_solution(path)
    assert loaded.problem.model.urdf == DEFAULT_URDF and loaded.converged and loaded.solver == "ip"
    assert loaded.problem.horizon == pytest.approx(0.02) and loaded.problem.N == 20
    assert loaded.xs[0, 0] == pytest.approx(np.deg2rad(30.0))
    assert loaded.problem.fingerprint(urdf_path=meta["urdf"]) == meta["fingerprint"]
    # the same problem built here has the same (format 2) fingerprint
    here = Problem(horizon=0.02).with_initial_pitch(np.deg2rad(30.0))
    assert loaded.problem.fingerprint() == here.fingerprint()
    # and its trajectory passes this package's checks of that drop, at the cost it was saved with
    functions = ocp_functions(here, compiled=False)
    checked = evaluate(here, loaded.xs, loaded.us, functions, cost=loaded.cost,
                       status=loaded.status, converged=True, iterations=loaded.iterations, solve_time=0.0,
                       solver="ip", stats={})
    assert checked.max_constraint_violation < 1e-6 and checked.resimulation_gap_deg < 1e-3
    assert functions.cost(loaded.xs, loaded.us) == pytest.approx(meta["solver"]["cost"], rel=1e-9)


UNSAVEABLE = {
    "diverged states": (lambda s: dataclasses.replace(s, xs=np.full_like(s.xs, np.nan), converged=False),
                        "'x' holds non-finite values"),
    "torques one short": (lambda s: dataclasses.replace(s, us=s.us[:-1]), "'u' has shape (9, 4), expected (10, 4)"),
    "integer torques": (lambda s: dataclasses.replace(s, us=s.us.astype(int)),
                        "'u' has dtype int64, expected real floating point"),
    "converged a string": (lambda s: dataclasses.replace(s, converged="yes"),
                           "meta 'solver.converged' is \"yes\", expected true or false"),
    "iterations negative": (lambda s: dataclasses.replace(s, iterations=-1),
                            "meta 'solver.iterations' must be an integer >= 0"),
    "stats not JSON": (lambda s: dataclasses.replace(s, stats={"handle": object()}),
                       "its report or stats are not JSON (TypeError: Object of type object is not JSON serializable)"),
    "multipliers not finite": (lambda s: dataclasses.replace(s, duals=(np.full(3, np.inf),)),
                               "'duals_0' holds non-finite values"),
}


@pytest.mark.parametrize("case", UNSAVEABLE)
def test_a_solution_no_file_can_hold_is_not_written(case, solution, tmp_path):
    """``save_solution`` refuses, in one line and before writing anything, what ``load_solution`` would."""
    change, message = UNSAVEABLE[case]
    path = tmp_path / "drop.npz"
    with pytest.raises(TrajectoryFileError) as info:
        save_solution(change(solution), path)
    text = str(info.value)
    assert text.startswith(f"{path}: not written: ") and message in text and "\n" not in text
    assert list(tmp_path.iterdir()) == []


def test_new_file_follows_umask_and_overwritten_file_keeps_its_mode(solution, tmp_path):
    path = tmp_path / "drop.npz"
    previous = os.umask(0o022)
    try:
        save_solution(solution, path)
        assert path.stat().st_mode & 0o777 == 0o644
        path.chmod(0o640)
        save_solution(solution, path)
        assert path.stat().st_mode & 0o777 == 0o640
    finally:
        os.umask(previous)
    assert [p.name for p in tmp_path.iterdir()] == ["drop.npz"]


def test_longest_file_names_save(solution, tmp_path):
    path = tmp_path / ("d" * 246 + ".npz")
    assert len(path.name) == 250
    save_solution(solution, path)
    assert load_solution(path).cost == solution.cost
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_to_json_writes_non_finite_floats_as_null():
    value = {"a": [1.0, float("nan"), (np.float32("inf"), {"b": -math.inf})], "c": np.float64(2.5),
             "d": "text", "e": None, "f": 3, "g": np.float64("nan")}
    assert _strict_json(to_json(value)) == {"a": [1.0, None, [None, {"b": None}]], "c": 2.5, "d": "text",
                                            "e": None, "f": 3, "g": None}


def test_to_json_writes_numpy_scalars_and_arrays():
    value = {"i": np.int64(15), "b": np.bool_(True), "a": np.array([1.0, np.nan]), "m": np.eye(2, dtype=int)}
    assert _strict_json(to_json(value)) == {"i": 15, "b": True, "a": [1.0, None], "m": [[1, 0], [0, 1]]}


def test_non_finite_report_round_trips_as_nan(solution, tmp_path):
    failed = dataclasses.replace(solution, cost=math.nan, resimulation_gap_deg=math.inf, converged=False)
    path = save_solution(failed, tmp_path / "failed.npz")
    with np.load(path) as data:
        meta = _strict_json(str(data["meta"]))
    assert meta["solver"]["cost"] is None and meta["solver"]["resimulation_gap_deg"] is None
    loaded = load_solution(path)
    assert math.isnan(loaded.cost) and math.isnan(loaded.resimulation_gap_deg) and not loaded.converged
    assert loaded.max_constraint_violation == solution.max_constraint_violation


@pytest.mark.parametrize("where", ["state", "initial state", "torque"])
def test_a_trajectory_that_is_not_finite_has_no_cost(solution, where):
    """A diverged backend may report any cost (Ipopt's Invalid_Number_Detected: 0.0), and coal and the
    re-simulation take no infinite angles or torques: ``evaluate`` reports NaN for all three."""

    xs, us = solution.xs.copy(), solution.us.copy()
    if where == "state":
        xs[5, 3] = np.inf
    elif where == "initial state":
        xs[0, 2] = np.nan
    else:
        us[3, 1] = np.nan
    functions = ocp_functions(solution.problem, compiled=False)
    with np.errstate(all="ignore"):
        diverged = evaluate(solution.problem, xs, us, functions, cost=0.0, status="Invalid_Number_Detected",
                            converged=False, iterations=3, solve_time=0.1, solver="ipopt", stats={})
        kept = evaluate(solution.problem, solution.xs, solution.us, functions, cost=solution.cost, status="x",
                        converged=True, iterations=3, solve_time=0.1, solver="ipopt", stats={})
    assert math.isnan(diverged.cost) and kept.cost == solution.cost
    assert math.isnan(diverged.resimulation_gap_deg) and kept.resimulation_gap_deg < 1e-6
    assert math.isnan(diverged.min_link_distance) and diverged.closest_links == ("", "")  # not measured
    assert kept.min_link_distance == pytest.approx(solution.min_link_distance, abs=1e-6)  # coal: to about 1e-9


def _read_only_directory(tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only directories")
    directory = tmp_path / "read_only"
    directory.mkdir()
    directory.chmod(0o500)
    return directory / "drop.png"


def _under_a_file(tmp_path):
    (tmp_path / "file").write_text("")
    return tmp_path / "file" / "drop.png"


@pytest.mark.parametrize("target", [_read_only_directory, _under_a_file])
def test_plot_to_unwritable_path_is_an_output_file_error(solution, tmp_path, target):
    path = target(tmp_path)
    with pytest.raises(OutputFileError) as info:
        plot_solution(solution, path)
    text = str(info.value)
    assert text.startswith(f"{path}: cannot write (") and "\n" not in text


def test_plot_writes_a_png_of_the_longest_name(solution, tmp_path):
    path = plot_solution(solution, tmp_path / ("d" * 246 + ".png"))
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_a_file_holds_its_models_numbers(solution, saved, tmp_path):
    """A solution of a model that the file's URDF, variant and armature do not rebuild (here:
    its armature edited, as another SagittalSpec would give) is refused on load with a line
    naming what differs, and loads given that model; a file without the numbers (written
    before they were saved) still loads, one with garbled numbers does not."""
    edited = load_planar_model()
    edited.model.armature[3] *= 10
    problem = dataclasses.replace(solution.problem, model=edited)
    path = save_solution(dataclasses.replace(solution, problem=problem), tmp_path / "edited.npz")
    with pytest.raises(TrajectoryFileError) as info:
        load_solution(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ") and "'armature' differs" in text and "model=" in text and "\n" not in text
    loaded = load_solution(path, model=edited)
    assert loaded.problem.model is edited and np.array_equal(loaded.xs, solution.xs)
    arrays, meta = saved
    older = tmp_path / "older.npz"
    _with_meta(older, arrays, meta, lambda m: m.pop("model_numbers"))
    assert np.array_equal(load_solution(older).xs, solution.xs)
    garbled = tmp_path / "garbled.npz"
    _with_meta(garbled, arrays, meta, lambda m: m["model_numbers"].update(gravity=["down"]))
    with pytest.raises(TrajectoryFileError, match="meta 'model_numbers' lacks or garbles 'gravity'"):
        load_solution(garbled)
    huge = tmp_path / "huge.npz"
    _with_meta(huge, arrays, meta, lambda m: m["model_numbers"].update(gravity=[0, 0, 10**400]))
    with pytest.raises(TrajectoryFileError, match="meta 'model_numbers' lacks or garbles 'gravity'"):
        load_solution(huge)
    extra = tmp_path / "extra.npz"
    _with_meta(extra, arrays, meta, lambda m: m["model_numbers"].update(spring=[1.0]))
    with pytest.raises(TrajectoryFileError, match=r"other entries .*: spring"):
        load_solution(extra)


def test_the_figure_draws_shared_bounds_gray_and_names_the_drop(solution):
    """The front and hind motors share their torque limits (18 / 26 N m): one gray line each, named; in
    the collision-free box the joints' angle bounds differ: each in its joint's colour."""
    from matplotlib.colors import to_hex

    from cheetah_ocp.plotting import solution_figure

    figure = solution_figure(solution)
    pitch, torque, angles = figure.axes[0], figure.axes[3], figure.axes[1]
    assert pitch.get_title() == f"{solution.solver}: {solution.status}; drop from +0.0 deg at +0.0 deg/s"
    levels = sorted(line.get_ydata()[0] for line in torque.lines if line.get_linestyle() == "--")
    assert levels == [-26.0, -18.0, 18.0, 26.0]
    assert {to_hex(line.get_color()) for line in torque.lines if line.get_linestyle() == "--"} == {to_hex("gray")}
    names = sorted(text.get_text() for text in torque.texts)
    assert names == ["front_hip, hind_hip"] * 2 + ["front_knee, hind_knee"] * 2
    assert [text.get_text() for text in angles.texts] == ["all joints"] * 2  # the mechanical box: +-2.6 rad for all
    boxed = dataclasses.replace(solution, problem=dataclasses.replace(
        solution.problem, limits=Limits.for_model(solution.problem.model, "collision_free")))
    angles = solution_figure(boxed).axes[1]
    curves = [line for line in angles.lines if line.get_linestyle() == "-"]
    bounds = [line for line in angles.lines if line.get_linestyle() == "--"]
    coloured = {to_hex(line.get_color()) for line in bounds} - {to_hex("gray")}
    assert coloured <= {to_hex(line.get_color()) for line in curves} and len(coloured) >= 3
