"""Exceptions of cheetah_ocp: one tree, with messages a user can act on."""

from __future__ import annotations


class CheetahOcpError(Exception):
    """Base class of every error cheetah_ocp raises on purpose."""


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
