"""Every command line's exit status, by the kind of error that ended it (DESIGN.md §7)."""

from __future__ import annotations

from tlswarm.core.errors import Declined, RuntimeFailure, TlswarmError

OK = 0
DECLINED = 1  # a well-formed question answered "no" (not replayable, not identical, jammed)
BAD_INPUT = 2  # a malformed formula, a wrong key, a corrupt log, a value out of range
RUNTIME_FAILURE = 3  # a robot that dies, a port in use, a deadline passed
INTERRUPTED = 130


def exit_code(error: TlswarmError) -> int:
    """The status a command exits with after reporting ``error`` (the most specific kind wins)."""
    if isinstance(error, RuntimeFailure):
        return RUNTIME_FAILURE
    if isinstance(error, Declined):
        return DECLINED
    return BAD_INPUT
