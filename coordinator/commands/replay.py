"""`tlswarm replay RUN.mcap [--robot ID]`: re-simulate a logged run (or one robot) and compare."""

from __future__ import annotations

import argparse
import gc
import os
import sys

from tlswarm.coordinator.commands._args import add_log_limit, log_limit, print_json


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "replay",
        help="re-run a logged run (or one robot's planner) and compare with the log",
        description=(
            "Without --robot: re-run the whole swarm (router, recorder, sim, robot processes) "
            "from the scenario, seed and run id stored in the log and compare every message "
            "payload with the log, channel by channel, ignoring only wall_* fields. With "
            "--robot ID: feed that robot's logged observations and inbox to a fresh planner in "
            "this process (no Zenoh) and compare its cmd, share and status. Exit 0 identical, "
            "1 a divergence (or a run that cannot be re-simulated), 2 bad input."
        ),
    )
    p.add_argument("log", metavar="RUN.mcap", help="a log written by tlswarm run")
    p.add_argument("--robot", type=int, metavar="ID", help="replay only this robot's planner")
    p.add_argument("--keep", metavar="PATH", help="keep the re-simulated log at PATH")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_log_limit(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    if args.robot is not None:
        # A robot's replay is one short pass that makes few reference cycles, while the
        # collector would walk every object of the imports (numpy's included) again and again:
        # about 10 ms of a 0.3 s command. The memory it holds is bounded by the log's size
        # limit; the collector is back on before anything else runs in this process.
        gc.disable()
        try:
            return _robot(args)
        finally:
            # What exists now is moved out of the collector's sight (gc.freeze): the
            # interpreter's exit, which follows for the command line, then does not walk it
            # all again, 25 ms of the command. Those objects are only the imports and the
            # replay's values (freed by reference counting as usual); a cycle among them would
            # outlive this call in a longer process (one that calls gc.unfreeze reclaims it).
            gc.freeze()
            gc.enable()
    from tlswarm.logs.reader import open_log

    log = open_log(args.log, warn=False, max_bytes=log_limit(args))
    if log.warning:
        print(f"tlswarm replay: warning: {log.warning}", file=sys.stderr)
    # Imported here, not above: a robot's replay needs no zenoh, launch or processes.
    from tlswarm.coordinator.resimulate import replay
    from tlswarm.logs.replay import NotReplayable

    try:
        outcome = replay(log, keep=args.keep)
    except NotReplayable as why:
        if args.json:
            print_json({"identical": False, "replayable": False, "reason": str(why)})
        else:
            print(f"not replayable: {why}")
        return 1
    if args.json:
        data = {"replayable": True, **outcome.comparison.to_json()}
        data["replay_failures"] = list(outcome.failures)
        print_json(data)
    else:
        print(outcome.describe())
    return 0 if outcome.comparison.identical else 1


def _robot(args: argparse.Namespace) -> int:
    """``replay --robot ID``: that robot's planner in this process, against the log."""
    # The robot's mind needs numpy but no BLAS: one OpenBLAS thread, not one per core,
    # started (and spinning) at import on a box whose cores the user's other work holds.
    # Set before the imports below load numpy; a value the user set is kept.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from tlswarm.logs.reader import open_log
    from tlswarm.logs.robot_replay import heard_by, replay_robot

    # Only what that robot heard is read: its obs, its outputs and the robots' shares.
    log = open_log(args.log, warn=False, topics=heard_by(args.robot), max_bytes=log_limit(args))
    if log.warning:
        print(f"tlswarm replay: warning: {log.warning}", file=sys.stderr)
    result = replay_robot(log, args.robot)
    if args.json:
        print_json(result.to_json())
    else:
        print(result.describe())
    return 0 if result.identical else 1
