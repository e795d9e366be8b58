"""bagio: write-then-read of rosbag2 MCAP bags, checked with two independent readers.

Payloads are real CDR from rclpy's serializer; the bags are read back by bagio
(mcap-ros2-support), by rosbags (``rosbag2.Reader`` and ``AnyReader``) and by the raw mcap
reader, and the message definitions are checked field by field against rosbags' own Jazzy
typestore.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
from geometry_msgs.msg import PointStamped, Vector3Stamped
from mcap.reader import make_reader
from mcap_ros2._dynamic import generate_dynamic
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Nodetype, QosDurability, QosHistory, QosReliability
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

import quad_bag
from quad_msgs_py import topics
from quad_msgs_py.cdr import leading_stamp_ns

LATCHED = quad_bag.offered_qos(history="unknown", depth=0, durability="transient_local")
STREAM = quad_bag.offered_qos(history="unknown", depth=0)


def _odom(i: int) -> bytes:
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = i // 10, (i % 10) * 100_000_000
    msg.header.frame_id = "world"
    msg.child_frame_id = "base_link"
    msg.pose.pose.position.x = 0.5 * i
    msg.twist.twist.angular.z = -0.25 * i
    return serialize_message(msg)


def _clock(i: int) -> bytes:
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = i // 10, (i % 10) * 100_000_000
    return serialize_message(msg)


def _markers() -> bytes:
    marker = Marker(ns="obstacles", id=3, type=Marker.SPHERE)
    marker.header.frame_id = "world"
    marker.pose.position.x = 3.0
    marker.scale.x = marker.scale.y = marker.scale.z = 2.0
    return serialize_message(MarkerArray(markers=[marker]))


def _write_sample(bag_dir: Path, n: int = 20) -> dict[str, list[bytes]]:
    """A bag with a stream, a clock, an event topic and a latched topic; returns payloads."""
    written: dict[str, list[bytes]] = {topics.STATE: [], topics.CLOCK: [], topics.STATUS: []}
    written[topics.MARKERS] = [_markers()]
    with quad_bag.BagWriter(bag_dir, chunk_size_bytes=2048) as bag:
        bag.add_topic(topics.MARKERS, "visualization_msgs/msg/MarkerArray", offered_qos=[LATCHED])
        bag.add_topic(topics.STATE, "nav_msgs/msg/Odometry", offered_qos=[STREAM])
        bag.add_topic(topics.CLOCK, "rosgraph_msgs/msg/Clock", offered_qos=[STREAM])
        bag.add_topic(topics.STATUS, "std_msgs/msg/String", offered_qos=[STREAM, STREAM])
        bag.write(topics.MARKERS, written[topics.MARKERS][0], 0)
        for i in range(n):
            t_ns = i * 100_000_000
            written[topics.CLOCK].append(_clock(i))
            bag.write(topics.CLOCK, written[topics.CLOCK][-1], t_ns, t_ns)
            written[topics.STATE].append(_odom(i))
            bag.write(topics.STATE, written[topics.STATE][-1], t_ns + 1, t_ns)
            if i % 5 == 0:
                written[topics.STATUS].append(serialize_message(String(data=f'{{"i": {i}}}')))
                bag.write(topics.STATUS, written[topics.STATUS][-1], t_ns + 2)
    return written


def test_write_then_read_with_bagio_rosbags_and_mcap(tmp_path: Path) -> None:
    bag_dir = tmp_path / "run"
    written = _write_sample(bag_dir)
    counts = {name: len(payloads) for name, payloads in written.items()}

    info = quad_bag.bag_info(bag_dir)
    assert not info.partial and info.has_metadata_yaml
    assert info.counts == counts
    assert info.types[topics.STATE] == "nav_msgs/msg/Odometry"
    assert info.message_count == sum(counts.values())
    assert (info.start_time_ns, info.end_time_ns) == (0, 19 * 100_000_000 + 1)
    assert info.topic(topics.MARKERS).offered_qos == (LATCHED,)
    assert info.topic(topics.STATE).type_hash.startswith("RIHS01_")

    # bagio raw: identical bytes, log-time order, header stamps as publish time.
    raw = list(quad_bag.read_bag_raw(bag_dir))
    assert [m.log_time_ns for m in raw] == sorted(m.log_time_ns for m in raw)
    for name, payloads in written.items():
        assert [m.data for m in raw if m.topic == name] == payloads
    state_pub = [m.publish_time_ns for m in raw if m.topic == topics.STATE]
    assert state_pub == [i * 100_000_000 for i in range(20)]

    # bagio decoded (mcap-ros2-support): field values.
    decoded = [m for m in quad_bag.read_bag(bag_dir, [topics.STATE])]
    assert [m.msg.pose.pose.position.x for m in decoded] == [0.5 * i for i in range(20)]
    assert decoded[7].msg.header.stamp.nanosec == 700_000_000
    assert decoded[7].msgtype == "nav_msgs/msg/Odometry"
    # decode=: every message of every topic, in the same order; only the named ones decoded
    some = list(quad_bag.read_bag(bag_dir, decode=[topics.STATE]))
    assert [(m.topic, m.log_time_ns) for m in some] == [(m.topic, m.log_time_ns) for m in raw]
    assert all((m.msg is None) == (m.topic != topics.STATE) for m in some)
    assert [m.msg.pose.pose.position.x for m in some if m.msg is not None] == [
        0.5 * i for i in range(20)
    ]

    # rosbags, rosbag2 reader: metadata, counts, bytes.
    with Reader(bag_dir) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        assert reader.ros_distro == "jazzy" and reader.message_count == sum(counts.values())
        got = {name: [] for name in written}
        for conn, _, data in reader.messages():
            got[conn.topic].append(bytes(data))
        assert got == written
    # rosbags, AnyReader: types built from the definitions stored in the bag.
    with AnyReader([bag_dir]) as reader:
        markers = [
            reader.deserialize(data, conn.msgtype)
            for conn, _, data in reader.messages()
            if conn.topic == topics.MARKERS
        ]
    assert markers[0].markers[0].ns == "obstacles" and markers[0].markers[0].scale.z == 2.0

    # The MCAP file itself: ros2 profile, ros2msg schemas, cdr channels, rosbag2 record.
    with info.mcap_path.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        status = next(c for c in summary.channels.values() if c.topic == topics.STATUS)
        assert len(quad_bag.parse_qos_profiles(status.metadata["offered_qos_profiles"])) == 2
        records = {m.name: m.metadata for m in reader.iter_metadata()}
    embedded = yaml.safe_load(records["rosbag2"]["serialized_metadata"])
    assert embedded["version"] == 9 and embedded["message_count"] == info.message_count


def test_metadata_yaml_is_rosbag2_v9_as_jazzy_writes_it(tmp_path: Path) -> None:
    bag_dir = tmp_path / "run"
    _write_sample(bag_dir, n=3)
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert list(meta) == [
        "version",
        "storage_identifier",
        "duration",
        "starting_time",
        "message_count",
        "topics_with_message_count",
        "compression_format",
        "compression_mode",
        "relative_file_paths",
        "files",
        "custom_data",
        "ros_distro",
    ]
    assert (meta["version"], meta["storage_identifier"], meta["ros_distro"]) == (9, "mcap", "jazzy")
    assert meta["relative_file_paths"] == ["run_0.mcap"]
    assert meta["files"][0]["message_count"] == meta["message_count"] == 3 + 3 + 1 + 1
    markers = meta["topics_with_message_count"][0]
    assert markers["message_count"] == 1
    profile = markers["topic_metadata"]["offered_qos_profiles"][0]
    # v9: a YAML list of mappings with rmw policy names (v8 had a string of integers).
    assert profile["durability"] == "transient_local" and profile["history"] == "unknown"
    assert profile["deadline"] == {"sec": 9223372036, "nsec": 854775807}


@pytest.mark.parametrize("msgtype", sorted(set(topics.TOPIC_TYPES.values())))
def test_definitions_are_complete_and_match_rosbags_typestore(msgtype: str) -> None:
    text = quad_bag.message_definition(msgtype)
    ours = get_types_from_msg(text, msgtype)
    store = get_typestore(Stores.ROS2_JAZZY)
    assert msgtype in ours
    for name, fields in ours.items():  # every nested type present, field by field equal
        assert fields == store.fielddefs[name], name
    generate_dynamic(msgtype, text)  # mcap-ros2-support parses it too
    # The rosbag2 concatenation format: 80 '=' then "MSG: pkg/Type".
    if msgtype != "std_msgs/msg/String":
        assert "\n" + "=" * 80 + "\nMSG: " in text


def _installed_msg_files() -> list[Path]:
    return sorted(Path(sys.prefix).glob("share/*/msg/*.msg"))


def test_definitions_and_hashes_are_the_installed_files_byte_for_byte() -> None:
    """Every installed message type: each block of the definition is its .msg file as is, the
    blocks are the type's nested types (rosbags' Jazzy store), the hash is the .json's."""
    files = _installed_msg_files()
    assert len(files) > 100  # the ROS wheels' share/ is there: the check is not vacuous
    store = get_typestore(Stores.ROS2_JAZZY)
    for file in files:
        msgtype = f"{file.parts[-3]}/msg/{file.stem}"
        text = quad_bag.message_definition(msgtype)
        root, *blocks = text.split("\n" + "=" * 80 + "\n")
        assert root == file.read_text(encoding="utf-8"), msgtype
        nested = set()
        for block in blocks:
            header, body = block.split("\n", 1)
            pkg, name = header.removeprefix("MSG: ").split("/")
            assert body == (file.parents[2] / pkg / "msg" / f"{name}.msg").read_text(), header
            nested.add(f"{pkg}/msg/{name}")
        if msgtype in store.fielddefs:
            assert nested == _nested_in_store(store, msgtype), msgtype
        description = json.loads(file.with_suffix(".json").read_text(encoding="utf-8"))
        (expected,) = [
            h["hash_string"] for h in description["type_hashes"] if h["type_name"] == msgtype
        ]
        assert quad_bag.type_description_hash(msgtype) == expected, msgtype


def _nested_in_store(store: Any, msgtype: str) -> set[str]:
    out: set[str] = set()
    todo = [msgtype]
    while todo:
        for _, desc in store.fielddefs[todo.pop()][1]:
            kind, arg = desc[1][0] if desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE) else desc
            if kind == Nodetype.NAME and arg not in out:
                out.add(arg)
                todo.append(arg)
    return out


def test_header_stamp_detection() -> None:
    assert quad_bag.definition_has_leading_stamp(
        quad_bag.message_definition("nav_msgs/msg/Odometry"), "nav_msgs/msg/Odometry"
    )
    assert quad_bag.definition_has_leading_stamp(
        quad_bag.message_definition("rosgraph_msgs/msg/Clock"), "rosgraph_msgs/msg/Clock"
    )
    assert not quad_bag.definition_has_leading_stamp(
        quad_bag.message_definition("std_msgs/msg/String"), "std_msgs/msg/String"
    )
    marker_array = quad_bag.message_definition("visualization_msgs/msg/MarkerArray")
    assert not quad_bag.definition_has_leading_stamp(
        marker_array, "visualization_msgs/msg/MarkerArray"
    )
    point = PointStamped()
    point.header.stamp.sec, point.header.stamp.nanosec = 12, 345
    assert leading_stamp_ns(serialize_message(point)) == 12_000_000_345
    assert leading_stamp_ns(serialize_message(Vector3Stamped())) == 0
    assert leading_stamp_ns(b"\x00\x01") is None


def test_qos_profiles_round_trip_and_adaptation() -> None:
    profiles = (LATCHED, quad_bag.offered_qos(depth=5, reliability="best_effort"))
    assert quad_bag.parse_qos_profiles(quad_bag.qos_profiles_to_yaml(profiles)) == profiles
    assert quad_bag.parse_qos_profiles(quad_bag.qos_to_dicts(profiles)) == profiles
    # Metadata v4-v8 wrote rmw enum integers.
    v8 = (
        "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  deadline:\n    sec: 0\n"
        "    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n"
        "  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
        "  avoid_ros_namespace_conventions: false"
    )
    (old,) = quad_bag.parse_qos_profiles(v8)
    assert (old.history, old.reliability, old.durability) == (
        QosHistory.UNKNOWN,
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL,
    )
    assert quad_bag.adapt_request([LATCHED]) == ("reliable", "transient_local")
    assert quad_bag.adapt_request([LATCHED, STREAM]) == ("reliable", "volatile")
    assert quad_bag.adapt_request(profiles) == ("best_effort", "volatile")
    assert quad_bag.replay_qos([LATCHED]) == ("reliable", "transient_local", 1)
    assert quad_bag.replay_qos([STREAM]) == ("reliable", "volatile", 10)
    assert quad_bag.replay_qos([quad_bag.offered_qos(depth=50)]) == ("reliable", "volatile", 50)
    with pytest.raises(quad_bag.BagError, match="offered_qos_profiles"):
        quad_bag.parse_qos_profiles([{"history": "keep_last"}])


def test_sequence_tally_counts_gaps_of_one_publisher() -> None:
    tally = quad_bag.TopicTally("std_msgs/msg/String", publishers=1)
    for seq in (4, 5, 6, 9, 10):
        tally.on_sequence(seq)
    counts = tally.counts()
    assert (counts.seq_first, counts.seq_last, counts.seq_gaps) == (4, 10, 2)
    tally.on_sequence(3)  # a second publisher's numbers: the gap count means nothing now
    assert tally.counts().seq_gaps is None
    assert quad_bag.count_mismatches({"/a": 3, "/b": 2}, {"/a": 3, "/b": 1, "/c": 1}) == {
        "/b": (2, 1),
        "/c": (0, 1),
    }


def test_torn_bag_is_partial_readable_and_recoverable(tmp_path: Path) -> None:
    """A writer killed after 12 flushed messages plus half a chunk: what a SIGKILL leaves."""
    bag_dir = tmp_path / "killed"
    bag = quad_bag.BagWriter(bag_dir, chunk_size_bytes=1 << 20)
    bag.add_topic(topics.STATE, "nav_msgs/msg/Odometry", offered_qos=[STREAM])
    bag.add_topic(topics.PLANNED_PATH, "nav_msgs/msg/Path", offered_qos=[LATCHED])
    bag.write(topics.PLANNED_PATH, serialize_message(PathMsg()), 0)
    # serialise once: rclpy leaves arbitrary bytes in CDR alignment padding, so two
    # serialisations of one message need not be byte-identical
    written = [_odom(i) for i in range(30)]
    for i in range(11):
        bag.write(topics.STATE, written[i], i * 100_000_000)
    bag.flush()
    flushed = bag.mcap_path.read_bytes()
    for i in range(11, 30):
        bag.write(topics.STATE, written[i], i * 100_000_000)
    bag.flush()
    torn = bag.mcap_path.read_bytes()
    bag.close()
    bag.mcap_path.write_bytes(torn[: len(flushed) + (len(torn) - len(flushed)) // 2])
    (bag_dir / "metadata.yaml").unlink()

    info = quad_bag.bag_info(bag_dir)
    assert info.partial and "ends inside a record" in info.partial_reason
    assert info.counts == {topics.PLANNED_PATH: 1, topics.STATE: 11}
    states = [m for m in quad_bag.read_bag(bag_dir, [topics.STATE])]
    assert [m.msg.pose.pose.position.x for m in states] == [0.5 * i for i in range(11)]

    recovered = quad_bag.recover_bag(bag_dir)
    assert recovered.partial and recovered.has_metadata_yaml
    assert recovered.counts == info.counts
    assert (bag_dir / "killed_0.mcap.partial").is_file()
    with Reader(bag_dir) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == info.counts
        payloads = [bytes(d) for c, _, d in reader.messages() if c.topic == topics.STATE]
    assert payloads == written[:11]
    assert recovered.topic(topics.PLANNED_PATH).offered_qos == (LATCHED,)
    assert quad_bag.recover_bag(bag_dir) == recovered  # idempotent


def test_writer_refuses_to_overwrite_and_unknown_topics(tmp_path: Path) -> None:
    bag_dir = tmp_path / "run"
    _write_sample(bag_dir, n=1)
    with pytest.raises(quad_bag.BagError, match="new or empty directory"):
        quad_bag.BagWriter(bag_dir)
    other = quad_bag.BagWriter(tmp_path / "other")
    with pytest.raises(quad_bag.BagError, match="registered topics"):
        other.write("/nope", b"", 0)
    other.close()
    with pytest.raises(quad_bag.BagError, match="pkg/msg/Type"):
        quad_bag.message_definition("not_a_type")
    shutil.rmtree(bag_dir)
    with pytest.raises(quad_bag.BagError, match=r"bag directory or an \.mcap file"):
        quad_bag.bag_info(bag_dir)


def test_messages_come_in_mcaps_log_time_order(tmp_path: Path) -> None:
    """read_bag_raw sorts the file order by log time (stably) instead of mcap's heap: the
    same order as ``iter_messages(log_time_order=True)``, ties across chunks included."""
    from mcap.reader import SeekingReader

    bag_dir = tmp_path / "order"
    with quad_bag.BagWriter(bag_dir, chunk_size_bytes=512) as bag:
        bag.add_topic(topics.STATUS, "std_msgs/msg/String")
        bag.add_topic(topics.CLOCK, "rosgraph_msgs/msg/Clock")
        for i in range(300):  # late and early log times, many equal ones, over many chunks
            t_ns = (i % 7) * 1000 + (i // 50) * 10
            bag.write(topics.STATUS, serialize_message(String(data=f"{i}")), t_ns)
            if i % 3 == 0:
                bag.write(topics.CLOCK, _clock(i), t_ns)
    mcap = quad_bag.find_mcap(bag_dir)
    for wanted in (None, [topics.STATUS]):
        with mcap.open("rb") as f:
            reader = SeekingReader(f)
            assert len(reader.get_summary().chunk_indexes) > 10
            expected = [
                (channel.topic, message.log_time, bytes(message.data))
                for _, channel, message in reader.iter_messages(topics=wanted, log_time_order=True)
            ]
        got = [(m.topic, m.log_time_ns, m.data) for m in quad_bag.read_bag_raw(bag_dir, wanted)]
        assert got == expected
