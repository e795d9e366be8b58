"""Reading a bag's messages, raw or decoded (partial bags yield their complete chunks)."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Schema
from mcap_ros2.decoder import DecoderFactory

from quad_bag.info import find_mcap, mcap_is_complete, stream_records
from quad_bag.layout import BagError

# --- reading ---------------------------------------------------------------------------------


__all__ = [
    "BagMessage",
    "BagRecord",
    "RawMessage",
    "RecordDecoder",
    "read_bag",
    "read_bag_raw",
    "read_bag_records",
]


class RawMessage(NamedTuple):
    """One recorded message as stored: serialized CDR bytes and both timestamps."""

    topic: str
    msgtype: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


class BagMessage(NamedTuple):
    """One recorded message, decoded by mcap-ros2-support (attributes as in the ROS message)."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any


def _selected(topics: Iterable[str] | None) -> frozenset[str] | None:
    if topics is None:
        return None
    if isinstance(topics, str):
        return frozenset({topics})
    return frozenset(topics)


def _iter_records(
    mcap: Path, wanted: frozenset[str] | None
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    complete, _ = mcap_is_complete(mcap)
    if complete:
        with mcap.open("rb") as f:
            reader = SeekingReader(f)
            summary = reader.get_summary()
            starts = [c.chunk_start_offset for c in summary.chunk_indexes] if summary else []
            if starts and starts == sorted(starts):
                # mcap's log-time order is (log time, chunk offset, place in the chunk); with
                # the chunks indexed in file order that is the file order sorted (stably) by
                # log time, without its heap of Python comparisons (a third of a read)
                ordered = list(reader.iter_messages(topics=wanted, log_time_order=False))
                ordered.sort(key=lambda item: item[2].log_time)
                yield from ordered
            else:
                yield from reader.iter_messages(topics=wanted, log_time_order=True)
        return
    # Torn file: read linearly. The recorder writes in receive order with a monotonic log
    # time, so file order is log-time order; sort anyway (stable) for other writers.
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    found: list[tuple[Schema | None, Channel, Message]] = []
    for record in stream_records(mcap, []):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                raise BagError(f"{mcap}: message on channel {record.channel_id} before its channel")
            if wanted is None or channel.topic in wanted:
                found.append((schemas.get(channel.schema_id), channel, record))
    found.sort(key=lambda item: item[2].log_time)
    yield from found


def read_bag_raw(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[RawMessage]:
    """Serialized messages in log-time order (of a partial bag: every complete chunk)."""
    for r in read_bag_records(path, topics):
        yield RawMessage(r.topic, r.msgtype, r.log_time_ns, r.publish_time_ns, r.sequence, r.data)


class BagRecord(NamedTuple):
    """One recorded message as stored, with what decoding it takes (:class:`RecordDecoder`):
    for a reader that converts some payloads by other means and decodes the rest."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes
    schema: Schema | None
    message_encoding: str
    publish_time_ns: int
    sequence: int


def read_bag_records(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[BagRecord]:
    """Messages as stored, in log-time order (of a partial bag: every complete chunk)."""
    mcap = find_mcap(Path(path))
    for schema, channel, message in _iter_records(mcap, _selected(topics)):
        yield BagRecord(
            channel.topic,
            schema.name if schema else "",
            message.log_time,
            bytes(message.data),
            schema,
            channel.message_encoding,
            message.publish_time,
            message.sequence,
        )


class RecordDecoder:
    """Decodes :class:`BagRecord` payloads as :func:`read_bag` does (mcap-ros2-support, with
    the definitions stored in the bag; one decoder per schema)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self._mcap = find_mcap(Path(path))
        self._factory = DecoderFactory()

    def __call__(self, record: BagRecord) -> Any:
        decoder = self._factory.decoder_for(record.message_encoding, record.schema)
        if decoder is None or record.schema is None:
            raise BagError(
                f"{self._mcap}: topic {record.topic}: expected a cdr channel with a ros2msg "
                f"schema, got encoding {record.message_encoding!r}"
            )
        return decoder(record.data)


def read_bag(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
    *,
    decode: Iterable[str] | None = None,
) -> Iterator[BagMessage]:
    """Decoded messages ``(topic, msgtype, log_time_ns, msg)`` in log-time order.

    Decoding uses the definitions stored in the bag (mcap-ros2-support), so it needs no ROS
    install; ``msg`` has the fields of the ROS message as attributes
    (``msg.pose.pose.position.x``, ``msg.header.stamp.sec``). With ``decode``, only those
    topics' messages are decoded; the others come with ``msg=None`` (a reader that counts
    every topic but converts a few: decoding is most of a read, 40-110 us per message in
    pure Python, and the recorder's derived ``/tf`` alone is as many messages as the states).
    """
    decoder = RecordDecoder(path)
    decoded = _selected(decode)
    for record in read_bag_records(path, topics):
        if decoded is not None and record.topic not in decoded:
            yield BagMessage(record.topic, record.msgtype, record.log_time_ns, None)
            continue
        yield BagMessage(record.topic, record.msgtype, record.log_time_ns, decoder(record))
