"""`tlswarm csl` start-up: a time-bounded query imports no scipy solver nor LTL parser."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]

CHILD = """
import io, json, sys
from contextlib import redirect_stdout
from tlswarm.coordinator.cli import main
buf = io.StringIO()
with redirect_stdout(buf):
    code = main(["csl", sys.argv[1], sys.argv[2], "--json"])
heavy = ["scipy.stats", "scipy.special", "scipy.optimize", "scipy.sparse", "scipy.integrate",
         "tlswarm.agents.logic.parser"]
print(json.dumps({"code": code, "out": json.loads(buf.getvalue()),
                  "loaded": [m for m in heavy if m in sys.modules]}))
"""


def test_time_bounded_queries_stay_light(tmp_path):
    # q t = 5000 uses the large-lambda Poisson weights, once on a CTMC (the no-choice path)
    # and once with a choice (the interval sweep).
    ctmc = tmp_path / "c.tra"
    ctmc.write_text("2 2\n0 1 1\n1 1 1\n")
    (tmp_path / "c.lab").write_text('0="init" 1="goal"\n0: 0\n1: 1\n')
    for model, formula in [
        (ctmc, "Pmax=? [F<=5000 goal]"),
        (ROOT / "examples" / "ctmdp" / "race.json", "Pmax=? [!fail U<=2000 goal]"),
    ]:
        done = subprocess.run(
            [sys.executable, "-c", CHILD, str(model), formula],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=120,
            check=True,
        )
        res = json.loads(done.stdout.strip().splitlines()[-1])
        assert res["code"] == 0 and res["loaded"] == []
        assert abs(res["out"]["value"] - 1.0) < 1e-6
