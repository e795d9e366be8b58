"""``quad replay BAG --foxglove``: the relay of a replay, with the bag's own definitions.

The channels advertise the ``ros2msg`` text each topic's MCAP schema holds (what the graph
that recorded it had installed), not this machine's: a bag from another install still
decodes as it was written. A bag without ``/tf`` (recorded before the recorder derived it)
gets it derived from its states, as the live bridge does.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from mcap.reader import SeekingReader
from mcap.records import Channel, Schema
from rosbags.interfaces import QosDurability

from quad_bag.foxglove_ws import FoxgloveRelay, RelayTopic
from quad_bag.info import BagInfo, TopicInfo, mcap_is_complete, stream_records
from quad_bag.msgdefs import message_definition
from quad_bag.qos import OfferedQos
from quad_bag.relay import parse_address

__all__ = ["bag_definitions", "start_relay"]


def bag_definitions(info: BagInfo) -> dict[str, str]:
    """topic -> the ``ros2msg`` definition its schema holds in the bag's MCAP file."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    if mcap_is_complete(info.mcap_path)[0]:
        with info.mcap_path.open("rb") as f:
            summary = SeekingReader(f).get_summary()
        if summary is not None:
            schemas, channels = dict(summary.schemas), dict(summary.channels)
    else:  # a torn bag: its schemas and channels are among the records
        for record in stream_records(info.mcap_path, []):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
    return {
        ch.topic: schemas[ch.schema_id].data.decode("utf-8")
        for ch in channels.values()
        if ch.schema_id in schemas and schemas[ch.schema_id].encoding == "ros2msg"
    }


def _latched(offers: Sequence[OfferedQos]) -> bool:
    return bool(offers) and all(o.durability == QosDurability.TRANSIENT_LOCAL for o in offers)


def start_relay(
    address: str,
    info: BagInfo,
    chosen: Sequence[TopicInfo],
    *,
    log: Callable[[str], None] = print,
) -> FoxgloveRelay:
    """A running relay advertising ``chosen`` (their definitions from the bag)."""
    definitions = bag_definitions(info)
    relay_topics = [
        RelayTopic(
            t.name,
            t.msgtype,
            definitions.get(t.name) or message_definition(t.msgtype),
            _latched(t.offered_qos),
        )
        for t in chosen
        if t.serialization_format == "cdr"
    ]
    return FoxgloveRelay(
        parse_address(address),
        relay_topics,
        derive_tf=True,
        name=f"quad replay {info.path.name}",
        log=log,
    )
