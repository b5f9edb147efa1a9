"""Reading tlswarm MCAP logs, complete or cut short by a crash, into messages in tick order."""

from __future__ import annotations

import dataclasses
import json
import struct
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from tlswarm.core.errors import TlswarmError
from tlswarm.logs.recorder import FORMAT_VERSION, MESSAGE_ENCODING, METADATA_NAME, SCHEMA_ENCODING
from tlswarm.wire import keys
from tlswarm.wire.codec import decode_json
from tlswarm.wire.messages import WireError, from_dict, type_for_schema

MCAP_MAGIC = b"\x89MCAP0\r\n"


class LogError(TlswarmError):
    """A file that is not a readable tlswarm log (exit 2)."""


class CutLogWarning(UserWarning):
    """A log without its footer: the writer was killed; read up to the cut."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class ChannelInfo:
    topic: str
    schema: str
    count: int
    pids: tuple[int, ...]
    robot: int | None


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Record:
    """One logged message, still encoded."""

    tick: int
    topic: str
    sequence: int
    publish_time: int
    data: bytes


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class LoggedMessage:
    tick: int
    topic: str
    sequence: int
    publish_time: int
    message: Any  # a wire dataclass, or a dict with decode="dict"


@dataclasses.dataclass(frozen=True, kw_only=True)
class RunLog:
    """A tlswarm log: its metadata, channels, and messages in (tick, topic, sequence) order."""

    path: Path
    metadata: dict[str, str]
    channels: dict[str, ChannelInfo]
    records: tuple[Record, ...]
    complete: bool
    warning: str | None

    @property
    def format_version(self) -> str:
        return self.metadata.get("format_version", "")

    @property
    def run_id(self) -> str:
        return self.metadata.get("run_id", "")

    @property
    def scenario(self) -> str:
        return self.metadata.get("scenario", "")

    @property
    def seed(self) -> int | None:
        seed = self.metadata.get("seed", "")
        return int(seed) if seed.lstrip("-").isdigit() else None

    @property
    def meta(self) -> dict[str, Any] | None:
        """The run's Meta message as JSON data (None if the log has none)."""
        text = self.metadata.get("meta")
        return json.loads(text) if text else None

    @property
    def pids(self) -> dict[str, tuple[int, ...]]:
        """Process ids that sent each channel (from the sample attachments)."""
        return {topic: info.pids for topic, info in self.channels.items() if info.pids}

    @property
    def ticks(self) -> int:
        """Number of ticks covered: last tick + 1 (0 for an empty log)."""
        return self.records[-1].tick + 1 if self.records else 0

    @property
    def last_tick(self) -> int | None:
        return max((r.tick for r in self.records), default=None)

    @property
    def robots(self) -> tuple[int, ...]:
        found = {info.robot for info in self.channels.values() if info.robot is not None}
        meta = self.meta
        if meta and isinstance(meta.get("robots"), list):
            found.update(r for r in meta["robots"] if isinstance(r, int))
        return tuple(sorted(found))

    def topics(self, channel: str | None = None, robot: int | None = None) -> list[str]:
        """Topics whose channel name (``obs``, ``clock``...) and robot match, sorted."""
        out = []
        for topic, info in self.channels.items():
            parsed = keys.parse_key(topic)
            if channel is not None and parsed.channel != channel:
                continue
            if robot is not None and info.robot != robot:
                continue
            out.append(topic)
        return sorted(out)

    def messages(
        self,
        topics: str | list[str] | None = None,
        *,
        decode: str = "dataclass",
    ) -> Iterator[LoggedMessage]:
        """Messages in (tick, topic, sequence) order, decoded to dataclasses (or ``"dict"``)."""
        # An empty list selects nothing; None selects every topic.
        wanted = None if topics is None else {topics} if isinstance(topics, str) else set(topics)
        types = {t: type_for_schema(info.schema) for t, info in self.channels.items()}
        for record in self.records:
            if wanted is not None and record.topic not in wanted:
                continue
            data = decode_json(record.data, f"{record.topic} #{record.sequence}")
            if decode == "dataclass":
                try:
                    value = from_dict(types[record.topic], data)
                except WireError as error:
                    raise LogError(
                        f"{self.path}: message #{record.sequence} on {record.topic} "
                        f"(tick {record.tick}) does not fit its type: {error}"
                    ) from None
            else:
                value = data
            yield LoggedMessage(
                tick=record.tick,
                topic=record.topic,
                sequence=record.sequence,
                publish_time=record.publish_time,
                message=value,
            )


def _major(version: str) -> str:
    return version.split(".", 1)[0]


def open_log(path: str | Path, *, warn: bool = True) -> RunLog:
    """Read a tlswarm log. A log cut by a crash is read up to the cut, with a CutLogWarning."""
    path = Path(path)
    try:
        stream = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as error:
        raise LogError(f"cannot open it ({error.strerror})", where=str(path)) from None
    with stream:
        head = stream.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            if MCAP_MAGIC.startswith(head) and head:
                raise LogError("truncated MCAP file, nothing readable", where=str(path))
            raise LogError("not an MCAP file", where=str(path), expected="the MCAP magic bytes")
        stream.seek(0)
        scan = _scan(path, stream)
    nothing = scan.header is None or (not scan.meta_records and not scan.messages)
    if nothing and scan.cut:
        raise LogError(f"truncated MCAP file, nothing readable ({scan.cut})", where=str(path))
    metadata: dict[str, str] = {}
    for record in scan.meta_records:
        metadata.update(record)
    if not scan.meta_records:
        raise LogError(
            f"{path}: an MCAP file without tlswarm metadata (not a tlswarm log; "
            f"written by {scan.header.library or 'an unknown tool'})"
            if scan.header is not None
            else f"{path}: an MCAP file without tlswarm metadata (not a tlswarm log)"
        )
    version = metadata.get("format_version", "")
    if _major(version) != _major(FORMAT_VERSION):
        raise LogError(
            f"{path}: log format version {version!r} is not supported "
            f"(this tlswarm reads version {FORMAT_VERSION}); use the tlswarm that wrote it"
        )
    period = metadata.get("period_ns", "")
    period_ns = int(period) if period.isdigit() and int(period) > 0 else None

    channels, records = _collect(path, scan, period_ns)
    warning = None
    if not scan.complete:
        last = records[-1].tick if records else None
        survived = "no tick survived" if last is None else f"ticks 0-{last} survived"
        warning = (
            f"{path}: log cut short (the recorder did not finish it: {scan.cut}); "
            f"read {len(records)} messages, {survived}"
        )
        if warn:
            warnings.warn(warning, CutLogWarning, stacklevel=2)
    return RunLog(
        path=path,
        metadata=metadata,
        channels=channels,
        records=records,
        complete=scan.complete,
        warning=warning,
    )


@dataclasses.dataclass
class _Scan:
    header: Header | None = None
    schemas: dict[int, Schema] = dataclasses.field(default_factory=dict)
    channels: dict[int, Channel] = dataclasses.field(default_factory=dict)
    messages: list[Message] = dataclasses.field(default_factory=list)
    meta_records: list[dict[str, str]] = dataclasses.field(default_factory=list)
    complete: bool = False
    cut: str = ""


def _scan(path: Path, stream: Any) -> _Scan:
    """One pass over the records (as mcap's NonSeekingReader does), stopping at a cut."""
    scan = _Scan()
    reader = StreamReader(stream, validate_crcs=True, record_size_limit=1 << 30)
    try:
        for record in reader.records:
            if isinstance(record, Header):
                scan.header = record
            elif isinstance(record, Schema):
                scan.schemas[record.id] = record
            elif isinstance(record, Channel):
                scan.channels[record.id] = record
            elif isinstance(record, Message):
                scan.messages.append(record)
            elif isinstance(record, Metadata) and record.name == METADATA_NAME:
                scan.meta_records.append(dict(record.metadata))
            elif isinstance(record, Footer):
                scan.complete = True
    except EndOfFile:
        scan.cut = "file ends mid-record"
    except (McapError, struct.error, ValueError, UnicodeDecodeError, OSError) as error:
        # A half-written chunk fails its CRC or decompression; all before it is intact.
        text = str(error).splitlines()[0] if str(error) else type(error).__name__
        scan.cut = f"unreadable record: {text}"
    except Exception as error:  # zstandard.ZstdError and friends: still a cut, not a crash
        scan.cut = f"unreadable record: {type(error).__name__}"
    if scan.header is None and not scan.cut:
        scan.cut = "no header"
    if scan.complete and not _ends_with_magic(stream):
        # The footer was read but the closing magic bytes are cut (the reader does not ask
        # for them): every record is intact, yet the file is not the one the writer finished.
        scan.complete = False
        scan.cut = scan.cut or "file ends inside the closing magic bytes"
    return scan


def _ends_with_magic(stream: Any) -> bool:
    stream.seek(0, 2)
    size = stream.tell()
    if size < len(MCAP_MAGIC):
        return False
    stream.seek(size - len(MCAP_MAGIC))
    return stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def _collect(
    path: Path, scan: _Scan, period_ns: int | None
) -> tuple[dict[str, ChannelInfo], tuple[Record, ...]]:
    pids_text = None
    pids: dict[str, list[int]] = {}
    for meta_record in scan.meta_records:
        if meta_record.get("pids"):
            pids_text = meta_record["pids"]
    if pids_text:
        try:
            pids = json.loads(pids_text)
        except json.JSONDecodeError:
            pids = {}
    topic_of: dict[int, str] = {}
    schema_of: dict[str, str] = {}
    for channel in scan.channels.values():
        schema = scan.schemas.get(channel.schema_id)
        if schema is None or schema.encoding != SCHEMA_ENCODING:
            raise LogError(f"{path}: channel {channel.topic} has no jsonschema schema")
        if channel.message_encoding != MESSAGE_ENCODING:
            raise LogError(
                f"{path}: channel {channel.topic} uses encoding "
                f"{channel.message_encoding!r}, expected 'json'"
            )
        try:
            type_for_schema(schema.name)
        except WireError as error:
            raise LogError(f"{path}: channel {channel.topic}: {error}") from None
        topic_of[channel.id] = channel.topic
        schema_of[channel.topic] = schema.name

    records = []
    for message in scan.messages:
        topic = topic_of.get(message.channel_id)
        if topic is None:
            raise LogError(f"{path}: a message on unknown channel id {message.channel_id}")
        if period_ns is not None:
            tick = message.log_time // period_ns
        else:
            # Without the period (cut before Meta) the tick is in the payload itself.
            tick = int(decode_json(message.data, topic).get("tick", 0))
        records.append(
            Record(
                tick=tick,
                topic=topic,
                sequence=message.sequence,
                publish_time=message.publish_time,
                data=bytes(message.data),
            )
        )
    records.sort(key=lambda r: (r.tick, r.topic, r.sequence))
    counts: dict[str, int] = {}
    for record in records:
        counts[record.topic] = counts.get(record.topic, 0) + 1
    channels = {}
    for topic in sorted(schema_of):
        try:
            robot = keys.parse_key(topic).robot
        except WireError:
            robot = None
        channels[topic] = ChannelInfo(
            topic=topic,
            schema=schema_of[topic],
            count=counts.get(topic, 0),
            pids=tuple(pids.get(topic, ())),
            robot=robot,
        )
    return channels, tuple(records)
