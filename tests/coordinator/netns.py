"""Test hosts in network namespaces: one veth pair from this namespace into each host."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
from dataclasses import dataclass


@dataclass(frozen=True)
class Host:
    name: str  # the namespace
    veth: str  # our end of the pair
    here: str  # our address on the link
    there: str  # the host's address


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)


def unavailable() -> str | None:
    """Why namespaces cannot be made here (None when they can)."""
    if shutil.which("ip") is None:
        return "the 'ip' command (iproute2) is not installed"
    if os.geteuid() != 0:
        return "creating network namespaces needs root"
    probe = f"tlswp{os.getpid() % 100000}"
    try:
        _ip("netns", "add", probe)
        _ip("netns", "del", probe)
    except (subprocess.CalledProcessError, OSError) as error:
        return f"ip netns add failed: {getattr(error, 'stderr', '') or error}"
    return None


def make_hosts(count: int) -> list[Host]:
    """``count`` namespaces, host k on 10.231.<k>.0/30 (addresses only on our own veths)."""
    tag = os.getpid() % 10000
    hosts = []
    try:
        for k in range(count):
            ns, veth, peer = f"tlsw{tag}h{k}", f"tlsw{tag}a{k}", f"tlsw{tag}b{k}"
            here, there = f"10.231.{k + 1}.1", f"10.231.{k + 1}.2"
            _ip("netns", "add", ns)
            hosts.append(Host(name=ns, veth=veth, here=here, there=there))
            _ip("link", "add", veth, "type", "veth", "peer", "name", peer)
            _ip("link", "set", peer, "netns", ns)
            _ip("addr", "add", f"{here}/30", "dev", veth)
            _ip("link", "set", veth, "up")
            _ip("-n", ns, "addr", "add", f"{there}/30", "dev", peer)
            _ip("-n", ns, "link", "set", peer, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            # Our other links' addresses are reachable through ours (delivered locally here).
            _ip("-n", ns, "route", "add", "10.231.0.0/16", "via", here)
    except Exception:
        remove_hosts(hosts)
        raise
    return hosts


def remove_hosts(hosts: list[Host]) -> None:
    for host in hosts:
        subprocess.run(["ip", "link", "del", host.veth], capture_output=True, timeout=10)
        subprocess.run(["ip", "netns", "del", host.name], capture_output=True, timeout=10)


def link(host: Host, up: bool) -> None:
    _ip("link", "set", host.veth, "up" if up else "down")


def free_port(address: str) -> int:
    with socket.socket() as sock:
        sock.bind((address, 0))
        return sock.getsockname()[1]
