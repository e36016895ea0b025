"""Compile CasADi Functions to C once and reuse them: a content-addressed cache.

CasADi's virtual machine evaluates an SX Function several times slower than the
same Function generated as C. The stage functions of the optimisers (an RK4 step,
its Jacobian, the Hessian of the Lagrangian) are compiled with the system's C
compiler into ``$CHEETAH_OCP_CACHE`` (default ``~/.cache/cheetah_ocp``), named by
the hash of their C source, so a model is compiled once per machine. Nothing is
downloaded. Without a C compiler the Functions are used as they are.

Generating the C source to hash it means building the SX Functions first, which takes
seconds for the default problem. ``compiled_parts`` skips that too: a part of the stage
functions (the dynamics', the self-collision margins', ...) is recorded under the key of
what it is built from (its spec, the package's source, the versions of CasADi, Pinocchio
and coal, the compiler and its flags), and a later process loads the recorded libraries
without building the part.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import json
import os
import platform
import shutil
import subprocess
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import casadi as ca


def cache_dir() -> Path:
    """The directory of compiled Functions (``$CHEETAH_OCP_CACHE`` or ``~/.cache/cheetah_ocp``)."""
    return Path(os.environ.get("CHEETAH_OCP_CACHE", Path.home() / ".cache" / "cheetah_ocp"))


def compiler() -> str | None:
    """The C compiler used (``$CC``, else gcc or cc on the PATH), or None."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return name
    return None


#: Measured on the stage Hessian (500 stages): -O1 117 ms, -O2 -march=native 53 ms,
#: -O3 -march=native 27 ms per evaluation; compile 25-50 s.
DEFAULT_FLAGS = ("-O3", "-march=native")


def _machine_id() -> str:
    """The processor model and flags: libraries built with -march=native run only there."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.machine() + platform.processor()
    lines = [line for line in text.splitlines() if line.startswith(("model name", "flags"))]
    return platform.machine() + "".join(sorted(set(lines)))


def compiled_libraries(sources: list[tuple[Path, str]]) -> list[Path]:
    """Compile generated C files (path, library name prefix) to shared libraries in the cache; their paths.

    Each library is named by the hash of its source, the flags (``DEFAULT_FLAGS``) and the compiler, and is written
    atomically, so concurrent or interrupted builds never leave a broken file. Those not
    yet built are compiled concurrently, one compiler process each: the default problem's
    four libraries (``ocp_functions``) took 155 s from an empty cache on two cores, against
    260 s one after the other (2026-12-18).

    Raises:
        FileNotFoundError: no C compiler is on the PATH.
        subprocess.CalledProcessError: the compiler failed.
    """
    cc = compiler()
    if cc is None:
        raise FileNotFoundError("no C compiler (gcc or cc) on the PATH")
    libraries = []
    for source, name in sources:
        key = "\n".join([source.read_text(), " ".join(DEFAULT_FLAGS), cc, _machine_id()])
        libraries.append(cache_dir() / f"{name}_{hashlib.sha256(key.encode()).hexdigest()[:16]}.so")
    failures = []
    with contextlib.ExitStack() as stack:
        running: list = []
        stack.callback(_stop, running)  # an interrupted build stops its compilers and leaves no partial file
        for (source, _), library in zip(sources, libraries, strict=True):
            if library.is_file() or any(library == other for *_, other in running):
                continue
            library.parent.mkdir(parents=True, exist_ok=True)
            partial = library.with_suffix(f".{os.getpid()}.tmp")
            command = [cc, *DEFAULT_FLAGS, "-fPIC", "-shared", str(source), "-o", str(partial)]
            log = stack.enter_context(tempfile.TemporaryFile())  # not a pipe, which long output would fill
            running.append((subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT), log, partial, library))
        while running:  # each library moved into place once built; the first failure raised at the end
            done = [entry for entry in running if entry[0].poll() is not None]
            for entry in done:
                process, log, partial, library = entry
                if process.returncode:
                    log.seek(0)
                    failures.append(subprocess.CalledProcessError(process.returncode, process.args, log.read()))
                    partial.unlink(missing_ok=True)
                else:
                    partial.replace(library)
                running.remove(entry)
            if not done:
                time.sleep(0.05)
    if failures:
        raise failures[0]
    return libraries


def _stop(running: list) -> None:
    """Kill the compilers still running (process, log, partial file, library) and remove their partial files."""
    for process, _, partial, _ in running:
        process.kill()
        process.wait()
        partial.unlink(missing_ok=True)


def compiled_library(source: Path, name: str) -> Path:
    """``compiled_libraries`` of one generated C file."""
    return compiled_libraries([(source, name)])[0]


Groups = list[tuple[list[ca.Function], str]]


def _generated_libraries(groups: Groups) -> list[Path]:
    """The C of each group generated and compiled (``compiled_libraries``): the libraries' paths."""
    with tempfile.TemporaryDirectory() as tmp:
        sources = []
        for functions, name in groups:
            generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
            for function in functions:
                generator.add(function)
            sources.append((Path(generator.generate(tmp + os.sep)), name))
        return compiled_libraries(sources)


def _loaded(names: list[str], library: Path) -> list[ca.Function]:
    return [ca.external(name, str(library)) for name in names]


def _no_compiler_warning() -> None:
    warnings.warn("no C compiler found: CasADi Functions run in the virtual machine (slower)", stacklevel=3)


def compile_libraries(groups: Groups) -> list[list[ca.Function]]:
    """Compile groups of CasADi Functions to C, a library per group (concurrently), or load them from the cache.

    Args:
        groups: (Functions with distinct names, library name prefix) per library.

    Returns:
        Per group, external Functions in the same order, or the inputs when no compiler exists.
    """
    if compiler() is None:
        _no_compiler_warning()
        return [functions for functions, _ in groups]
    libraries = _generated_libraries(groups)
    return [_loaded([f.name() for f in functions], library)
            for (functions, _), library in zip(groups, libraries, strict=True)]


def _package_digest() -> str:
    """Hash of the package's Python source and of the versions of the libraries the parts are built with."""
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    for distribution in ("casadi", "pin", "coal"):
        try:
            digest.update(f"{distribution} {importlib.metadata.version(distribution)}".encode())
        except importlib.metadata.PackageNotFoundError:
            digest.update(f"{distribution} none".encode())
    return digest.hexdigest()


#: Read when the package is imported, not when a part is first compiled: a source edited
#: while a process runs does not key what that process's (older) code builds.
_PACKAGE_DIGEST = _package_digest()


def _record_path(spec: dict, cc: str) -> Path:
    key = json.dumps({"spec": spec, "package": _PACKAGE_DIGEST, "flags": DEFAULT_FLAGS, "cc": cc,
                      "machine": _machine_id()}, sort_keys=True)
    return cache_dir() / f"record_{hashlib.sha256(key.encode()).hexdigest()[:16]}.json"


def _recorded(path: Path) -> tuple[list[list[ca.Function]], dict] | None:
    """The libraries and notes of a record, or None when it or one of its libraries is missing or unreadable."""
    try:
        record = json.loads(path.read_text())
        libraries = [(list(entry["functions"]), cache_dir() / entry["library"]) for entry in record["libraries"]]
        notes = dict(record["notes"])
        if not all(library.is_file() and all(isinstance(name, str) for name in names)
                   for names, library in libraries):
            return None
        return [_loaded(names, library) for names, library in libraries], notes
    except (OSError, ValueError, KeyError, TypeError, RuntimeError):  # RuntimeError: CasADi's, loading
        return None


def _write_record(path: Path, record: dict) -> None:
    """Write a record atomically; a cache that cannot be written only warns (the Functions are loaded already)."""
    partial = path.with_suffix(f".{os.getpid()}.tmp")
    try:
        partial.write_text(json.dumps(record))
        partial.replace(path)
    except OSError as error:
        warnings.warn(f"compile cache {path.parent}: the record of a part was not written ({error})", stacklevel=3)
    finally:
        partial.unlink(missing_ok=True)


Part = tuple[dict, Callable[[], tuple[Groups, dict]]]


def compiled_parts(parts: list[Part]) -> list[tuple[list[list[ca.Function]], dict]]:
    """Each part's Functions compiled (``compile_libraries``), loaded from its record when there is one.

    A part is ``(spec, build)``: ``spec`` (JSON) names what it is built from; ``build()``
    returns its groups of Functions (as ``compile_libraries`` takes them) and notes (JSON)
    to keep with them. A part recorded under the same spec, package source, library
    versions, compiler, flags and machine (``_record_path``) is loaded without calling
    ``build``. The others are built, compiled together (concurrently) and recorded
    (written atomically). Without a C compiler every part is built and used as it is.

    Returns:
        Per part, its groups' Functions (external, or the built ones without a compiler) and its notes.
    """
    cc = compiler()
    if cc is None:
        _no_compiler_warning()
        return made_parts(parts, compiled=False)
    paths = [_record_path(spec, cc) for spec, _ in parts]
    found = [_recorded(path) for path in paths]
    missing = [k for k, done in enumerate(found) if done is None]
    built = {k: parts[k][1]() for k in missing}
    groups = [group for k in missing for group in built[k][0]]
    libraries = iter(_generated_libraries(groups) if groups else [])
    for k in missing:
        part_groups, notes = built[k]
        made = [(functions, next(libraries)) for functions, _ in part_groups]
        _write_record(paths[k], {"libraries": [{"library": library.name, "functions": [f.name() for f in functions]}
                                               for functions, library in made], "notes": notes})
        found[k] = ([_loaded([f.name() for f in functions], library) for functions, library in made], notes)
    return found


def compile_functions(functions: list[ca.Function], name: str) -> list[ca.Function]:
    """``compile_libraries`` of one group: the Functions compiled to C (loaded from the cache when already built).

    Args:
        functions: CasADi Functions with distinct names.
        name: library name prefix.

    Returns:
        External Functions in the same order, or the inputs when no compiler exists.
    """
    return compile_libraries([(functions, name)])[0]


def made_parts(parts: list[Part], compiled: bool) -> list[tuple[list[list[ca.Function]], dict]]:
    """``compiled_parts``, or with ``compiled=False`` each part built and its Functions used as they are."""
    if compiled:
        return compiled_parts(parts)
    return [([functions for functions, _ in groups], notes) for groups, notes in (build() for _, build in parts)]


def compiled_mapaccums(stages: Callable[[], list[ca.Function]], N: int, name: str | None,
                       spec: dict) -> list[ca.Function]:
    """Each stage Function's ``mapaccum`` over N stages, compiled to C as one loop (cached), or as it is.

    A mapaccum of a compiled stage runs its loop in CasADi's virtual machine, one call of
    the stage per step; generated whole, the loop is C. Measured (N = 500, 2026-12-18):
    the Riccati sweep of ``riccati.riccati_stage(10, 4, None)`` 0.82 against 1.22 ms, the
    linear rollout of ``model_stage`` 0.10 against 0.34 ms, the same values to rounding (the
    IP's iterates at +-90 deg were unchanged to the last digit of the cost); compiling
    both takes about 2 s, once per N.

    Args:
        stages: builds the SX (or MX) stage Functions, with distinct names (not called
            when the compiled loops are recorded, ``compiled_parts``).
        N: number of stages.
        name: library name prefix; None keeps the mapaccums in the virtual machine.
        spec: everything the stages are built from (JSON): with the name and N, the key of
            their record, so two builders of one name must differ in it.
    """
    if name is None:
        return [stage.mapaccum(N) for stage in stages()]

    def build() -> tuple[Groups, dict]:
        return [([stage.mapaccum(N) for stage in stages()], f"{name}_n{N}")], {}

    (functions,), _ = compiled_parts([({**spec, "part": name, "N": N}, build)])[0]
    return functions
