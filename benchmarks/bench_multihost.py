"""Multi-host benchmark: the same run split over 1, 2 and 3 hosts (network namespaces).

Run (as root, iproute2): .venv/bin/python -m benchmarks.bench_multihost [--scenario S]
Writes benchmarks/out/bench_multihost.json and benchmarks/results/bench_multihost.md. Host 1 is
this namespace (coordinator, router, sim, recorder, the first robots); every further host is a
namespace on a veth link whose `tlswarm host` router joins the run's router, running its share
of the robots. Ratios are against the one-host run measured in the same process.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tests.coordinator import netns
from tlswarm.logs.reader import open_log

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out"
RESULTS = ROOT / "benchmarks" / "results"


def split(robots: int, hosts: int) -> list[list[int]]:
    """Robot ids per host, host 0 first, as even as possible."""
    return [list(part) for part in np.array_split(np.arange(robots), hosts)]


def measure(scenario: Path, robots: int, hosts: list[netns.Host], workdir: Path) -> dict:
    parts = split(robots, len(hosts) + 1)
    log = workdir / f"split{len(hosts) + 1}.mcap"
    args = [sys.executable, "-m", "tlswarm.coordinator", "run", str(scenario), "--log", str(log)]
    args += ["--json", "--quiet"]
    procs = []
    if hosts:
        port = netns.free_port(hosts[0].here)
        endpoint = f"tcp/{hosts[0].here}:{port}"
        remote = [i for part in parts[1:] for i in part]
        args += ["--listen", endpoint, "--remote", ",".join(map(str, remote))]
    t0 = time.monotonic()
    coord = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for h, part in zip(hosts, parts[1:], strict=True):
        procs.append(
            subprocess.Popen(
                [
                    "ip",
                    "netns",
                    "exec",
                    h.name,
                    sys.executable,
                    "-m",
                    "tlswarm.coordinator",
                    "host",
                    "--connect",
                    endpoint,
                    "--robots",
                    ",".join(map(str, part)),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
            )
        )
    out, err = coord.communicate(timeout=1800)
    wall = time.monotonic() - t0
    for p in procs:
        p.communicate(timeout=60)
    if coord.returncode not in (0, 1):
        raise RuntimeError(f"run on {len(hosts) + 1} hosts failed: {err.strip()}")
    summary = json.loads(out)
    run = open_log(log, warn=False)
    clocks = [m.publish_time for m in run.messages(run.topics("clock"), decode="dict")]
    span = (clocks[-1] - clocks[0]) / 1e9
    return {
        "hosts": len(hosts) + 1,
        "robots_per_host": [len(p) for p in parts],
        "outcome": summary["outcome"],
        "ticks": summary["ticks"],
        "ticks_per_s": (len(clocks) - 1) / span if span > 0 else None,
        "wall_s": round(wall, 2),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "examples" / "swarm.toml"))
    parser.add_argument("--robots", type=int, default=8)
    args = parser.parse_args()
    why = netns.unavailable()
    if why:
        print(f"bench_multihost: cannot make test hosts: {why}", file=sys.stderr)
        return 2
    rows = []
    made = netns.make_hosts(2)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for k in (0, 1, 2):
                rows.append(measure(Path(args.scenario), args.robots, made[:k], Path(tmp)))
                print(json.dumps(rows[-1]), file=sys.stderr)
    finally:
        netns.remove_hosts(made)
    base = rows[0]["ticks_per_s"]
    for r in rows:
        r["ticks_per_s_ratio"] = round(r["ticks_per_s"] / base, 3)
    OUT.mkdir(exist_ok=True)
    (OUT / "bench_multihost.json").write_text(json.dumps(rows, indent=2))
    lines = [
        f"`python -m benchmarks.bench_multihost` — `{Path(args.scenario).name}` "
        f"({args.robots} robots) split over 1, 2 and 3 hosts (network namespaces on veth "
        "links, one machine: the hosts share its 2 cores, so this measures the routers' and "
        "links' overhead, not added compute).",
        "",
        "| hosts | robots per host | outcome | ticks | ticks/s | ratio to 1 host | wall s |",
        "|---:|---|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['hosts']} | {r['robots_per_host']} | {r['outcome']} | {r['ticks']} | "
            f"{r['ticks_per_s']:.1f} | {r['ticks_per_s_ratio']} | {r['wall_s']} |"
        )
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "bench_multihost.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
