"""Every error amorsyn raises on purpose, under one root: ``except AmorsynError`` catches them all.

Each also derives from the built-in exception it always was (``ValueError`` for bad input,
``AssertionError`` for a broken contract), so code that caught those keeps working. This module
imports nothing of amorsyn: every layer may raise these.
"""

from __future__ import annotations


class AmorsynError(Exception):
    """The root of amorsyn's own errors."""


class ProblemError(AmorsynError, ValueError):
    """Bad input for a problem (wrong shape, non-finite values, outside the design space)."""


class DataError(AmorsynError, ValueError):
    """A dataset directory that is missing, foreign, inconsistent or corrupt."""


class ShardError(DataError):
    """A shard that is missing, unreadable, damaged, foreign or not what its dataset says."""


class SplitError(AmorsynError, ValueError):
    """A split that is malformed or does not fit the dataset."""


class CheckpointError(AmorsynError, ValueError):
    """A checkpoint that is missing, tampered with, foreign or for another problem."""


class UsageError(AmorsynError, ValueError):
    """Bad command-line input."""


class CommandError(AmorsynError, ValueError):
    """A contributed command or calibration that cannot be loaded."""


class ContractError(AmorsynError, AssertionError):
    """A problem breaks the amorsyn problem contract."""
