"""quad_bag: rosbag2 bag directories with MCAP storage; the recorder and replay nodes.

The pure modules (no rclpy): :mod:`~quad_bag.writer`, :mod:`~quad_bag.info`,
:mod:`~quad_bag.reader`, :mod:`~quad_bag.recovery`, :mod:`~quad_bag.qos`, :mod:`~quad_bag.msgdefs`,
:mod:`~quad_bag.replay` (the replay schedule). The shells: :mod:`~quad_bag.recorder_node`,
:mod:`~quad_bag.replay_node`.


A bag is what ``ros2 bag record -s mcap`` writes on Jazzy: a directory holding
``metadata.yaml`` (rosbag2 metadata version 9) and one ``<dir>_0.mcap`` file (profile
``ros2``; one schema per message type with encoding ``ros2msg`` and the full concatenated
``.msg`` text; one channel per topic with encoding ``cdr`` and the ``offered_qos_profiles`` /
``topic_type_hash`` channel metadata; a ``rosbag2`` metadata record holding the serialized
bag metadata). ``ros2 bag info/play``, rosbags, mcap-ros2-support and Foxglove open it.

The quad recorder also leaves ``recorder_summary.json`` in the directory: how many messages
it received per topic, whether it finalised the bag, and a sequence-number gap count, so
that a run can compare what was published with what was recorded (no silent loss).

A bag whose recorder was killed has an MCAP file without summary or footer and no
``metadata.yaml``; :func:`bag_info` flags it ``partial`` and :func:`read_bag` still yields
every message of every complete chunk, read linearly. :func:`recover_bag` rewrites such a
bag into a complete one (payload bytes unchanged), as ``ros2 bag reindex`` would.

Message definitions come from the ``.msg`` files installed with the message packages
(``share/<pkg>/msg``), concatenated exactly as rosbag2's ``LocalMessageDefinitionSource``
does; rosbags parses them and computes the RIHS01 type hashes, the QoS profiles and the
metadata schema are rosbags' too; mcap writes and reads the storage.
"""

from __future__ import annotations

from quad_bag.info import (
    BagInfo,
    RecorderSummary,
    TopicCounts,
    TopicInfo,
    TopicTally,
    bag_info,
    count_mismatches,
    find_mcap,
    mcap_is_complete,
    read_recorder_summary,
    stream_records,
)
from quad_bag.layout import (
    COMPRESSIONS,
    DEFAULT_CHUNK_SIZE_BYTES,
    INFINITE_NS,
    LOG_TIME_KEY,
    MCAP_MAGIC,
    METADATA_FILE,
    MSGDEF_SEPARATOR,
    PARTIAL_KEY,
    PARTIAL_REASON_KEY,
    ROS_DISTRO,
    ROSBAG2_VERSION,
    STORAGE_ID,
    SUMMARY_FILE,
    TOPICS_KEY,
    BagError,
)
from quad_bag.msgdefs import (
    definition_has_leading_stamp,
    message_definition,
    share_search_paths,
    type_description_hash,
)
from quad_bag.qos import (
    OfferedQos,
    adapt_request,
    offered_qos,
    parse_qos_profiles,
    qos_profiles_to_yaml,
    qos_to_dicts,
    replay_qos,
)
from quad_bag.reader import (
    BagMessage,
    BagRecord,
    RawMessage,
    RecordDecoder,
    read_bag,
    read_bag_raw,
    read_bag_records,
)
from quad_bag.recovery import recover_bag
from quad_bag.writer import BagWriter, write_text_atomic

__all__ = [
    "COMPRESSIONS",
    "DEFAULT_CHUNK_SIZE_BYTES",
    "INFINITE_NS",
    "LOG_TIME_KEY",
    "MCAP_MAGIC",
    "METADATA_FILE",
    "MSGDEF_SEPARATOR",
    "PARTIAL_KEY",
    "PARTIAL_REASON_KEY",
    "ROSBAG2_VERSION",
    "ROS_DISTRO",
    "STORAGE_ID",
    "SUMMARY_FILE",
    "TOPICS_KEY",
    "BagError",
    "BagInfo",
    "BagMessage",
    "BagRecord",
    "BagWriter",
    "OfferedQos",
    "RawMessage",
    "RecordDecoder",
    "RecorderSummary",
    "TopicCounts",
    "TopicInfo",
    "TopicTally",
    "adapt_request",
    "bag_info",
    "count_mismatches",
    "definition_has_leading_stamp",
    "find_mcap",
    "mcap_is_complete",
    "message_definition",
    "offered_qos",
    "parse_qos_profiles",
    "qos_profiles_to_yaml",
    "qos_to_dicts",
    "read_bag",
    "read_bag_raw",
    "read_bag_records",
    "read_recorder_summary",
    "recover_bag",
    "replay_qos",
    "share_search_paths",
    "stream_records",
    "type_description_hash",
    "write_text_atomic",
]
