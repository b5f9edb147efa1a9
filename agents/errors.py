"""The one exception base of tlswarm: every user-facing error is a TlswarmError subclass."""

from __future__ import annotations


class TlswarmError(Exception):
    """A problem with the user's input or environment, reported as one clear message.

    Subclasses name the bad item (a formula, a scenario key, a log file). The CLI prints
    ``str(error)`` to stderr and exits with ``exit_code``; no traceback is shown.
    """

    exit_code: int = 2


class RuntimeFailure(TlswarmError):
    """A run could not go on: a process died, a port was taken, a deadline passed (exit 3)."""

    exit_code = 3
