"""`tlswarm world`: generate a building map (rooms, doors, corridors, labelled request cells)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "world",
        help="generate a map: rooms, doors, corridors and labelled request cells",
        description=(
            "Write a seeded random building map in the scenario map format ('#' wall, '.' free, "
            "a letter = a labelled cell). Every free cell is reachable from every other. With "
            "-o NAME.toml the output is a scenario fragment ([world] map and [labels]); with "
            "any other name, the bare map (its letter table is printed)."
        ),
    )
    p.add_argument(
        "--size",
        metavar="ROWSxCOLS",
        help="map size, e.g. 30x40 (required without --robots; with it, ~40 free cells a robot)",
    )
    p.add_argument(
        "--rooms", type=int, help="number of rooms (default: one per ~80 cells, as many as fit)"
    )
    p.add_argument(
        "--requests",
        default="",
        metavar="TYPE=COUNT,...",
        help="labelled request cells, e.g. sample=2,base=1 (TYPE a proposition name)",
    )
    p.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    swarm = p.add_argument_group(
        "a whole swarm scenario",
        "--robots N writes a complete scenario instead: a building with one-cell doors, N robots "
        "at distinct free start cells, each with its own random task over --types request types, "
        "checked satisfiable on the full map (tlswarm.coordinator.swarmgen); --json adds each "
        "robot's lower bound (its shortest satisfying path alone on the full map)",
    )
    swarm.add_argument("--robots", type=int, metavar="N", help="number of robots")
    swarm.add_argument(
        "--known", choices=("all", "start"), default="all", help="the robots' prior map"
    )
    swarm.add_argument(
        "--types", type=int, default=4, metavar="K", help="request types a..; default 4"
    )
    swarm.add_argument(
        "--comm-range", type=float, default=6.0, metavar="CELLS", help="default 6 (at least 2)"
    )
    swarm.add_argument("--max-ticks", type=int, metavar="T", help="default 20 x (rows + cols)")
    p.add_argument("-o", "--output", metavar="MAP.txt", help="output file (default: stdout)")
    p.add_argument("--json", action="store_true", help="print a JSON description on stdout")
    p.set_defaults(handler=handle)


def fragment(text: str, labels: dict[str, str]) -> str:
    """A scenario TOML fragment holding the map and its letter table."""
    lines = ["[world]", f'map = """\n{text}\n"""', "", "[labels]"]
    lines += [f'{letter} = "{name}"' for letter, name in sorted(labels.items())]
    return "\n".join(lines) + "\n"


def handle(args: argparse.Namespace) -> int:
    import numpy as np

    from tlswarm.coordinator.worldgen import WorldError, generate, parse_requests, parse_size

    if args.robots is not None:
        return _swarm(args)
    if args.size is None:
        raise WorldError("--size: missing", expected="ROWSxCOLS, e.g. 30x40 (or --robots N)")
    rows, cols = parse_size(args.size)
    requests = parse_requests(args.requests)
    if args.seed < 0:
        raise WorldError(f"seed: expected a non-negative integer, got {args.seed}")
    world = generate(
        rows=rows,
        cols=cols,
        rooms=args.rooms,
        requests=requests,
        rng=np.random.default_rng(args.seed),
    )
    body = fragment(world.text, world.labels) if _is_toml(args.output) else world.text + "\n"
    if args.output:
        path = Path(args.output)
        try:
            path.write_text(body, encoding="utf-8")
        except OSError as error:
            raise WorldError(f"-o {path}: cannot write the map ({error.strerror})") from None
    description = {
        "map": args.output,
        "rows": world.rows,
        "cols": world.cols,
        "rooms": len(world.rooms),
        "doors": len(world.doors),
        "labels": world.labels,
        "requests": {name: [list(c) for c in cells] for name, cells in world.requests.items()},
        "seed": args.seed,
    }
    if args.json:
        if not args.output:
            description["text"] = world.text
        print(json.dumps(description, sort_keys=True))
    elif args.output:
        counts = ", ".join(f"{n}={len(c)}" for n, c in world.requests.items()) or "none"
        print(
            f"wrote {args.output}: {rows}x{cols}, {len(world.rooms)} rooms, "
            f"{len(world.doors)} doors, requests {counts}"
        )
        if world.labels and not _is_toml(args.output):
            print("for the scenario:\n" + fragment("...", world.labels).split("\n\n", 1)[1])
    else:
        sys.stdout.write(body)
        if world.labels:
            print("\n" + fragment("", world.labels).split("\n\n", 1)[1], file=sys.stderr)
    return 0


def _swarm(args: argparse.Namespace) -> int:
    """``--robots N``: a whole swarm scenario (TOML) on stdout or in ``-o``."""
    from tlswarm.coordinator.swarmgen import generate_swarm, size_for
    from tlswarm.coordinator.worldgen import WorldError, parse_size

    if args.requests:
        raise WorldError(
            "--requests: not with --robots", expected="--types K (the swarm's request types)"
        )
    rows, cols = size_for(args.robots) if args.size is None else parse_size(args.size)
    swarm = generate_swarm(
        rows=rows,
        cols=cols,
        robots=args.robots,
        seed=args.seed,
        known=args.known,
        types=args.types,
        rooms=args.rooms,
        comm_range=args.comm_range,
        max_ticks=args.max_ticks,
    )
    if args.output:
        path = Path(args.output)
        try:
            path.write_text(swarm.text, encoding="utf-8")
        except OSError as error:
            raise WorldError(f"-o {path}: cannot write the scenario ({error.strerror})") from None
    if args.json:
        description = {
            "scenario": args.output,
            "rows": rows,
            "cols": cols,
            "rooms": len(swarm.world.rooms),
            "doors": len(swarm.world.doors),
            "robots": [
                {"id": i, "start": list(start), "task": task, "lower_bound": bound}
                for i, (start, task, bound) in enumerate(
                    zip(swarm.starts, swarm.tasks, swarm.bounds, strict=True)
                )
            ],
            "makespan_lower_bound": max(swarm.bounds),
            "sum_of_costs_lower_bound": sum(swarm.bounds),
            "seed": args.seed,
        }
        if not args.output:
            description["text"] = swarm.text
        print(json.dumps(description, sort_keys=True))
    elif args.output:
        print(
            f"wrote {args.output}: {rows}x{cols}, {len(swarm.world.rooms)} rooms, "
            f"{len(swarm.world.doors)} doors, {args.robots} robots; lower bounds: makespan "
            f"{max(swarm.bounds)}, sum of costs {sum(swarm.bounds)}"
        )
    else:
        sys.stdout.write(swarm.text)
    return 0


def _is_toml(output: str | None) -> bool:
    return output is not None and output.lower().endswith(".toml")
