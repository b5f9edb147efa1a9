"""Reproducible .rrd files: rerun's time-based ids and random store ids replaced by ranks.

rerun stamps every row and chunk with a TUID (wall-clock nanoseconds and a random counter) and
names the default blueprint with a random UUID, so two exports of one log differ in every chunk
(and, compressed, in most bytes). The export writes its file without rerun's footer (a manifest
of byte offsets and ids) and this module rewrites it in place:

- every row id becomes its rank among the file's row ids (their order is the order of the
  logging calls, which the log decides), as a TUID ``(ROW_BASE + rank, rank)``;
- the chunks of each store are put in the order of their first row and numbered so, as chunk
  ids ``(CHUNK_BASE + k, k)`` (rerun's batcher may flush entities in hash-map order);
- a store id that is not the recording's (the blueprint's random UUID) becomes a UUID derived
  from the recording id.

The RRD framing (rerun 0.46): "RRF2", the writer's version (4 bytes), options (compression,
serializer, 0, 0), then messages ``kind: u64, length: u64, protobuf body``; kind 1 SetStoreInfo,
2 ArrowMsg (store id, compression, uncompressed size, encoding, payload: an LZ4 block of an
Arrow IPC stream, chunk id), 3 BlueprintActivationCommand, 0 the end (followed by the footer).
"""

from __future__ import annotations

import re
import struct
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from tlswarm.core.errors import TlswarmError

MAGIC = b"RRF2"
_HEAD = struct.Struct("<QQ")
ROW_BASE = 1 << 60  # a TUID's time in nanoseconds: far from any real clock, still positive
CHUNK_BASE = 2 << 60
_STORE_INFO, _ARROW, _ACTIVATE, _END = 1, 2, 3, 0
_LZ4 = 2  # ArrowMsg.compression
_ROW_ID = "rerun.controls.RowId"


class RrdFormatError(TlswarmError):
    """A recording this rerun wrote that is not in the layout this module rewrites."""


# --- protobuf, just enough of it -----------------------------------------------------------


def _varint(data: bytes, at: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[at]
        at += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, at


def _put_varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


Field = tuple[int, int, Any]  # number, wire type, value (int or bytes)


def _fields(data: bytes) -> list[Field]:
    out: list[Field] = []
    at = 0
    while at < len(data):
        key, at = _varint(data, at)
        number, wire = key >> 3, key & 7
        value: Any
        if wire == 0:
            value, at = _varint(data, at)
        elif wire == 1:
            value, at = data[at : at + 8], at + 8
        elif wire == 5:
            value, at = data[at : at + 4], at + 4
        elif wire == 2:
            size, at = _varint(data, at)
            value, at = data[at : at + size], at + size
        else:
            raise RrdFormatError(f"protobuf wire type {wire} in an rrd message")
        out.append((number, wire, bytes(value) if isinstance(value, bytes | bytearray) else value))
    return out


def _encode(fields: list[Field]) -> bytes:
    out = bytearray()
    for number, wire, value in fields:
        out += _put_varint(number << 3 | wire)
        if wire == 0:
            out += _put_varint(value)
        elif wire == 2:
            out += _put_varint(len(value)) + value
        else:
            out += value
    return bytes(out)


def _tuid_message(time_ns: int, inc: int) -> bytes:
    """rerun's protobuf Tuid: fixed64 time_ns = 1, fixed64 inc = 2."""
    return _encode([(1, 1, struct.pack("<Q", time_ns)), (2, 1, struct.pack("<Q", inc))])


# --- the file --------------------------------------------------------------------------------


def _messages(data: bytes) -> Iterator[tuple[int, bytes]]:
    at = 12
    while at < len(data):
        kind, size = _HEAD.unpack_from(data, at)
        at += _HEAD.size
        if kind == _END:
            return
        yield kind, data[at : at + size]
        at += size


def _raw(payload: bytes, size: int) -> bytes:
    import pyarrow as pa

    return pa.Codec("lz4_raw").decompress(payload, decompressed_size=size).to_pybytes()


def _batches(raw: bytes) -> tuple[Any, list[Any]]:
    import pyarrow as pa

    reader = pa.ipc.open_stream(pa.py_buffer(raw))
    return reader.schema, list(reader)


_UUID = re.compile(rb"[0-9a-f]{8}-[0-9a-f]{4}-4[0-9a-f]{3}-[89ab][0-9a-f]{3}-[0-9a-f]{12}")


def _payload(schema: Any, batches: list[Any]) -> tuple[bytes, int]:
    import pyarrow as pa

    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, schema) as writer:
        for batch in batches:
            writer.write_batch(batch)
    raw = sink.getvalue()
    return pa.Codec("lz4_raw").compress(raw).to_pybytes(), raw.size


def _store_name(store_id: bytes) -> str:
    """The id string of a StoreId message (kind = 1, recording_id = 2, application = 3)."""
    return next((v.decode() for n, w, v in _fields(store_id) if n == 2 and w == 2), "")


def normalise(path: Path, recording_id: str) -> None:
    """Rewrite the footer-less recording at ``path`` so it depends on its content alone."""
    import pyarrow as pa

    data = path.read_bytes()
    if data[:4] != MAGIC or data[8] != 1:  # LZ4-compressed protobuf, as rerun writes files
        raise RrdFormatError(f"{path}: not an LZ4 RRF2 recording this tlswarm can rewrite")
    infos: list[bytes] = []
    chunks: list[tuple[list[Field], bytes, list[Any]]] = []
    others: list[tuple[int, bytes]] = []
    row_ids: set[bytes] = set()
    for kind, body in _messages(data):
        if kind == _ARROW:
            fields = _fields(body)
            values = {n: v for n, _, v in fields}
            if values.get(2) != _LZ4:
                raise RrdFormatError(f"{path}: a chunk with compression {values.get(2)}")
            raw = _raw(values[5], values[3])
            schema, batches = _batches(raw)
            for batch in batches:
                row_ids.update(batch.column(_ROW_ID).to_pylist())
            chunks.append((fields, raw, batches))
        elif kind == _STORE_INFO:
            infos.append(body)
        else:
            others.append((kind, body))
    rank = {row: k for k, row in enumerate(sorted(row_ids))}

    # Store ids in the order their store infos come (the recording, then its blueprint).
    order_of: dict[str, int] = {}
    for body in infos:
        for number, wire, value in _fields(body):
            if number == 2 and wire == 2:
                for m, w, v in _fields(value):
                    if m == 2 and w == 2:
                        order_of.setdefault(_store_name(v), len(order_of))
    renamed = {
        old: old
        if old == recording_id
        else str(uuid.uuid5(uuid.NAMESPACE_URL, f"tlswarm:{recording_id}:store:{k}"))
        for old, k in order_of.items()
    }

    def store(message: bytes) -> bytes:
        fields = _fields(message)
        return _encode(
            [
                (n, w, renamed.get(v.decode(), v.decode()).encode() if n == 2 and w == 2 else v)
                for n, w, v in fields
            ]
        )

    def new_row(old: bytes) -> bytes:
        k = rank[old]
        return struct.pack(">QQ", ROW_BASE + k, k)

    # Store ids are named in the order their store infos come (recording, then blueprint).
    out = bytearray(data[:12])
    first_rows = []
    for _chunk_fields, _schema, batches in chunks:
        firsts = [rank[b.column(_ROW_ID)[0].as_py()] for b in batches if b.num_rows]
        first_rows.append(min(firsts, default=-1))
    for n, body in enumerate(infos):
        fields = _fields(body)
        fixed = []
        for number, wire, value in fields:
            if number == 1 and wire == 2:  # the store info's own row id
                value = _tuid_message(ROW_BASE - len(infos) + n, n)
            elif number == 2 and wire == 2:  # StoreInfo: its field 2 is the StoreId
                value = _encode(
                    [(m, w, store(v) if m == 2 and w == 2 else v) for m, w, v in _fields(value)]
                )
            fixed.append((number, wire, value))
        body = _encode(fixed)
        out += _HEAD.pack(_STORE_INFO, len(body)) + body

    def store_index(fields: list[Field]) -> int:
        message = next((v for n, w, v in fields if n == 1 and w == 2), b"")
        return order_of.get(_store_name(message), len(order_of))

    order = sorted(range(len(chunks)), key=lambda i: (store_index(chunks[i][0]), first_rows[i]))
    # The blueprint's views and containers are named by random UUIDs (in entity paths and in
    # the data that refers to them): each becomes one derived from its order of appearance.
    # Same length, so the Arrow buffers keep their layout.
    # They also appear as 16 raw bytes (a viewport's root container): both forms are replaced.
    uuids: dict[bytes, bytes] = {}
    for i in order:
        for found in _UUID.findall(chunks[i][1]):
            if found not in uuids:
                name = f"tlswarm:{recording_id}:uuid:{len(uuids)}"
                uuids[found] = str(uuid.uuid5(uuid.NAMESPACE_URL, name)).encode()
    binary = {uuid.UUID(o.decode()).bytes: uuid.UUID(n.decode()).bytes for o, n in uuids.items()}
    either = re.compile(b"|".join(re.escape(x) for x in [*uuids, *binary])) if uuids else None

    def rename(raw: bytes) -> bytes:
        if either is None:
            return raw
        return either.sub(lambda m: uuids.get(m.group(0)) or binary[m.group(0)], raw)

    for k, i in enumerate(order):
        fields, raw, _ = chunks[i]
        schema, batches = _batches(rename(raw))
        meta = dict(schema.metadata or {})
        if b"rerun:id" in meta:
            meta[b"rerun:id"] = f"chunk_{CHUNK_BASE + k:016X}{k:016x}".encode()
        schema = schema.with_metadata(meta)
        fixed_batches = []
        for batch in batches:
            column = batch.schema.get_field_index(_ROW_ID)
            ids = batch.column(column)
            old_ids = ids.to_pylist()
            new_ids = pa.array([new_row(r) for r in old_ids], type=ids.type)
            columns = [new_ids if j == column else c for j, c in enumerate(batch.columns)]
            stamp = batch.schema.get_field_index("log_time")
            if stamp >= 0:
                # The blueprint's wall-clock log_time: the row's rank keeps the order.
                kind = batch.column(stamp).type
                columns[stamp] = pa.array([rank[r] for r in old_ids], pa.int64()).cast(kind)
            fixed_batches.append(pa.RecordBatch.from_arrays(columns, schema=schema))
        payload, size = _payload(schema, fixed_batches)
        fixed = []
        for number, wire, value in fields:
            if number == 1 and wire == 2:
                value = store(value)
            elif number == 3 and wire == 0:
                value = size
            elif number == 5 and wire == 2:
                value = payload
            elif number == 6 and wire == 2:
                value = _tuid_message(CHUNK_BASE + k, k)
            fixed.append((number, wire, value))
        body = _encode(fixed)
        out += _HEAD.pack(_ARROW, len(body)) + body
    for kind, body in others:
        if kind == _ACTIVATE:
            body = _encode(
                [(n, w, store(v) if n == 1 and w == 2 else v) for n, w, v in _fields(body)]
            )
        out += _HEAD.pack(kind, len(body)) + body
    path.write_bytes(bytes(out))
