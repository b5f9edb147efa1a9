"""The reader's own MCAP record parser against mcap's StreamReader: the same log, each record."""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from tests.logs.test_reader import RUN, _samples
from tlswarm.logs.format import METADATA_NAME
from tlswarm.logs.reader import open_log
from tlswarm.logs.recorder import write_log

DATA = Path(__file__).resolve().parents[1] / "data"


def _mcap_view(path: Path) -> tuple[list[tuple[str, int, int, int, bytes]], dict[str, str]]:
    """Every message as (topic, sequence, log time, publish time, data), and the metadata,
    by mcap's reader (chunks opened, CRCs checked)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages = []
    metadata: dict[str, str] = {}
    with open(path, "rb") as f:
        for record in StreamReader(f, validate_crcs=True).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                topic = channels[record.channel_id].topic
                messages.append(
                    (topic, record.sequence, record.log_time, record.publish_time, record.data)
                )
            elif isinstance(record, Metadata) and record.name == METADATA_NAME:
                metadata.update(record.metadata)
    return messages, metadata


def _logs(tmp_path: Path) -> list[Path]:
    shuffled = _samples(7, shuffle=np.random.default_rng(11))
    return [
        DATA / "golden.mcap",
        write_log(tmp_path / "chunked.mcap", RUN, _samples(9), flush_ticks=2),
        write_log(tmp_path / "shuffled.mcap", RUN, shuffled, flush_ticks=3),
    ]


def test_the_reader_sees_what_mcap_sees(tmp_path: Path) -> None:
    for path in _logs(tmp_path):
        messages, metadata = _mcap_view(path)
        log = open_log(path)
        assert log.complete and log.metadata == metadata
        period = int(metadata["period_ns"])
        # The reader's order: (tick, topic, sequence), file order on ties.
        expected = sorted(
            (
                (t // period, topic, seq, at, pub, data)
                for at, (topic, seq, t, pub, data) in enumerate(messages)
            ),
        )
        assert log.rows == tuple((k[0], k[1], k[2], k[4], k[5]) for k in expected)
        assert [(r.tick, r.topic, r.data) for r in log.records] == [
            (k[0], k[1], k[5]) for k in expected
        ]
        counts: dict[str, int] = {}
        for topic, *_ in messages:
            counts[topic] = counts.get(topic, 0) + 1
        assert {t: c.count for t, c in log.channels.items() if c.count} == counts


def test_a_filter_keeps_exactly_the_topics_it_accepts(tmp_path: Path) -> None:
    path = _logs(tmp_path)[1]
    whole = open_log(path)
    wanted = {t for t in whole.channels if t.endswith("/status") or t.endswith("/clock")}
    some = open_log(path, topics=wanted.__contains__)
    assert some.rows == tuple(row for row in whole.rows if row[1] in wanted)
    assert set(some.channels) == set(whole.channels)


def test_the_data_section_crc_is_checked_when_written(tmp_path: Path) -> None:
    path = _logs(tmp_path)[1]
    data = bytearray(path.read_bytes())
    # DATA_END (0x0F, length 4) ends the data section; the recorder leaves its CRC 0.
    at = data.rindex(bytes([0x0F, 4, 0, 0, 0, 0, 0, 0, 0]))
    assert data[at + 9 : at + 13] == bytes(4)
    crc = zlib.crc32(bytes(data[:at]))
    good, bad = tmp_path / "good.mcap", tmp_path / "bad.mcap"
    data[at + 9 : at + 13] = crc.to_bytes(4, "little")
    good.write_bytes(bytes(data))
    data[at + 9 : at + 13] = (crc ^ 1).to_bytes(4, "little")
    bad.write_bytes(bytes(data))
    assert open_log(good).complete
    log = open_log(bad, warn=False)
    assert not log.complete and log.warning is not None and "data section CRC" in log.warning


def test_a_damaged_chunk_crc_cuts_the_log(tmp_path: Path) -> None:
    path = _logs(tmp_path)[1]
    data = bytearray(path.read_bytes())
    at = 8  # past the magic: walk the records to the first chunk (opcode 6)
    while data[at] != 0x06:
        at += 9 + int.from_bytes(data[at + 1 : at + 9], "little")
    at += 9 + 24  # its uncompressed CRC, after the record head and three u64 fields
    data[at] ^= 0x40
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = open_log(bad, warn=False)
    assert not log.complete and log.warning is not None and "chunk CRC" in log.warning
