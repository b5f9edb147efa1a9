"""Reading tlswarm MCAP logs, complete or cut short by a crash, into messages in tick order."""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import struct
import warnings
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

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


#: One logged message as the reader holds it: (tick, topic, sequence, publish time, data).
Row = tuple[int, str, int, int, bytes]


@dataclasses.dataclass(frozen=True, kw_only=True)
class RunLog:
    """A tlswarm log: its metadata, channels, and messages in (tick, topic, sequence) order."""

    path: Path
    metadata: dict[str, str]
    channels: dict[str, ChannelInfo]
    rows: tuple[Row, ...]  # the messages as plain tuples, in order (``records`` as objects)
    complete: bool
    warning: str | None
    # Of the messages a ``topics`` filter left out: how many, and the latest tick among them
    # (None: none left out), so that ``ticks`` and ``message_count`` describe the file.
    skipped: int = 0
    skipped_last_tick: int | None = None

    @functools.cached_property
    def records(self) -> tuple[Record, ...]:
        """The messages as ``Record`` values, made on first use: a tuple costs a tenth of a
        record, and `info` or a robot's replay read the rows alone."""
        return tuple(
            Record(tick=tick, topic=topic, sequence=sequence, publish_time=publish, data=data)
            for tick, topic, sequence, publish, data in self.rows
        )

    @property
    def message_count(self) -> int:
        """The messages in the file, those a ``topics`` filter left out included."""
        return len(self.rows) + self.skipped

    @functools.cached_property
    def _by_topic(self) -> dict[str, tuple[Row, ...]]:
        grouped: dict[str, list[Row]] = {}
        for row in self.rows:
            grouped.setdefault(row[1], []).append(row)
        return {topic: tuple(rows) for topic, rows in grouped.items()}

    def rows_of(self, topic: str) -> tuple[Row, ...]:
        """The rows of one topic, in order (grouped once, on first use)."""
        return self._by_topic.get(topic, ())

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
        last = self.rows[-1][0] if self.rows else 0
        return last if self.skipped_last_tick is None else max(last, self.skipped_last_tick)

    @property
    def last_tick(self) -> int | None:
        return max((row[0] for row in self.rows), default=None)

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

    def decode(self, row: Row) -> Any:
        """One row's message as its wire dataclass (a LogError if it does not fit its type)."""
        tick, topic, sequence, _publish, data = row
        try:
            return decode_fast(type_for_schema(self.channels[topic].schema), data, {})
        except WireError as error:
            raise LogError(
                f"{self.path}: message #{sequence} on {topic} "
                f"(tick {tick}) does not fit its type: {error}"
            ) from None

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
        rows = self.rows
        if wanted is not None and len(wanted) == 1:
            rows = self.rows_of(next(iter(wanted)))
        for tick, topic, sequence, publish_time, data in rows:
            if wanted is not None and topic not in wanted:
                continue
            if decode == "dataclass":
                # decode_fast: the values and errors of the strict decode, at a fraction of
                # its cost on the codec's own output.
                try:
                    value = decode_fast(types[topic], data, memo)
                except WireError as error:
                    raise LogError(
                        f"{self.path}: message #{sequence} on {topic} "
                        f"(tick {tick}) does not fit its type: {error}"
                    ) from None
            else:
                value = decode_json(data, f"{topic} #{sequence}")
            yield LoggedMessage(
                tick=tick, topic=topic, sequence=sequence, publish_time=publish_time, message=value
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
    still listed, with the count of its messages in the file): a robot's replay reads only what
    that robot heard, `info` only the statuses and events. ``ticks`` and ``message_count``
    still describe the whole file. A file over ``max_bytes`` is refused before it is read.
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

    channels, rows = _collect(path, scan, period_ns)
    warning = None
    if not scan.complete:
        last = rows[-1][0] if rows else None
        if scan.skipped_last_time >= 0 and period_ns is not None:
            last = max(-1 if last is None else last, scan.skipped_last_time // period_ns)
        survived = "no tick survived" if last is None else f"ticks 0-{last} survived"
        warning = (
            f"{path}: log cut short (the recorder did not finish it: {scan.cut}); "
            f"read {len(rows) + scan.skipped} messages, {survived}"
        )
        if warn:
            warnings.warn(warning, CutLogWarning, stacklevel=2)
    skipped_last_tick = None
    if scan.skipped and period_ns is not None and scan.skipped_last_time >= 0:
        skipped_last_tick = scan.skipped_last_time // period_ns
    return RunLog(
        path=path,
        metadata=metadata,
        channels=channels,
        rows=rows,
        complete=scan.complete,
        warning=warning,
        skipped=scan.skipped,
        skipped_last_tick=skipped_last_tick,
    )


# --- the MCAP records, parsed from the file's bytes ------------------------------------------
# The format (mcap.dev/spec): magic, then records of (opcode u8, length u64, fields), all
# little-endian; strings and byte arrays carry a u32 length (a chunk's records a u64). A log is
# read in one pass, as mcap's StreamReader would, but only the records a tlswarm log needs are
# parsed: header, schemas, channels, messages (in chunks, zstd or plain), metadata, data end and
# footer. The indexes and statistics of the summary are skipped by their length: parsing them
# with mcap's reader was most of `tlswarm info`'s read time, for nothing it prints.


class _Damaged(Exception):
    """A record that cannot be read: the log is cut there (what is before it is intact)."""


class _Short(Exception):
    """The file ends inside a record."""


# The parsed records are NamedTuples, not frozen dataclasses: as immutable, and a tenth of
# the class-creation time at import (a dataclass compiles its generated methods then, about
# 1 ms a class), which `tlswarm replay RUN --robot ID` and `tlswarm info` pay at every start.


class _Header(NamedTuple):
    profile: str
    library: str


class _Schema(NamedTuple):
    id: int
    name: str
    encoding: str


class _Channel(NamedTuple):
    id: int
    schema_id: int
    topic: str
    message_encoding: str


_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_CHUNK_HEAD = struct.Struct("<QQQI")  # start time, end time, uncompressed size, CRC
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_METADATA, _OP_DATA_END = 0x0C, 0x0F


class _Fields:
    """A cursor over one record's bytes; reading past the record is damage."""

    __slots__ = ("at", "data", "end")

    def __init__(self, data: bytes | memoryview, at: int, end: int) -> None:
        self.data, self.at, self.end = data, at, end

    def _take(self, size: int) -> int:
        at = self.at
        if at + size > self.end:
            raise _Damaged("a field runs past the end of its record")
        self.at = at + size
        return at

    def u16(self) -> int:
        value: int = _U16.unpack_from(self.data, self._take(2))[0]
        return value

    def u32(self) -> int:
        value: int = _U32.unpack_from(self.data, self._take(4))[0]
        return value

    def u64(self) -> int:
        value: int = _U64.unpack_from(self.data, self._take(8))[0]
        return value

    def raw(self, size: int) -> bytes | memoryview:
        at = self._take(size)
        return self.data[at : at + size]

    def text(self) -> str:
        return bytes(self.raw(self.u32())).decode("utf-8")  # UnicodeDecodeError: damage

    def blob(self) -> None:
        self.raw(self.u32())

    def mapping(self) -> dict[str, str]:
        size = self.u32()
        inner = _Fields(self.data, self._take(size), self.at)
        out = {}
        while inner.at < inner.end:
            key = inner.text()
            out[key] = inner.text()
        return out


def _schema(fields: _Fields) -> _Schema:
    schema_id = fields.u16()
    name = fields.text()
    encoding = fields.text()
    fields.blob()  # the JSON schema itself: the wire types are ours, named by ``name``
    return _Schema(id=schema_id, name=name, encoding=encoding)


def _channel(fields: _Fields) -> _Channel:
    channel_id = fields.u16()
    schema_id = fields.u16()
    topic = fields.text()
    encoding = fields.text()
    fields.mapping()
    return _Channel(id=channel_id, schema_id=schema_id, topic=topic, message_encoding=encoding)


@dataclasses.dataclass
class _Scan:
    header: _Header | None = None
    schemas: dict[int, _Schema] = dataclasses.field(default_factory=dict)
    channels: dict[int, _Channel] = dataclasses.field(default_factory=dict)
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
    skipped_by: dict[int, int] = dataclasses.field(default_factory=dict)  # channel id -> count

    def add_channel(self, channel: _Channel) -> None:
        self.channels[channel.id] = channel
        self.keep[channel.id] = self.wanted is None or self.wanted(channel.topic)


# The recorder's chunks are a few MB at most (flushed every 5 ticks); a bigger claim is damage.
_MAX_CHUNK_BYTES = 256 << 20


def _read_chunk(fields: _Fields, scan: _Scan) -> None:
    """The records of one chunk, parsed straight from the decompressed bytes.

    A message costs one struct unpack, and messages of topics not wanted are skipped unread.
    A damaged chunk raises before anything of it is kept.
    """
    _start, _end, uncompressed_size, uncompressed_crc = _CHUNK_HEAD.unpack_from(
        fields.data, fields._take(_CHUNK_HEAD.size)
    )
    compression = fields.text()
    packed = fields.raw(fields.u64())
    if uncompressed_size > _MAX_CHUNK_BYTES:
        # a damaged header must not make us allocate gigabytes before its CRC is checked
        raise _Damaged(f"chunk claims {uncompressed_size} bytes uncompressed")
    if compression == "zstd":
        import zstandard

        data = zstandard.ZstdDecompressor().decompress(packed, max_output_size=uncompressed_size)
    elif compression == "":
        data = bytes(packed)
    else:
        raise _Damaged(f"unsupported chunk compression {compression!r}")
    if len(data) != uncompressed_size:
        raise _Damaged("chunk size does not match its header")
    if uncompressed_crc != 0 and zlib.crc32(data) != uncompressed_crc:
        raise _Damaged("chunk CRC mismatch")
    view = memoryview(data)
    end = len(data)
    at = 0
    messages: list[tuple[int, int, int, int, bytes]] = []
    schemas: list[_Schema] = []
    channels: list[_Channel] = []
    keep = scan.keep
    skipped_by = scan.skipped_by
    skipped, last = 0, -1
    head, unpack_message = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    while at < end:
        if at + 9 > end:
            raise _Damaged("a record head runs past the end of its chunk")
        opcode, length = head(data, at)
        start = at + 9
        at = start + length
        if at > end:
            raise _Damaged("a record runs past the end of its chunk")
        if opcode == _OP_MESSAGE:
            if length < _MESSAGE_HEAD.size:
                raise _Damaged("a message record shorter than its header")
            channel_id, sequence, log_time, publish_time = unpack_message(data, start)
            if keep.get(channel_id, True):
                messages.append(
                    (channel_id, sequence, log_time, publish_time, bytes(view[start + 22 : at]))
                )
            else:
                skipped += 1
                skipped_by[channel_id] = skipped_by.get(channel_id, 0) + 1
                if log_time > last:
                    last = log_time
        elif opcode == _OP_CHANNEL:
            channels.append(_channel(_Fields(view, start, at)))
        elif opcode == _OP_SCHEMA:
            schemas.append(_schema(_Fields(view, start, at)))
    for schema in schemas:
        scan.schemas[schema.id] = schema
    for channel in channels:
        scan.add_channel(channel)
    if scan.wanted is not None:
        # A channel first seen later in this chunk than its first message: decide it now.
        kept = [m for m in messages if scan.keep.get(m[0], True)]
        for m in messages:
            if not scan.keep.get(m[0], True):
                skipped += 1
                skipped_by[m[0]] = skipped_by.get(m[0], 0) + 1
                last = max(last, m[2])
        messages = kept
    scan.messages.extend(messages)
    scan.skipped += skipped
    scan.skipped_last_time = max(scan.skipped_last_time, last)


def _scan(path: Path, stream: Any, topics: Callable[[str], bool] | None = None) -> _Scan:
    """One pass over the records (as mcap's StreamReader does), stopping at a cut."""
    scan = _Scan(wanted=topics)
    data = stream.read()  # the size was checked against the limit before
    try:
        _records(data, scan)
    except _Short:
        scan.cut = "file ends mid-record"
    except (_Damaged, struct.error, ValueError, UnicodeDecodeError) as error:
        # A half-written chunk fails its CRC or decompression; all before it is intact.
        text = str(error).splitlines()[0] if str(error) else type(error).__name__
        scan.cut = f"unreadable record: {text}"
    except MemoryError:
        scan.cut = "unreadable record: a length field larger than the file"
    except Exception as error:  # zstandard.ZstdError and friends: still a cut, not a crash
        scan.cut = f"unreadable record: {type(error).__name__}"
    if scan.header is None and not scan.cut:
        scan.cut = "no header"
    return scan


def _records(data: bytes, scan: _Scan) -> None:
    """Every top-level record of the file into ``scan``, up to the footer and closing magic."""
    if data[: len(MCAP_MAGIC)] != MCAP_MAGIC:
        raise _Damaged("not the MCAP magic bytes")
    view = memoryview(data)
    size = len(data)
    at = len(MCAP_MAGIC)
    head = _RECORD_HEAD.unpack_from
    while True:
        if at + 9 > size:
            raise _Short
        opcode, length = head(data, at)
        start = at + 9
        end = start + length
        if length > size:  # no record is longer than the file: a flipped length
            raise _Damaged(f"a record (opcode {opcode}) claims {length} bytes")
        if end > size:
            raise _Short
        fields = _Fields(view, start, end)
        if opcode == _OP_CHUNK:
            _read_chunk(fields, scan)
        elif opcode == _OP_MESSAGE:
            if length < _MESSAGE_HEAD.size:
                raise _Damaged("a message record shorter than its header")
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, start)
            if not scan.keep.get(channel_id, True):
                scan.skipped += 1
                scan.skipped_by[channel_id] = scan.skipped_by.get(channel_id, 0) + 1
                scan.skipped_last_time = max(scan.skipped_last_time, log_time)
            else:
                message = bytes(view[start + _MESSAGE_HEAD.size : end])
                scan.messages.append((channel_id, sequence, log_time, publish_time, message))
        elif opcode == _OP_CHANNEL:
            scan.add_channel(_channel(fields))
        elif opcode == _OP_SCHEMA:
            schema = _schema(fields)
            scan.schemas[schema.id] = schema
        elif opcode == _OP_HEADER:
            profile = fields.text()
            scan.header = _Header(profile=profile, library=fields.text())
        elif opcode == _OP_METADATA:
            name = fields.text()
            metadata = fields.mapping()
            if name == METADATA_NAME:
                scan.meta_records.append(metadata)
        elif opcode == _OP_DATA_END:
            crc = fields.u32()
            # The CRC of every byte before this record, the magic included (0: not computed).
            if crc != 0 and zlib.crc32(view[:at]) != crc:
                raise _Damaged("data section CRC mismatch")
        elif opcode == _OP_FOOTER:
            # Every record is intact; the file is the one the writer finished only if the
            # closing magic bytes follow.
            if view[end : end + len(MCAP_MAGIC)] == MCAP_MAGIC:
                scan.complete = True
            elif MCAP_MAGIC.startswith(bytes(view[end:])):
                scan.cut = "file ends inside the closing magic bytes"
            else:
                raise _Damaged("the footer is not followed by the MCAP magic bytes")
            return
        at = end


def _collect(
    path: Path, scan: _Scan, period_ns: int | None
) -> tuple[dict[str, ChannelInfo], tuple[Row, ...]]:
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

    # Sorted as (tick, topic, sequence, position in the file): the position keeps the sort
    # stable where a damaged log repeats a sequence number, as sorting by key alone would.
    keyed = []
    for at, (channel_id, sequence, log_time, publish_time, data) in enumerate(scan.messages):
        topic = topic_of.get(channel_id)
        if topic is None:
            raise LogError(f"{path}: a message on unknown channel id {channel_id}")
        if period_ns is not None:
            tick = log_time // period_ns
        else:
            # Without the period (cut before Meta) the tick is in the payload itself.
            tick = int(decode_json(data, topic).get("tick", 0))
        keyed.append((tick, topic, sequence, at, publish_time, data))
    keyed.sort()
    rows: tuple[Row, ...] = tuple((k[0], k[1], k[2], k[4], k[5]) for k in keyed)
    counts: dict[str, int] = {}
    for row in rows:
        counts[row[1]] = counts.get(row[1], 0) + 1
    for channel_id, left_out in scan.skipped_by.items():
        topic = topic_of.get(channel_id)
        if topic is not None:
            counts[topic] = counts.get(topic, 0) + left_out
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
    return channels, rows
