"""Output files written safely: atomic replacement with the usual permissions, and strict JSON."""

from __future__ import annotations

import errno
import json
import math
import os
import secrets
import stat
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np

from cheetah_ocp.exceptions import CheetahOcpError

#: Attempts at an unused temporary name before giving up (each name has 48 random bits).
_NAME_ATTEMPTS = 100


def checked_path(path: object, error: type[CheetahOcpError]) -> Path:
    """``path`` (a str or an os.PathLike) as a Path, or ``error`` naming what it is: another type, or a NUL in it."""
    if not isinstance(path, str | os.PathLike):
        raise error(f"a file path must be a str or a Path, got {type(path).__name__}")
    path = Path(path)
    if "\0" in str(path):
        raise error(f"{path}: a file path cannot hold a NUL character")
    return path


def atomic_write(path: Path, write: Callable[[BinaryIO], None]) -> Path:
    """Write ``path`` through ``write(handle)``, atomically, and return it.

    The bytes go to a temporary file with a short name (``.cheetah_ocp-<random>.tmp``)
    in the same directory, which is synced and then renamed over ``path``: any legal
    file name can be written, and ``path`` is never partial, whatever interrupts the
    write; it is the previous file or the new one, whole (after a power loss possibly
    the previous one: the directory is not synced). The temporary file is removed
    when ``write`` raises or an exception interrupts the write: KeyboardInterrupt
    (SIGINT), or SystemExit, which the CLI (``cheetah_ocp.solve``) raises on SIGTERM
    and SIGHUP while it writes its files. An end that runs no more Python code (SIGKILL,
    a signal left to its default action, a crash, a power loss) may leave the temporary
    file behind. A new file gets the mode any new file gets (``0o666`` less the umask);
    a file replaced keeps its mode.

    Raises:
        OSError: as the file system raises it (missing directory, no permission,
            ``path`` a directory...); callers turn it into their own error.
    """
    path = Path(path)
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
    except FileNotFoundError:
        mode = None
    fd, tmp = _create_temporary(path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _create_temporary(directory: Path) -> tuple[int, Path]:
    """Create an unused temporary file in ``directory``, opened for writing, mode ``0o666`` less the umask."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    for _ in range(_NAME_ATTEMPTS):
        tmp = directory / f".cheetah_ocp-{secrets.token_hex(6)}.tmp"
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no unused temporary file name", str(directory))


def to_json(obj: object) -> str:
    """Strict JSON of ``obj``: every non-finite float (NaN, ±inf, numpy floats too) written as null.

    Python's ``json.dumps`` writes ``NaN`` and ``Infinity``, which JSON does not
    have; here they become ``null`` wherever they are nested in dicts, lists and
    tuples, and numpy scalars and arrays become JSON numbers, booleans and lists.

    Raises:
        TypeError: ``obj`` holds a value JSON cannot represent.
    """
    return json.dumps(_finite_or_null(obj), allow_nan=False)


def _finite_or_null(obj: object) -> object:
    """``obj`` with numpy scalars and arrays made Python ones, floats None where they are not finite."""
    if isinstance(obj, dict):
        return {key: _finite_or_null(value) for key, value in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite_or_null(value) for value in obj]
    if isinstance(obj, np.ndarray):
        return _finite_or_null(obj.tolist())
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer | np.bool_):
        return obj.item()
    return obj
