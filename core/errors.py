"""The one exception base of tlswarm: every user-facing error is a TlswarmError subclass."""

from __future__ import annotations


class TlswarmError(Exception):
    """A problem with the user's input or environment, reported as one clear line.

    The error carries its data: ``what`` is wrong, ``where`` (a file and line, a key, a robot)
    and what was ``expected``; ``str(error)`` is ``"<where>: <what>; expected <expected>"``.
    A message already composed goes in ``what`` alone. Exit codes are the command lines'
    business (``tlswarm.core.exits``), not the error's.
    """

    def __init__(self, what: str, *, where: str | None = None, expected: str | None = None):
        self.what = what
        self.where = where
        self.expected = expected
        super().__init__(self._compose())

    def _compose(self) -> str:
        text = self.what if self.where is None else f"{self.where}: {self.what}"
        return text if self.expected is None else f"{text}; expected {self.expected}"


class RuntimeFailure(TlswarmError):
    """A run could not go on: a process died, a port was taken, a deadline passed."""


class Declined(TlswarmError):
    """The input is well formed but the answer is no (a run that cannot be replayed identically)."""
