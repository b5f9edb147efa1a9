"""The planner's breadth-first search is scipy's, loaded without scipy.sparse.linalg (issue 15)."""

from __future__ import annotations

import json
import subprocess
import sys

_PROBE = """
import json, sys
from tlswarm.agents.planning.product import ProductPlanner, _breadth_first_order
from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.core.grid import Grid
grid = Grid.parse("#####\\n#a.b#\\n#####")
planner = ProductPlanner(TransitionSystem.from_grid(grid), to_dfa("F (a & F b)"))
plan = planner.plan((1, 2))
light = "scipy.sparse.linalg" not in sys.modules and "scipy.sparse.csgraph" not in sys.modules
import scipy.sparse.csgraph as real  # the real package still imports, whole
same = real.breadth_first_order is _breadth_first_order()
print(json.dumps({"cost": plan.cost, "light": light, "same": same,
                  "real": hasattr(real, "shortest_path") and hasattr(real, "laplacian")}))
"""


def test_plans_load_only_the_traversal_and_the_real_package_still_imports() -> None:
    done = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report == {"cost": 3, "light": True, "same": True, "real": True}
