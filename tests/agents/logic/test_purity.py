"""The pure robot core (tlswarm.agents but its bus loop and fork server) imports no I/O libs."""

from __future__ import annotations

import json
import subprocess
import sys

FORBIDDEN = ("zenoh", "mcap", "pymunk", "rerun")

_SCRIPT = """
import importlib, json, pkgutil, sys
import tlswarm.agents as package
names = []
for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
    # The processes around the minds (the bus loop and the fork server that starts it) have
    # the bus; everything else is the pure core.
    if info.name not in ("tlswarm.agents.robot", "tlswarm.agents.forkserver"):
        names.append(info.name)
for name in names:
    importlib.import_module(name)
loaded = sorted({m.split(".")[0] for m in sys.modules})
print(json.dumps({"modules": names, "loaded": loaded}))
"""


def test_pure_core_imports_no_io_libraries() -> None:
    done = subprocess.run(
        [sys.executable, "-c", _SCRIPT], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert "tlswarm.agents.logic.translate" in report["modules"]
    assert "tlswarm.agents.logic.monitor" in report["modules"]
    assert "tlswarm.agents.minds.team" in report["modules"]
    bad = [m for m in report["loaded"] if m in FORBIDDEN]
    assert not bad, f"the pure core pulled in {bad}"


def test_the_check_can_fail() -> None:
    # The same probe sees a forbidden module when one is imported (so the test above has teeth).
    script = "import sys, pymunk; print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))"
    done = subprocess.run(
        [sys.executable, "-c", "import json\n" + script],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "pymunk" in json.loads(done.stdout)
