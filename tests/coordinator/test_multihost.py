"""Multi-host runs: robots on other hosts (network namespaces) join over Zenoh routers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.coordinator import netns
from tlswarm.logs.reader import open_log

DATA = Path(__file__).resolve().parents[1] / "data"
ROOT = Path(__file__).resolve().parents[2]

_WHY = netns.unavailable()
if _WHY is not None:
    if os.environ.get("CI") == "true":
        raise RuntimeError(f"CI must run the multi-host tests, but {_WHY}")
    pytest.skip(f"network namespaces unavailable: {_WHY}", allow_module_level=True)


@pytest.fixture
def hosts(request):
    made = netns.make_hosts(request.param)
    yield made
    netns.remove_hosts(made)


def coordinator(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tlswarm.coordinator", "run", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def host(ns: str, endpoint: str, robots: str) -> subprocess.Popen:
    return subprocess.Popen(
        [
            "ip",
            "netns",
            "exec",
            ns,
            sys.executable,
            "-m",
            "tlswarm.coordinator",
            "host",
            "--connect",
            endpoint,
            "--robots",
            robots,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def finish(procs: list[subprocess.Popen], timeout: float) -> list[tuple[str, str]]:
    outs = []
    try:
        for p in procs:
            outs.append(p.communicate(timeout=timeout))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return outs


@pytest.mark.parametrize("hosts", [1, 2], indirect=True, ids=["2-hosts", "3-hosts"])
def test_run_split_across_hosts_completes_and_replays_identically(hosts, tmp_path: Path):
    # The coordinator listens only on our ends of the veth links; robots 1.. join from hosts.
    first = hosts[0]
    port = netns.free_port(first.here)
    endpoint = f"tcp/{first.here}:{port}"
    remote = list(range(1, 1 + len(hosts)))
    coord = coordinator(
        str(DATA / "three.toml"),
        "--out",
        str(tmp_path),
        "--json",
        "--listen",
        endpoint,
        "--remote",
        ",".join(map(str, remote)),
    )
    # Every host's router connects to the run's router (a star of routers).
    joined = [host(h.name, endpoint, str(remote[k])) for k, h in enumerate(hosts)]
    outs = finish([coord, *joined], timeout=180)
    out, err = outs[0]
    assert coord.returncode == 0, err + "".join(e for _, e in outs[1:])
    assert all(p.returncode == 0 for p in joined), [e for _, e in outs[1:]]
    summary = json.loads(out)
    assert summary["outcome"] == "satisfied"
    log = open_log(summary["log"])
    pids = {t: log.pids[t] for t in log.topics("cmd")}
    assert len({p for v in pids.values() for p in v}) == 3
    replay = subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator", "replay", summary["log"]],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=ROOT,
    )
    assert replay.returncode == 0, replay.stdout + replay.stderr
    assert "identical" in replay.stdout


@pytest.mark.parametrize("hosts", [1], indirect=True)
def test_partition_fails_the_robots_across_the_cut_and_nothing_hangs(hosts, tmp_path: Path):
    h = hosts[0]
    port = netns.free_port(h.here)
    endpoint = f"tcp/{h.here}:{port}"
    scenario = tmp_path / "long.toml"
    # A short answer deadline (4 s, still generous for a loaded 2-core box) so the cut is
    # noticed quickly.
    scenario.write_text(
        (DATA / "long.toml")
        .read_text()
        .replace("control_period = 0.5", "control_period = 0.5\ndeadline = 4.0")
    )
    coord = coordinator(
        str(scenario),
        "--out",
        str(tmp_path),
        "--json",
        "--max-ticks",
        "400",
        "--listen",
        endpoint,
        "--remote",
        "1-2",
    )
    remote = host(h.name, endpoint, "1-2")
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            logs = list(tmp_path.glob("*.mcap"))
            if logs and logs[0].stat().st_size > 30000:
                break
            time.sleep(0.2)
        else:
            raise AssertionError("the run did not get under way")
        netns.link(h, up=False)
        time.sleep(8)  # twice the answer deadline: the robots behind the cut must fail
        netns.link(h, up=True)
    except Exception:
        finish([coord, remote], timeout=1)
        raise
    (out, err), (_, host_err) = finish([coord, remote], timeout=120)
    assert coord.returncode == 1, err  # robots 1 and 2 failed: not every task satisfied
    assert "Traceback" not in err and "Traceback" not in host_err
    summary = json.loads(out)
    outcomes = {r["id"]: r["outcome"] for r in summary["robots"]}
    assert outcomes[1] == outcomes[2] == "failed"
    assert outcomes[0] != "failed"
    log = open_log(summary["log"])
    failed = {
        m.message.robot
        for m in log.messages(log.topics("event"))
        if m.message.kind == "robot_failed"
    }
    assert failed == {1, 2}
