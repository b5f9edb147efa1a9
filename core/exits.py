"""Every command line's exit status, by the kind of error that ended it (DESIGN.md §7)."""

from __future__ import annotations

from tlswarm.core.errors import Declined, RuntimeFailure, TlswarmError

OK = 0
DECLINED = 1  # a well-formed question answered "no" (not replayable, not identical, jammed)
BAD_INPUT = 2  # a malformed formula, a wrong key, a corrupt log, a value out of range
RUNTIME_FAILURE = 3  # a robot that dies, a port in use, a deadline passed
INTERRUPTED = 130
INTERNAL_ERROR = RUNTIME_FAILURE  # an unexpected exception: a bug, reported as one line (exit 3)


def exit_code(error: TlswarmError) -> int:
    """The status a command exits with after reporting ``error`` (the most specific kind wins)."""
    if isinstance(error, RuntimeFailure):
        return RUNTIME_FAILURE
    if isinstance(error, Declined):
        return DECLINED
    return BAD_INPUT


def report_internal(
    error: BaseException, *, command: str = "tlswarm", folder: str | None = None
) -> tuple[str, int]:
    """The one line and the exit status for an unexpected exception (a bug of ours).

    The traceback goes to a file under ``folder`` (default: the user's temporary directory),
    which the line names: "internal error: <type>: <message>, please report; details in
    <path>". Exit 3, never 1, which is a verdict ("not satisfied").
    """
    import os
    import sys
    import tempfile
    import time
    import traceback

    text = str(error).strip().splitlines()
    message = text[0] if text else ""
    if len(message) > 200:  # a message quoting a huge input stays one readable line
        message = message[:200] + "..."
    kind = type(error).__name__
    summary = f"{kind}: {message}" if message else kind
    details = "".join(traceback.format_exception(error))
    where = folder or tempfile.gettempdir()
    stamp = time.strftime("%Y%m%dT%H%M%S")
    path = os.path.join(where, f"tlswarm-internal-{stamp}-{os.getpid()}.txt")
    try:
        with open(path, "w", encoding="utf-8") as handle:
            handle.write(f"{command} (argv: {' '.join(map(repr, sys.argv))})\n")
            handle.write(details)
        place = f"details in {path}"
    except OSError as why:
        place = f"details not saved ({why.strerror or why})"
    return f"internal error: {summary}, please report; {place}", INTERNAL_ERROR
