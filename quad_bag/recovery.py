"""Rewriting a bag whose recorder was killed into a complete one (as ``ros2 bag reindex``)."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterable, Iterator
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from quad_bag.info import BagInfo, bag_info, mcap_is_complete, stream_records
from quad_bag.layout import METADATA_FILE, PARTIAL_KEY, PARTIAL_REASON_KEY
from quad_bag.qos import parse_qos_profiles
from quad_bag.writer import BagWriter

# --- recovering --------------------------------------------------------------------------------


__all__ = [
    "recover_bag",
]


def recover_bag(path: str | os.PathLike[str]) -> BagInfo:
    """Make a partial bag complete: rewrite its readable messages into a finished MCAP file.

    The torn file is kept next to it as ``<name>.mcap.partial``; payloads, timestamps, schemas
    and channel metadata are copied unchanged; ``metadata.yaml`` gets
    ``custom_data: {quad.partial: 'true', quad.partial_reason: ...}`` so every reader can
    tell. A complete bag is returned unchanged.
    """
    info = bag_info(path)
    if not info.partial or (info.has_metadata_yaml and info.custom_data.get(PARTIAL_KEY)):
        return info
    complete, _ = mcap_is_complete(info.mcap_path)
    staging = info.path.with_name(f".{info.path.name}.recovering")
    if staging.exists():
        shutil.rmtree(staging)
    custom = dict(info.custom_data)
    custom[PARTIAL_KEY] = "true"
    custom[PARTIAL_REASON_KEY] = info.partial_reason
    writer = BagWriter(staging, mcap_name=info.mcap_path.name, custom_data=custom)
    try:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        records: Iterable[object]
        if complete:
            records = _complete_records(info.mcap_path)
        else:
            records = stream_records(info.mcap_path, [])
        for record in records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                schema = schemas.get(record.schema_id)
                if not writer.has_topic(record.topic):
                    writer.add_topic(
                        record.topic,
                        schema.name if schema else "",
                        offered_qos=parse_qos_profiles(record.metadata.get("offered_qos_profiles")),
                        msgdef=schema.data.decode("utf-8") if schema else "",
                        type_hash=record.metadata.get("topic_type_hash", ""),
                        serialization_format=record.message_encoding,
                    )
            elif isinstance(record, Message):
                channel = channels[record.channel_id]
                writer.write(
                    channel.topic,
                    bytes(record.data),
                    record.log_time,
                    record.publish_time,
                    record.sequence,
                )
            elif isinstance(record, Metadata) and record.name != "rosbag2":
                writer.add_metadata_record(record.name, dict(record.metadata))
        writer.close()
    except BaseException:
        writer.close()
        shutil.rmtree(staging, ignore_errors=True)
        raise
    info.mcap_path.rename(info.mcap_path.with_name(info.mcap_path.name + ".partial"))
    (staging / info.mcap_path.name).replace(info.mcap_path)
    (staging / METADATA_FILE).replace(info.path / METADATA_FILE)
    shutil.rmtree(staging)
    return bag_info(info.path)


def _complete_records(mcap: Path) -> Iterator[object]:
    with mcap.open("rb") as f:
        yield from StreamReader(f, skip_magic=False).records
