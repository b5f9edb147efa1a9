"""The recorder process: subscribes to ``tlswarm/<run>/**`` and writes one crash-safe MCAP file."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime as dt
import importlib.metadata
import json
import math
import os
import platform
import signal
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import msgspec
from mcap.writer import CompressionType, Writer

from tlswarm.core.errors import TlswarmError
from tlswarm.core.exits import exit_code
from tlswarm.core.signals import routed_signals
from tlswarm.logs.format import (
    FORMAT_VERSION,
    MESSAGE_ENCODING,
    METADATA_NAME,
    PROFILE,
    SCHEMA_ENCODING,
)
from tlswarm.wire import keys
from tlswarm.wire.codec import dumps, encode
from tlswarm.wire.lifeline import watch_parent
from tlswarm.wire.messages import WireError, json_schema, schema_name
from tlswarm.wire.session import Inbox, close_session, declare_token, open_client, sender_pid


class _Tick(msgspec.Struct):
    """What the recorder needs of a payload: a JSON object with an integer ``tick``."""

    tick: int


# msgspec parses the whole payload (bad JSON, NaN, trailing bytes and non-UTF-8 all fail) but
# builds only ``tick``: ~1 us a message where json.loads took ~12 (issue 15: the recorder's
# biggest cost was parsing every payload in full just for its tick).
_TICK_OF = msgspec.json.Decoder(_Tick)
_FULL = frozenset({"Meta", "Event", "Control"})
"""Message types the recorder reads in full: the run's period, its end, its stop."""

DEFAULT_CONTROL_PERIOD = 0.5  # used only when a run ends without any Meta message


class RecorderError(TlswarmError):
    """The recorder cannot start: a bad output path or arguments."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class RecorderConfig:
    router: str
    run_id: str
    out: Path
    flush_ticks: int = 5
    flush_seconds: float = 0.5
    drain_seconds: float = 0.3
    max_drain_seconds: float = 3.0
    connect_timeout_s: float = 5.0
    parent: int | None = None

    def __post_init__(self) -> None:
        keys.check_run_id(self.run_id)
        if self.flush_ticks < 1 or self.flush_seconds <= 0:
            raise RecorderError("flush_ticks must be >= 1 and flush_seconds > 0")


def log_file_name(
    out_dir: str | Path, name: str, seed: int, when: dt.datetime | None = None
) -> Path:
    """``<out>/<name>-<seed>-<UTC time>.mcap`` (DESIGN.md issue 3 part 5)."""
    when = when or dt.datetime.now(dt.UTC)
    stamp = when.astimezone(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path(out_dir) / f"{name}-{seed}-{stamp}.mcap"


def package_versions() -> dict[str, str]:
    """Versions of the parts that decide a run's bytes (recorded in the log's metadata)."""
    out = {"python": platform.python_version()}
    for dist in ("tlswarm", "eclipse-zenoh", "mcap", "numpy", "scipy", "networkx", "pymunk"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "absent"
    return out


class LogWriter:
    """One MCAP file: a channel (with its JSON Schema) per key, log_time = simulated ns.

    Messages that arrive before the run's Meta wait in memory, because log_time needs the
    Meta's control period; a run normally publishes Meta before anything else.
    """

    def __init__(self, path: Path, run_id: str, *, flush_ticks: int, flush_seconds: float) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(path, "wb")  # noqa: SIM115 - closed in finish()
        except OSError as error:
            raise RecorderError(f"cannot write the log {path}: {error.strerror}") from None
        try:
            self._start(path, run_id, flush_ticks=flush_ticks, flush_seconds=flush_seconds)
        except BaseException:
            self._file.close()  # finish() will never be called on a writer that did not start
            raise

    def _start(self, path: Path, run_id: str, *, flush_ticks: int, flush_seconds: float) -> None:
        self.path = path
        self.run_id = run_id
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=f"tlswarm-recorder {FORMAT_VERSION}")
        self._types: dict[str, type] = {}
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._pids: dict[str, set[int]] = {}
        self._pending: list[tuple[str, int, bytes, int, int | None]] = []
        self._period_ns: int | None = None
        self._meta: dict[str, Any] | None = None
        self._flush_ticks = flush_ticks
        self._flush_seconds = flush_seconds
        self._last_flush_tick = 0
        self._last_flush_time = time.monotonic()
        self._max_tick = -1
        self._dirty = False
        self.messages = 0
        self.skipped: dict[str, int] = {}
        self.first_skip: str | None = None
        self._info: dict[str, str] = {
            "format_version": FORMAT_VERSION,
            "run_id": run_id,
            "recorder_pid": str(os.getpid()),
            "recorder_versions": dumps(package_versions()).decode(),
            "state": "recording",
        }
        # Written first, so that even a log cut before any message says what it is.
        self._writer.add_metadata(METADATA_NAME, dict(self._info))
        self._writer.flush()

    # -- receiving ------------------------------------------------------------------------

    def add(self, key: str, payload: bytes, pid: int | None) -> dict[str, Any] | None:
        """Record one sample; returns its decoded JSON for a Meta, Event or Control (``{}``
        for the other types), None when it was skipped."""
        try:
            cls = self._types.get(key)
            if cls is None:
                cls = self._types[key] = keys.channel_type(key)
        except WireError as error:
            self._skip(key, str(error))
            return None
        name = cls.__name__
        try:
            tick = _TICK_OF.decode(payload).tick
            if tick < 0:
                raise WireError(f"{name} on {key}: a negative 'tick'")
            data: dict[str, Any] = json.loads(payload) if name in _FULL else {}
        except msgspec.ValidationError as error:
            self._skip(key, f"{name} on {key}: no integer 'tick' field ({error})")
            return None
        except msgspec.DecodeError as error:
            self._skip(key, f"{name} on {key}: not JSON ({error})")
            return None
        except (WireError, ValueError) as error:
            self._skip(key, str(error))
            return None
        if name == "Meta" and self._meta is None:
            self._on_meta(data)
        if self._period_ns is None:
            self._pending.append((key, tick, payload, time.time_ns(), pid))
        else:
            self._write(key, tick, payload, time.time_ns(), pid)
        return data

    def _skip(self, key: str, reason: str) -> None:
        self.skipped[key] = self.skipped.get(key, 0) + 1
        if self.first_skip is None:
            self.first_skip = reason
            print(f"tlswarm recorder: skipped a message: {reason}", file=sys.stderr)

    def _on_meta(self, data: dict[str, Any]) -> None:
        period = data.get("control_period")
        if isinstance(period, bool) or not isinstance(period, int | float) or period <= 0:
            self._skip("meta", f"Meta without a positive control_period: {period!r}")
            return
        self._meta = data
        self._set_period(float(period))
        self._info.update(self._meta_info(data))
        self._writer.add_metadata(METADATA_NAME, dict(self._info))
        for pending in self._pending:
            self._write(*pending)
        self._pending.clear()
        self.flush()

    def _set_period(self, period: float) -> None:
        self._period_ns = max(1, round(period * 1e9))
        self._info["control_period"] = repr(period)
        self._info["period_ns"] = str(self._period_ns)

    @staticmethod
    def _meta_info(data: dict[str, Any]) -> dict[str, str]:
        versions = data.get("versions") if isinstance(data.get("versions"), dict) else {}
        return {
            "name": str(data.get("name", "")),
            "seed": str(data.get("seed", "")),
            "scenario": str(data.get("scenario", "")),
            "robots": dumps(data.get("robots", [])).decode(),
            "versions": dumps(versions).decode(),
            "meta": dumps(data).decode(),
        }

    def _channel(self, key: str) -> int:
        channel = self._channels.get(key)
        if channel is None:
            cls = keys.channel_type(key)
            name = schema_name(cls)
            schema = self._schemas.get(name)
            if schema is None:
                schema = self._writer.register_schema(
                    name=name, encoding=SCHEMA_ENCODING, data=dumps(json_schema(cls))
                )
                self._schemas[name] = schema
            parsed = keys.parse_key(key)
            metadata = {} if parsed.robot is None else {"robot": str(parsed.robot)}
            channel = self._writer.register_channel(
                topic=key, message_encoding=MESSAGE_ENCODING, schema_id=schema, metadata=metadata
            )
            self._channels[key] = channel
            self._sequence[key] = 0
        return channel

    def _write(self, key: str, tick: int, payload: bytes, wall_ns: int, pid: int | None) -> None:
        assert self._period_ns is not None
        channel = self._channel(key)
        self._writer.add_message(
            channel_id=channel,
            log_time=tick * self._period_ns,
            data=payload,
            publish_time=wall_ns,
            sequence=self._sequence[key],
        )
        self._sequence[key] += 1
        if pid is not None:
            self._pids.setdefault(key, set()).add(pid)
        self.messages += 1
        self._dirty = True
        self._max_tick = max(self._max_tick, tick)
        if self._max_tick - self._last_flush_tick >= self._flush_ticks:
            self.flush()

    # -- flushing and finishing -----------------------------------------------------------

    def flush_if_due(self) -> None:
        if self._dirty and time.monotonic() - self._last_flush_time >= self._flush_seconds:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and push it to the OS: a crash loses nothing before."""
        self._writer.flush()
        self._last_flush_tick = max(self._max_tick, 0)
        self._last_flush_time = time.monotonic()
        self._dirty = False

    def finish(self, reason: str) -> None:
        if self._period_ns is None:
            # No Meta ever came: still write what arrived, on the default period, and say so.
            self._set_period(DEFAULT_CONTROL_PERIOD)
            self._info["warning"] = "no Meta message was received"
            for pending in self._pending:
                self._write(*pending)
            self._pending.clear()
        self._info.update(
            {
                "state": "complete",
                "end_reason": reason,
                "messages": str(self.messages),
                "last_tick": str(self._max_tick),
                "pids": dumps({k: sorted(v) for k, v in sorted(self._pids.items())}).decode(),
                "skipped": dumps(self.skipped).decode(),
            }
        )
        if self.first_skip:
            self._info["first_skip"] = self.first_skip
        self._writer.add_metadata(METADATA_NAME, dict(self._info))
        self._writer.finish()
        self._file.close()


def write_log(
    path: str | Path, run_id: str, samples: Iterable[tuple[str, Any, int | None]], **kwargs: Any
) -> Path:
    """Write ``(key, message, pid)`` samples straight to a log, as the recorder would (no bus).

    For tests and tools; ``kwargs`` go to LogWriter (``flush_ticks``, ``flush_seconds``).
    """
    path = Path(path)
    writer = LogWriter(
        path,
        run_id,
        flush_ticks=kwargs.get("flush_ticks", 5),
        flush_seconds=kwargs.get("flush_seconds", 0.5),
    )
    for key, msg, pid in samples:
        writer.add(key, msg if isinstance(msg, bytes) else encode(msg), pid)
    writer.finish(kwargs.get("reason", "written directly"))
    return path


# --------------------------------------------------------------------------------------------
# The process


class _Stop:
    def __init__(self) -> None:
        self.reason: str | None = None
        self.immediate = False

    def signal(self, signum: int, _frame: Any) -> None:
        self.reason = signal.Signals(signum).name
        self.immediate = True


def main(config: RecorderConfig) -> int:
    """Record the run until its end Event, a stop Control, SIGTERM/SIGINT or an orphaning.

    The signal handlers, the log, the session, the subscription and the token are held by one
    ExitStack. On the way out, in this order: the token goes, the samples already queued are
    written, the session closes, the log is finished (whatever happened, it is complete and
    says why it ended), and the previous signal handlers are back.
    """
    stop = _Stop()
    with contextlib.ExitStack() as stack:
        stack.enter_context(routed_signals(stop.signal))
        writer = LogWriter(
            config.out,
            config.run_id,
            flush_ticks=config.flush_ticks,
            flush_seconds=config.flush_seconds,
        )
        stack.callback(lambda: writer.finish(stop.reason or "recorder error"))
        if config.parent is not None:

            def orphaned() -> None:
                stop.reason, stop.immediate = "parent gone", True

            watch_parent(config.parent, orphaned)
        session = open_client(config.router, timeout_s=config.connect_timeout_s)
        stack.callback(close_session, session)
        # Subscribe first, then announce: whoever waits for our token knows we hear everything.
        inbox = Inbox(session, keys.run_wildcard(config.run_id))
        stack.callback(_drain, inbox, writer)
        stack.enter_context(declare_token(session, keys.alive_key(config.run_id, "recorder")))
        _record(writer, inbox, stop, config)
    return 0


def _drain(inbox: Inbox, writer: LogWriter) -> None:
    """Stop listening, then write what was already queued: it is part of the run."""
    inbox.undeclare()
    while (sample := inbox.get_nowait()) is not None:
        writer.add(str(sample.key_expr), sample.payload.to_bytes(), sender_pid(sample))


def _record(writer: LogWriter, inbox: Inbox, stop: _Stop, config: RecorderConfig) -> None:
    end_key = keys.event_key(config.run_id)
    control_key = keys.control_key(config.run_id)
    drain_until: float | None = None
    drain_limit = math.inf  # set with drain_until: the drain never outlasts this
    while not stop.immediate:
        now = time.monotonic()
        if drain_until is not None and (now >= drain_until or now >= drain_limit):
            return
        timeout = min(0.1, config.flush_seconds)
        if drain_until is not None:
            timeout = max(0.0, min(timeout, drain_until - now))
        sample = inbox.get(timeout=timeout)
        if sample is None:
            writer.flush_if_due()
            continue
        key = str(sample.key_expr)
        data = writer.add(key, sample.payload.to_bytes(), sender_pid(sample))
        writer.flush_if_due()
        if drain_until is not None:
            drain_until = time.monotonic() + config.drain_seconds  # quiet period restarts
        elif data is not None and (
            (key == end_key and data.get("kind") == "end")
            or (key == control_key and data.get("action") == "stop")
        ):
            stop.reason = "end event" if key == end_key else "stop control"
            drain_until = time.monotonic() + config.drain_seconds
            drain_limit = time.monotonic() + config.max_drain_seconds


def parse_args(argv: Sequence[str] | None = None) -> RecorderConfig:
    parser = argparse.ArgumentParser(
        prog="python -m tlswarm.logs.recorder", description="Record a tlswarm run to an MCAP file."
    )
    parser.add_argument("--router", required=True, help="router endpoint, tcp/127.0.0.1:PORT")
    parser.add_argument("--run-id", required=True)
    parser.add_argument("--out", required=True, type=Path, help="the .mcap file to write")
    parser.add_argument("--flush-ticks", type=int, default=5)
    parser.add_argument("--flush-seconds", type=float, default=0.5)
    parser.add_argument("--connect-timeout", type=float, default=5.0)
    parser.add_argument("--parent", type=int, default=None, help="exit when this pid is gone")
    args = parser.parse_args(argv)
    return RecorderConfig(
        router=args.router,
        run_id=args.run_id,
        out=args.out,
        flush_ticks=args.flush_ticks,
        flush_seconds=args.flush_seconds,
        connect_timeout_s=args.connect_timeout,
        parent=args.parent,
    )


def cli(argv: Sequence[str] | None = None) -> int:
    try:
        return main(parse_args(argv))
    except TlswarmError as error:
        print(f"tlswarm recorder: {error}", file=sys.stderr)
        return exit_code(error)


if __name__ == "__main__":
    sys.exit(cli())
