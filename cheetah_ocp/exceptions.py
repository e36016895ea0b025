"""Exceptions of cheetah_ocp: one tree, with one-line messages a user can act on."""

from __future__ import annotations

import unicodedata


def one_line(text: object) -> str:
    r"""Text for a one-line message: line breaks and other control characters escaped (``\n``, ``\x00``).

    A file name, a key read from a file or a URDF path in a file's meta may hold them; on a
    terminal they would split the message or act as escape sequences.
    """
    return "".join(repr(c)[1:-1] if unicodedata.category(c)[0] == "C" or unicodedata.category(c) in ("Zl", "Zp")
                   else c for c in str(text))


class CheetahOcpError(Exception):
    """Base class of every error cheetah_ocp raises on purpose; its message is one line (``one_line``)."""

    def __init__(self, message: object = "") -> None:
        super().__init__(one_line(message))


class ModelError(CheetahOcpError):
    """A URDF is missing or malformed, a variant is unknown, or a reduction is impossible."""


class ProblemError(CheetahOcpError):
    """A problem definition is invalid (shapes, non-finite values, limits, horizon)."""


class TrajectoryFileError(CheetahOcpError):
    """A trajectory file is missing, malformed or cannot be written."""


class OutputFileError(CheetahOcpError):
    """An output file cannot be written where asked."""


class SolverError(CheetahOcpError):
    """A solver was asked for something it cannot do (unknown backend, bad warm start)."""


class GuessError(SolverError):
    """A warm start's guess or multipliers cannot start a solve (shapes, types, values)."""


class SolverFailedError(CheetahOcpError):
    """A solver ran on a valid problem but ended without a solution (its backend raised an error)."""
