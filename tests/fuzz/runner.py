"""Run one fuzz case as a real `tlswarm` subprocess, bounded in time and memory, and judge it."""

from __future__ import annotations

import base64
import json
import os
import resource
import subprocess
import sys
import tempfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

TIMEOUT_S = 10.0  # nothing a user types may run longer than this on bad input
MEMORY_BYTES = 1 << 30  # nor take more than 1 GB of address space
REPO = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Case:
    """One input: the command line, the files it names (relative to its folder) and stdin."""

    command: str
    args: tuple[str, ...]
    files: dict[str, bytes] = field(default_factory=dict)
    stdin: bytes = b""
    label: str = ""

    def to_json(self) -> dict[str, object]:
        return {
            "command": self.command,
            "args": list(self.args),
            "files": {name: _pack(data) for name, data in self.files.items()},
            "stdin": _pack(self.stdin),
            "label": self.label,
        }

    @classmethod
    def from_json(cls, data: dict[str, object]) -> Case:
        files = data.get("files") or {}
        assert isinstance(files, dict)
        return cls(
            command=str(data["command"]),
            args=tuple(str(a) for a in data["args"]),  # type: ignore[attr-defined]
            files={str(k): _unpack(v) for k, v in files.items()},
            stdin=_unpack(data.get("stdin") or ""),
            label=str(data.get("label", "")),
        )


def _pack(data: bytes) -> str:
    # zlib then base64: the 50 MB strings of the corpus are a few tens of KB this way.
    return base64.b64encode(zlib.compress(data, 9)).decode("ascii")


def _unpack(text: object) -> bytes:
    return zlib.decompress(base64.b64decode(str(text))) if text else b""


@dataclass(frozen=True)
class Outcome:
    code: int | None  # None: killed by the timeout
    stdout: bytes
    stderr: bytes
    seconds: float

    def problem(self) -> str | None:
        """Why this outcome breaks the contract, or None when it is one of the allowed three.

        Allowed: exit 0; exit 1 (a verdict) without a traceback; exit 2 with exactly one line
        on stderr (warnings about a cut log, "... warning: ...", may precede it) and no
        traceback. Everything else (exit 3 internal error, a signal, MemoryError, a hang) is a
        failure of ours.
        """
        err = self.stderr.decode("utf-8", "replace")
        if self.code is None:
            return f"timeout after {TIMEOUT_S:g} s"
        if "Traceback" in err or "MemoryError" in err:
            return f"traceback (exit {self.code}): {_tail(err)}"
        if self.code in (0, 1):
            return None
        if self.code == 2:
            lines = [line for line in err.splitlines() if line]
            errors = [line for line in lines if ": warning: " not in line]
            if len(errors) == 3 and _caret_block(errors[1], errors[2]):
                errors = errors[:1]  # a formula error: its line, the window quoted, the caret
            if len(errors) != 1:
                return f"exit 2 with {len(errors)} error lines on stderr: {_tail(err)}"
            return None
        if self.code < 0:
            return f"killed by signal {-self.code} (memory?): {_tail(err)}"
        return f"exit {self.code}: {_tail(err)}"


def _caret_block(shown: str, caret: str) -> bool:
    """The formula errors' quote: "  <window of at most ~100 characters>" and "  ...^"."""
    return (
        shown.startswith("  ")
        and len(shown) <= 120
        and caret.strip() == "^"
        and caret.startswith("  ")
    )


def _tail(text: str, n: int = 400) -> str:
    text = text.strip()
    return text if len(text) <= n else "..." + text[-n:]


def _limit() -> None:  # runs in the child between fork and exec
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_BYTES, MEMORY_BYTES))


def run_case(case: Case, timeout: float = TIMEOUT_S) -> Outcome:
    """Run ``case`` in a fresh temporary folder (its files written there) and return the result."""
    import time

    with tempfile.TemporaryDirectory(prefix="tlswarm-fuzz-") as folder:
        for name, data in case.files.items():
            path = Path(folder, name)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        env = dict(os.environ, TMPDIR=folder, PYTHONDONTWRITEBYTECODE="1")
        env.pop("TLSWARM_FUZZ_EXAMPLES", None)
        started = time.monotonic()
        proc = subprocess.Popen(
            [sys.executable, "-m", "tlswarm", case.command, *case.args],
            cwd=folder,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            preexec_fn=_limit,
            env=env,
            start_new_session=True,  # its own group: a timeout ends the child and its children
        )
        try:
            out, err = proc.communicate(case.stdin, timeout=timeout)
            code: int | None = proc.returncode
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)  # the group this case started, by its id
            out, err = proc.communicate()
            code = None
        return Outcome(code, out, err, time.monotonic() - started)


CORPUS = Path(__file__).with_name("corpus")


def save_to_corpus(case: Case, problem: str, folder: Path = CORPUS) -> Path:
    """Keep a breaking input as a regression case (named by a hash of its content)."""
    import hashlib

    data = case.to_json()
    digest = hashlib.sha1(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]
    path = folder / f"{case.command}-{digest}.json"
    data["found"] = problem[:500]
    data["xfail"] = None
    folder.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return path
