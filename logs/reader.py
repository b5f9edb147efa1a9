"""Reading tlswarm MCAP logs, complete or cut short by a crash, into messages in tick order."""

from __future__ import annotations

import dataclasses
import io
import json
import os
import struct
import warnings
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from tlswarm.core.errors import TlswarmError
from tlswarm.logs.format import FORMAT_VERSION, MESSAGE_ENCODING, METADATA_NAME, SCHEMA_ENCODING
from tlswarm.wire import keys
from tlswarm.wire.codec import decode_fast, decode_json
from tlswarm.wire.messages import WireError, type_for_schema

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
        if not text:
            return None
        try:
            meta = json.loads(text)
        except (json.JSONDecodeError, RecursionError):
            raise LogError(
                "the run's Meta record is not valid JSON (a damaged log)", where=str(self.path)
            ) from None
        if not isinstance(meta, dict):
            raise LogError("the run's Meta record is not a JSON object", where=str(self.path))
        return meta

    @property
    def pids(self) -> dict[str, tuple[int, ...]]:
        """Process ids that sent each channel (from the sample attachments)."""
        return {topic: info.pids for topic, info in self.channels.items() if info.pids}

    @property
    def ticks(self) -> int:
        """The run's ticks K (README "Ticks"): the lockstep steps the sim took, 0..K-1.

        The sim ends a run at tick K with its final Clock and Obs and the end event, so K is
        the last tick the log holds; a log cut short holds tick K partially (0 when empty).
        """
        return self.records[-1].tick if self.records else 0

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
        memo: dict[Any, Any] = {}  # decode_fast's memo: payloads repeat but for their tick
        for record in self.records:
            if wanted is not None and record.topic not in wanted:
                continue
            if decode == "dataclass":
                # decode_fast: the values and errors of the strict decode, at a fraction of
                # its cost on the codec's own output (`tlswarm info` decodes every status).
                try:
                    value = decode_fast(types[record.topic], record.data, memo)
                except WireError as error:
                    raise LogError(
                        f"{self.path}: message #{record.sequence} on {record.topic} "
                        f"(tick {record.tick}) does not fit its type: {error}"
                    ) from None
            else:
                value = decode_json(record.data, f"{record.topic} #{record.sequence}")
            yield LoggedMessage(
                tick=record.tick,
                topic=record.topic,
                sequence=record.sequence,
                publish_time=record.publish_time,
                message=value,
            )


def _major(version: str) -> str:
    return version.split(".", 1)[0]


#: Bytes of log file read into memory at most (README "Limits"; `--max-log-mb` raises it):
#: the records are held decoded, several times the compressed file's size.
MAX_LOG_BYTES = 512 << 20


def open_log(
    path: str | Path,
    *,
    warn: bool = True,
    topics: Callable[[str], bool] | None = None,
    max_bytes: int = MAX_LOG_BYTES,
) -> RunLog:
    """Read a tlswarm log. A log cut by a crash is read up to the cut, with a CutLogWarning.

    With ``topics``, only the messages of the topics it accepts are kept (every channel is
    still listed, with the count of its kept messages): a robot's replay reads only what that
    robot heard. A file over ``max_bytes`` is refused before it is read.
    """
    path = Path(path)
    try:
        stream = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as error:
        raise LogError(f"cannot open it ({error.strerror})", where=str(path)) from None
    size = os.fstat(stream.fileno()).st_size
    if size > max_bytes:
        stream.close()
        raise LogError(
            f"the log has {size >> 20} MB, more than {max_bytes >> 20} MB",
            where=str(path),
            expected="a smaller log (raise the limit with --max-log-mb)",
        )
    with stream:
        head = stream.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            if MCAP_MAGIC.startswith(head) and head:
                raise LogError("truncated MCAP file, nothing readable", where=str(path))
            raise LogError("not an MCAP file", where=str(path), expected="the MCAP magic bytes")
        stream.seek(0)
        scan = _scan(path, stream, topics)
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
        if scan.skipped_last_time >= 0 and period_ns is not None:
            last = max(-1 if last is None else last, scan.skipped_last_time // period_ns)
        survived = "no tick survived" if last is None else f"ticks 0-{last} survived"
        warning = (
            f"{path}: log cut short (the recorder did not finish it: {scan.cut}); "
            f"read {len(records) + scan.skipped} messages, {survived}"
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
    # (channel id, sequence, log time, publish time, data) of every kept message
    messages: list[tuple[int, int, int, int, bytes]] = dataclasses.field(default_factory=list)
    meta_records: list[dict[str, str]] = dataclasses.field(default_factory=list)
    complete: bool = False
    cut: str = ""
    wanted: Callable[[str], bool] | None = None
    keep: dict[int, bool] = dataclasses.field(default_factory=dict)
    # Of the messages left out by ``wanted``: how many, and the latest log time (a cut log's
    # warning describes the file, not the selection).
    skipped: int = 0
    skipped_last_time: int = -1

    def add_channel(self, channel: Channel) -> None:
        self.channels[channel.id] = channel
        self.keep[channel.id] = self.wanted is None or self.wanted(channel.topic)


_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x03, 0x04, 0x05


# The recorder's chunks are a few MB at most (flushed every 5 ticks); a bigger claim is damage.
_MAX_CHUNK_BYTES = 256 << 20


def _read_chunk(chunk: Chunk, scan: _Scan) -> None:
    """The records of one chunk, parsed straight from the decompressed bytes.

    mcap's own chunk reader builds a Message object through a stream per record, most of a
    log's read time; here a message costs one struct unpack, and messages of topics not
    wanted are skipped unread. A damaged chunk raises before anything of it is kept.
    """
    if chunk.uncompressed_size > _MAX_CHUNK_BYTES:
        # a damaged header must not make us allocate gigabytes before its CRC is checked
        raise McapError(f"chunk claims {chunk.uncompressed_size} bytes uncompressed")
    if chunk.compression == "zstd":
        import zstandard

        data = zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size
        )
    elif chunk.compression == "":
        data = bytes(chunk.data)
    else:
        raise McapError(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise McapError("chunk size does not match its header")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise McapError("chunk CRC mismatch")
    view = memoryview(data)
    end = len(data)
    at = 0
    messages: list[tuple[int, int, int, int, bytes]] = []
    schemas: list[Schema] = []
    channels: list[Channel] = []
    keep = scan.keep
    skipped, last = 0, -1
    head, unpack_message = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    while at < end:
        opcode, length = head(data, at)
        start = at + 9
        at = start + length
        if at > end:
            raise McapError("a record runs past the end of its chunk")
        if opcode == _OP_MESSAGE:
            if length < _MESSAGE_HEAD.size:
                raise McapError("a message record shorter than its header")
            channel_id, sequence, log_time, publish_time = unpack_message(data, start)
            if keep.get(channel_id, True):
                messages.append(
                    (channel_id, sequence, log_time, publish_time, bytes(view[start + 22 : at]))
                )
            else:
                skipped += 1
                last = max(last, log_time)
        elif opcode == _OP_CHANNEL:
            channels.append(Channel.read(ReadDataStream(io.BytesIO(view[start:at]))))
        elif opcode == _OP_SCHEMA:
            schemas.append(Schema.read(ReadDataStream(io.BytesIO(view[start:at]))))
    for schema in schemas:
        scan.schemas[schema.id] = schema
    for channel in channels:
        scan.add_channel(channel)
    if scan.wanted is not None:
        # A channel first seen later in this chunk than its first message: decide it now.
        kept = [m for m in messages if scan.keep.get(m[0], True)]
        skipped += len(messages) - len(kept)
        last = max([last, *(m[2] for m in messages if not scan.keep.get(m[0], True))])
        messages = kept
    scan.messages.extend(messages)
    scan.skipped += skipped
    scan.skipped_last_time = max(scan.skipped_last_time, last)


def _scan(path: Path, stream: Any, topics: Callable[[str], bool] | None = None) -> _Scan:
    """One pass over the records (as mcap's NonSeekingReader does), stopping at a cut."""
    scan = _Scan(wanted=topics)
    # No record is longer than the file: a flipped length must not allocate past it.
    size = max(os.fstat(stream.fileno()).st_size, 1 << 10)
    reader = StreamReader(
        stream, emit_chunks=True, validate_crcs=True, record_size_limit=min(size, 1 << 30)
    )
    try:
        for record in reader.records:
            if isinstance(record, Chunk):
                _read_chunk(record, scan)
            elif isinstance(record, Header):
                scan.header = record
            elif isinstance(record, Schema):
                scan.schemas[record.id] = record
            elif isinstance(record, Channel):
                scan.add_channel(record)
            elif isinstance(record, Message):
                if not scan.keep.get(record.channel_id, True):
                    scan.skipped += 1
                    scan.skipped_last_time = max(scan.skipped_last_time, record.log_time)
                else:
                    scan.messages.append(
                        (
                            record.channel_id,
                            record.sequence,
                            record.log_time,
                            record.publish_time,
                            bytes(record.data),
                        )
                    )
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
    except MemoryError:
        # mcap reads a record's string or byte field by its length prefix before checking
        # it against the file: a damaged prefix asks for gigabytes. The log is cut there.
        scan.cut = "unreadable record: a length field larger than the file"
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
        except (json.JSONDecodeError, RecursionError):
            pids = {}
        if not isinstance(pids, dict):  # damaged metadata: no process ids, not a crash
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
    for channel_id, sequence, log_time, publish_time, data in scan.messages:
        topic = topic_of.get(channel_id)
        if topic is None:
            raise LogError(f"{path}: a message on unknown channel id {channel_id}")
        if period_ns is not None:
            tick = log_time // period_ns
        else:
            # Without the period (cut before Meta) the tick is in the payload itself.
            tick = int(decode_json(data, topic).get("tick", 0))
        records.append(
            Record(tick=tick, topic=topic, sequence=sequence, publish_time=publish_time, data=data)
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
