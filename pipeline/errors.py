"""Exceptions of the ``pipeline`` package, each mapped to an exit code by the command line."""

from __future__ import annotations


class PipelineError(Exception):
    """Base class of the pipeline's errors."""

    exit_code = 1


class UsageError(PipelineError):
    """Bad command-line usage or bad configuration (exit code 2)."""

    exit_code = 2


class OutFolderError(UsageError):
    """The OUT folder cannot be used: it is a file, read-only or not accessible (exit code 2)."""
