"""Compile CasADi Functions to C once and reuse them: a content-addressed cache.

CasADi's virtual machine evaluates an SX Function several times slower than the
same Function generated as C. The stage functions of the optimisers (an RK4 step,
its Jacobian, the Hessian of the Lagrangian) are compiled with the system's C
compiler into ``$CHEETAH_OCP_CACHE`` (default ``~/.cache/cheetah_ocp``), named by
the hash of their C source, so a model is compiled once per machine. Nothing is
downloaded. Without a C compiler the Functions are used as they are.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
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


def compiled_library(source: Path, name: str, flags: tuple[str, ...] = DEFAULT_FLAGS) -> Path:
    """Compile a generated C file to a shared library in the cache; return its path.

    The library is named by the hash of the source, flags and compiler, and is
    written atomically, so concurrent or interrupted builds never leave a broken file.

    Raises:
        FileNotFoundError: no C compiler is on the PATH.
    """
    cc = compiler()
    if cc is None:
        raise FileNotFoundError("no C compiler (gcc or cc) on the PATH")
    key = "\n".join([source.read_text(), " ".join(flags), cc, _machine_id()])
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    library = cache_dir() / f"{name}_{digest}.so"
    if not library.is_file():
        library.parent.mkdir(parents=True, exist_ok=True)
        partial = library.with_suffix(f".{os.getpid()}.tmp")
        subprocess.run([cc, *flags, "-fPIC", "-shared", str(source), "-o", str(partial)],
                       check=True, capture_output=True)
        partial.replace(library)
    return library


def compile_functions(functions: list[ca.Function], name: str,
                      flags: tuple[str, ...] = DEFAULT_FLAGS) -> list[ca.Function]:
    """Return the Functions compiled to C (loaded from the cache when already built).

    Args:
        functions: CasADi Functions with distinct names.
        name: library name prefix.
        flags: C compiler flags.

    Returns:
        External Functions in the same order, or the inputs when no compiler exists.
    """
    if compiler() is None:
        warnings.warn("no C compiler found: CasADi Functions run in the virtual machine (slower)", stacklevel=2)
        return functions
    generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for function in functions:
        generator.add(function)
    with tempfile.TemporaryDirectory() as tmp:
        library = compiled_library(Path(generator.generate(tmp + os.sep)), name, flags)
    return [ca.external(function.name(), str(library)) for function in functions]
