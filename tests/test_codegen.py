"""The compile cache: libraries built concurrently, named by their content, loaded when built."""

from __future__ import annotations

import dataclasses
import json
import re
import signal
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from cheetah_ocp import codegen


def _groups() -> list[tuple[list[ca.Function], str]]:
    x = ca.SX.sym("x", 3)
    square = ca.Function("square", [x], [x * x])
    norm = ca.Function("norm", [x], [ca.norm_2(x)])
    twice = ca.Function("twice", [x], [2 * x])
    return [([square, norm], "test_first"), ([twice], "test_second")]


@pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")
def test_libraries_compile_together_and_load_from_the_cache(tmp_path, monkeypatch):
    """Two groups build two libraries in one call; the compiled Functions give the SX values;
    a second call loads the same files without compiling them again."""
    monkeypatch.setenv("CHEETAH_OCP_CACHE", str(tmp_path))
    groups = _groups()
    made = codegen.compile_libraries(groups)
    x = np.array([1.0, -2.0, 3.0])
    for (functions, _), compiled in zip(groups, made, strict=True):
        assert [f.name() for f in compiled] == [f.name() for f in functions]
        for original, external in zip(functions, compiled, strict=True):
            np.testing.assert_allclose(np.asarray(external(x)), np.asarray(original(x)), rtol=1e-15)
    libraries = sorted(tmp_path.glob("*.so"))
    assert [path.name.split("_")[1] for path in libraries] == ["first", "second"]
    assert not list(tmp_path.glob("*.tmp"))  # written atomically
    stamps = [path.stat().st_mtime_ns for path in libraries]
    codegen.compile_libraries(_groups())
    assert sorted(tmp_path.glob("*.so")) == libraries
    assert [path.stat().st_mtime_ns for path in libraries] == stamps


@pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")
def test_a_failing_compile_raises(tmp_path, monkeypatch):
    """A source the compiler refuses raises once the others are built, and leaves no file of its own."""
    monkeypatch.setenv("CHEETAH_OCP_CACHE", str(tmp_path / "cache"))
    broken, fine = tmp_path / "broken.c", tmp_path / "fine.c"
    broken.write_text("this is not C\n")
    fine.write_text("int answer(void) { return 42; }\n")
    with pytest.raises(subprocess.CalledProcessError):
        codegen.compiled_libraries([(broken, "test_broken"), (fine, "test_fine")])
    files = [path.name for path in (tmp_path / "cache").iterdir()]
    assert len(files) == 1 and re.fullmatch(r"test_fine_[0-9a-f]{16}\.so", files[0]), files


@pytest.mark.skipif(not hasattr(signal, "SIGALRM"), reason="needs SIGALRM")
def test_an_interrupted_build_stops_its_compilers_and_leaves_no_file(tmp_path, monkeypatch):
    """A build interrupted while its compiler runs (a stand-in that writes its output, then
    hangs) kills that compiler and removes its partial file."""
    slow = tmp_path / "slow-cc"
    slow.write_text('#!/bin/sh\nfor last; do :; done\necho partial > "$last"\nexec sleep 60\n')
    slow.chmod(0o755)
    monkeypatch.setenv("CC", str(slow))
    monkeypatch.setenv("CHEETAH_OCP_CACHE", str(tmp_path / "cache"))
    source = tmp_path / "any.c"
    source.write_text("int answer(void) { return 42; }\n")

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.5)
        with pytest.raises(KeyboardInterrupt):
            codegen.compiled_libraries([(source, "test_slow")])
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    assert list((tmp_path / "cache").iterdir()) == []


@pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")
def test_compiled_mapaccums_equal_the_virtual_machines(tmp_path, monkeypatch):
    """The Riccati sweep and the linear rollout compiled as C loops give the mapaccums' values
    in the virtual machine (to rounding: the compiler may fuse operations across the inlined
    stages), one library per horizon length."""
    from cheetah_ocp.riccati import model_stage, riccati_stage

    monkeypatch.setenv("CHEETAH_OCP_CACHE", str(tmp_path))
    nx, nu, N = 3, 2, 7
    def stages() -> list[ca.Function]:
        return [riccati_stage(nx, nu, None), model_stage(nx, nu)]

    rng = np.random.default_rng(0)
    for compiled, plain in zip(codegen.compiled_mapaccums(stages, N, "test_sweeps", {"nx": nx, "nu": nu}),
                               codegen.compiled_mapaccums(stages, N, None, {"nx": nx, "nu": nu}), strict=True):
        assert isinstance(plain, ca.Function) and plain.name().startswith("mapaccum")
        inputs = [rng.standard_normal(plain.size_in(i)) for i in range(plain.n_in())]
        if plain.name() == "mapaccum_riccati_stage":
            inputs[4] = inputs[4] + 5.0  # a definite diagonal of the Hessian
        for ours, theirs in zip(compiled(*inputs), plain(*inputs), strict=True):
            np.testing.assert_allclose(np.asarray(ours), np.asarray(theirs), rtol=1e-12, atol=1e-12)
    assert [path.name.split("_n")[1].split("_")[0] for path in tmp_path.glob("test_sweeps*.so")] == [str(N)]


@pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")
def test_recorded_parts_load_without_building(tmp_path, monkeypatch):
    """A part compiled once is recorded under its spec: the next call loads its libraries and
    notes without building it; another spec, a changed package source or a missing library
    builds it again (the library itself then comes from the cache, not compiled twice)."""
    monkeypatch.setenv("CHEETAH_OCP_CACHE", str(tmp_path))
    builds = []

    def build() -> tuple[list, dict]:
        builds.append(1)
        return _groups(), {"pairs": [["a", "b"]]}

    x = np.array([1.0, -2.0, 3.0])
    (first,) = codegen.compiled_parts([({"part": "test", "n": 1}, build)])
    assert len(builds) == 1 and first[1] == {"pairs": [["a", "b"]]}
    records = list(tmp_path.glob("record_*.json"))
    assert len(records) == 1 and not list(tmp_path.glob("*.tmp"))
    stamps = {path: path.stat().st_mtime_ns for path in tmp_path.glob("*.so")}

    def refuse() -> tuple[list, dict]:
        raise AssertionError("a recorded part was built again")

    (again,) = codegen.compiled_parts([({"part": "test", "n": 1}, refuse)])
    assert again[1] == first[1]
    assert [[f.name() for f in group] for group in again[0]] == [["square", "norm"], ["twice"]]
    np.testing.assert_allclose(np.asarray(again[0][1][0](x)).ravel(), 2 * x)
    np.testing.assert_allclose(np.asarray(again[0][0][1](x)), np.linalg.norm(x))

    codegen.compiled_parts([({"part": "test", "n": 2}, build)])  # another spec
    assert len(builds) == 2
    monkeypatch.setattr(codegen, "_PACKAGE_DIGEST", "edited")  # another package source
    codegen.compiled_parts([({"part": "test", "n": 1}, build)])
    assert len(builds) == 3
    monkeypatch.undo()
    monkeypatch.setenv("CHEETAH_OCP_CACHE", str(tmp_path))
    gone = next(tmp_path.glob("test_second_*.so"))
    gone.unlink()  # a library of the record is gone
    codegen.compiled_parts([({"part": "test", "n": 1}, build)])
    assert len(builds) == 4 and gone.is_file()  # built again, and compiled again
    assert all(path.stat().st_mtime_ns == stamp for path, stamp in stamps.items() if path != gone)
    records[0].write_text("{not json")  # an unreadable record is a miss, not an error
    codegen.compiled_parts([({"part": "test", "n": 1}, build)])
    assert len(builds) == 5


@pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")
def test_a_cache_that_cannot_be_written_only_warns(tmp_path, monkeypatch):
    """Records are a shortcut: where one cannot be written the Functions still load (with a
    warning) and no partial file is left; a record that names a Function its library lacks is
    a miss, not an error."""
    monkeypatch.setenv("CHEETAH_OCP_CACHE", str(tmp_path))
    codegen.compile_libraries(_groups())  # the libraries are in the cache
    original = Path.write_text

    def refuse(path, *args, **kwargs):
        if path.name.startswith("record_"):
            raise PermissionError(13, "Permission denied", str(path))
        return original(path, *args, **kwargs)

    with monkeypatch.context() as patched:
        patched.setattr(Path, "write_text", refuse)
        with pytest.warns(UserWarning, match="the record of a part was not written"):
            ((first, _), _), = codegen.compiled_parts([({"part": "test"}, lambda: (_groups(), {}))])
    assert [f.name() for f in first] == ["square", "norm"] and not list(tmp_path.glob("record_*"))
    codegen.compiled_parts([({"part": "test"}, lambda: (_groups(), {}))])
    (record,) = tmp_path.glob("record_*.json")
    text = json.loads(record.read_text())
    text["libraries"][0]["functions"] = ["no_such_function"]
    record.write_text(json.dumps(text))
    builds = []
    codegen.compiled_parts([({"part": "test"}, lambda: builds.append(1) or (_groups(), {}))])
    assert builds == [1]


def test_the_dynamics_key_holds_the_models_numbers():
    """Two models of one URDF and variant that differ in a number of their dynamics (here the
    armature, as another ``SagittalSpec`` would give) have one fingerprint but not one key for
    their compiled dynamics; dt is in the key too."""
    from cheetah_ocp.model import MINI_CHEETAH, load_planar_model
    from cheetah_ocp.problem import Problem

    default, edited = load_planar_model(), load_planar_model()
    edited.model.armature[3] *= 10
    a, b = Problem(model=default), Problem(model=edited)
    assert a.model_fingerprint() == b.model_fingerprint()
    assert a.dynamics_fingerprint() != b.dynamics_fingerprint()
    assert a.structure_fingerprint() != b.structure_fingerprint()
    assert a.dynamics_fingerprint() == Problem(model=load_planar_model()).dynamics_fingerprint()
    assert a.dynamics_fingerprint() != Problem(model=default, dt=5e-4).dynamics_fingerprint()
    # the same joints in another order (the hind pair first): the same numbers joint by joint,
    # but another state layout, so other dynamics
    hind_first = dataclasses.replace(MINI_CHEETAH, pairs=MINI_CHEETAH.pairs[2:] + MINI_CHEETAH.pairs[:2])
    reordered = load_planar_model(spec=hind_first)
    assert reordered.joint_names[0] == "hind_hip"
    assert Problem(model=reordered).dynamics_fingerprint() != a.dynamics_fingerprint()


@pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")
def test_recorded_stage_functions_load_without_building_the_graphs(monkeypatch):
    """Once recorded, the default problem's stage functions load in a new process (here: the
    process's own parts forgotten) without building the dynamics or the self-collision bounds;
    they give the values of the same Functions built and not compiled, and the symbolic graphs
    are built only when asked for."""
    from cheetah_ocp import ocp_functions
    from cheetah_ocp.problem import JOINT_ANGLES, Problem

    problem = Problem()
    ocp_functions.build_ocp_functions(problem)  # records them if not yet
    built = ocp_functions.build_ocp_functions(problem, compiled=False)

    def refuse(*args, **kwargs):
        raise AssertionError("built although recorded")

    monkeypatch.setattr(ocp_functions, "_PARTS", {})
    monkeypatch.setattr(ocp_functions, "falling_cat_dynamics", refuse)
    monkeypatch.setattr(ocp_functions, "CollisionConstraints", refuse)
    loaded = ocp_functions.build_ocp_functions(problem)
    x, u = problem.x0.copy(), np.array([1.0, -2.0, 0.5, 3.0])
    x[JOINT_ANGLES] += [0.3, -0.2, 0.1, 0.4]
    np.testing.assert_allclose(np.asarray(loaded.step(x, u)), np.asarray(built.step(x, u)), rtol=1e-12)
    q = x[JOINT_ANGLES]
    np.testing.assert_allclose(np.asarray(loaded.collision(q)), np.asarray(built.collision(q)), rtol=1e-12)
    for j in range(built.nc):
        np.testing.assert_allclose(float(loaded.pair_margins[j](q)), float(built.pair_margins[j](q)), rtol=1e-12)
    assert loaded.collision_pairs == built.collision_pairs and loaded.nc == built.nc == len(loaded.pair_margins)
    assert (loaded.nx, loaded.nu) == (10, 4)
    with pytest.raises(AssertionError, match="built although recorded"):
        _ = loaded.step_graph
