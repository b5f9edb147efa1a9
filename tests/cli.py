"""The real command line as a user runs it: `python -m tlswarm.coordinator ...` from the root."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def tlswarm(*args: str, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )
