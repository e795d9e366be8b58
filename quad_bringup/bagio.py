"""rosbag2 bag directories with MCAP storage, without rclpy: write, inspect, read, recover.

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
does; type hashes (RIHS01) come from the ``.json`` type descriptions next to them.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import sys
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Final, NamedTuple

import yaml
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory

from quad_msgs_py.errors import QuadError

ROSBAG2_VERSION: Final = 9
ROS_DISTRO: Final = "jazzy"
STORAGE_ID: Final = "mcap"
METADATA_FILE: Final = "metadata.yaml"
SUMMARY_FILE: Final = "recorder_summary.json"
MSGDEF_SEPARATOR: Final = "=" * 80 + "\n"
#: custom_data keys the quad tools set in metadata.yaml.
PARTIAL_KEY: Final = "quad.partial"
PARTIAL_REASON_KEY: Final = "quad.partial_reason"
LOG_TIME_KEY: Final = "quad.log_time"

DEFAULT_CHUNK_SIZE_BYTES: Final = 256 * 1024
COMPRESSIONS: Final = {
    "none": CompressionType.NONE,
    "lz4": CompressionType.LZ4,
    "zstd": CompressionType.ZSTD,
}
_INFINITE_NS: Final = 2**63 - 1
_MCAP_MAGIC: Final = b"\x89MCAP0\r\n"


class BagError(QuadError):
    """A bag that cannot be written or read as asked (the message says what and where)."""


# --- QoS profiles as rosbag2 stores them ---------------------------------------------------


@dataclass(frozen=True)
class OfferedQos:
    """One publisher's offered QoS, in the vocabulary of rosbag2 metadata version 9.

    Policies are the lowercase rmw names (``keep_last``, ``reliable``, ``transient_local``,
    ``automatic``, ``unknown`` ...); durations are (sec, nsec), infinite = (9223372036,
    854775807) as rmw reports it. Fast DDS reports publishers' history as ``unknown`` with
    depth 0: rosbag2 records exactly that, and so do we.
    """

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = _INFINITE_NS
    lifespan_ns: int = _INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = _INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The mapping rosbag2 (v9) writes for one profile, keys in rosbag2's order."""
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": _sec_nsec(self.deadline_ns),
            "lifespan": _sec_nsec(self.lifespan_ns),
            "liveliness": self.liveliness,
            "liveliness_lease_duration": _sec_nsec(self.liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_dict(cls, item: Mapping[str, Any]) -> OfferedQos:
        """Parse one profile of metadata v9 (names) or v4-v8 (rmw enum integers)."""
        try:
            return cls(
                history=_policy_name("history", item["history"]),
                depth=int(item["depth"]),
                reliability=_policy_name("reliability", item["reliability"]),
                durability=_policy_name("durability", item["durability"]),
                deadline_ns=_ns(item["deadline"]),
                lifespan_ns=_ns(item["lifespan"]),
                liveliness=_policy_name("liveliness", item["liveliness"]),
                liveliness_lease_duration_ns=_ns(item["liveliness_lease_duration"]),
                avoid_ros_namespace_conventions=bool(item["avoid_ros_namespace_conventions"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise BagError(
                f"offered_qos_profiles: expected a rosbag2 QoS mapping, got {item!r}"
            ) from exc


#: rmw enum values (rmw/types.h) of metadata versions before 9.
_POLICY_VALUES: Final = {
    "history": ("system_default", "keep_last", "keep_all", "unknown"),
    "reliability": ("system_default", "reliable", "best_effort", "unknown", "best_available"),
    "durability": ("system_default", "transient_local", "volatile", "unknown", "best_available"),
    "liveliness": (
        "system_default",
        "automatic",
        "manual_by_node",
        "manual_by_topic",
        "unknown",
        "best_available",
    ),
}


def _policy_name(policy: str, value: object) -> str:
    names = _POLICY_VALUES[policy]
    if isinstance(value, bool):
        raise ValueError(f"{policy}: expected a name or an rmw enum value, got {value!r}")
    if isinstance(value, int):
        return names[value] if 0 <= value < len(names) else "unknown"
    name = str(value).lower()
    return name if name in names else "unknown"


def _sec_nsec(total_ns: int) -> dict[str, int]:
    sec, nsec = divmod(total_ns, 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _ns(value: Mapping[str, Any]) -> int:
    return int(value["sec"]) * 1_000_000_000 + int(value["nsec"])


def qos_profiles_to_yaml(profiles: Sequence[OfferedQos]) -> str:
    """The ``offered_qos_profiles`` channel-metadata string (a YAML sequence, as v9 dumps it)."""
    if not profiles:
        return ""
    return yaml.safe_dump([p.to_dict() for p in profiles], sort_keys=False).strip()


def parse_qos_profiles(value: object) -> tuple[OfferedQos, ...]:
    """Profiles from metadata.yaml (a list in v9, a YAML string before) or channel metadata."""
    if value in (None, "", []):
        return ()
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise BagError(f"offered_qos_profiles: expected YAML, got {value!r}") from exc
    if not isinstance(value, list):
        raise BagError(f"offered_qos_profiles: expected a list of profiles, got {value!r}")
    return tuple(OfferedQos.from_dict(item) for item in value)


def adapt_request(offers: Sequence[OfferedQos]) -> tuple[str, str]:
    """(reliability, durability) a recorder should request to match every offer.

    rosbag2's ``adapt_request_to_offers``: reliable only if every publisher is reliable,
    transient_local only if every publisher is (then latched samples are delivered on match);
    otherwise the weaker policy, which is compatible with all publishers.
    """
    if not offers:
        return "reliable", "volatile"
    reliable = all(p.reliability == "reliable" for p in offers)
    latched = all(p.durability == "transient_local" for p in offers)
    return ("reliable" if reliable else "best_effort"), (
        "transient_local" if latched else "volatile"
    )


def replay_qos(offers: Sequence[OfferedQos]) -> tuple[str, str, int]:
    """(reliability, durability, depth) for republishing a recorded topic.

    Reliability and durability are the recorded ones when all publishers agreed (rosbag2's
    ``adapt_offer_to_recorded_offers``), so latched topics stay latched. The depth is the
    recorded one when the middleware reported it; Fast DDS reports 0 (history unknown), and
    then a latched topic keeps 1 sample (a late joiner gets the current value, not a backlog)
    and a stream keeps 10 (rmw's default depth).
    """
    reliability, durability = adapt_request(offers)
    depths = [p.depth for p in offers if p.history == "keep_last" and p.depth > 0]
    fallback = 1 if durability == "transient_local" else 10
    depth = max(depths) if depths else fallback
    return reliability, durability, depth


# --- message definitions ---------------------------------------------------------------------

#: Field types of a .msg file, as rosbag2's MSG_FIELD_TYPE_REGEX matches them.
_FIELD_TYPE_RE: Final = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES: Final = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
    }
)
_STAMP_TYPES: Final = frozenset(
    {
        "std_msgs/Header",
        "std_msgs/msg/Header",
        "builtin_interfaces/Time",
        "builtin_interfaces/msg/Time",
    }
)


def share_search_paths() -> list[Path]:
    """Install prefixes whose ``share/<pkg>/msg`` may hold .msg files, in lookup order.

    ``AMENT_PREFIX_PATH`` (a sourced ROS install), then this interpreter's prefix (the ROS
    wheels install ``share/`` into the virtual environment).
    """
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return prefixes


def _split_type(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise BagError(f"message type: expected 'pkg/msg/Type' or 'pkg/Type', got {msgtype!r}")


def _interface_file(msgtype: str, suffix: str, search: Sequence[Path] | None) -> Path | None:
    pkg, ns, name = _split_type(msgtype)
    prefixes = list(share_search_paths() if search is None else search)
    if search is None:
        # A package imported from elsewhere: <prefix>/lib/pythonX.Y/site-packages/<pkg>.
        spec = importlib.util.find_spec(pkg)
        if spec is not None and spec.origin:
            prefixes.append(Path(spec.origin).resolve().parents[4])
    for prefix in prefixes:
        candidate = prefix / "share" / pkg / ns / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    return None


def message_definition(msgtype: str, search: Sequence[Path] | None = None) -> str:
    """Full ``ros2msg`` definition of ``msgtype`` with every nested type, as rosbag2 writes it.

    The root .msg text, then for each dependency not yet written (depth first, in sorted
    order) a line of 80 ``=``, ``MSG: pkg/Type`` and that type's text.
    """
    seen: set[str] = set()

    def expand(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message definition of {msgtype}: nesting deeper than 50 levels")
        path = _interface_file(name, ".msg", search)
        if path is None:
            raise BagError(
                f"message definition of {name}: expected share/{'/'.join(_split_type(name))}.msg "
                f"under one of {[str(p) for p in (search or share_search_paths())]}, found none"
            )
        text = path.read_text(encoding="utf-8")
        pkg = _split_type(name)[0]
        deps = set()
        for match in _FIELD_TYPE_RE.finditer(text):
            dep = match.group(1)
            if dep in _PRIMITIVES:
                continue
            deps.add(dep if "/" in dep else f"{pkg}/{dep}")
        out = text
        for dep in sorted(deps):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{MSGDEF_SEPARATOR}MSG: {dep}\n" + expand(dep, depth - 1)
        return out

    return expand(msgtype, 50)


def type_description_hash(msgtype: str, search: Sequence[Path] | None = None) -> str:
    """RIHS01 hash of ``msgtype`` from its installed type description, '' if not installed."""
    path = _interface_file(msgtype, ".json", search)
    if path is None:
        return ""
    full = "/".join(_split_type(msgtype))
    for entry in json.loads(path.read_text(encoding="utf-8")).get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""


def definition_has_leading_stamp(msgdef: str) -> bool:
    """Whether the first field of a definition is a ``std_msgs/Header`` or a ``Time``.

    Then the CDR payload starts (after the 4-byte encapsulation) with int32 sec, uint32
    nanosec, which :func:`leading_stamp_ns` reads without deserialising the message.
    """
    root = msgdef.split(MSGDEF_SEPARATOR, 1)[0]
    for raw_line in root.splitlines():
        line = raw_line.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        if "=" in line or len(words) < 2:  # a constant, not a field
            continue
        return words[0] in _STAMP_TYPES
    return False


# --- writing -------------------------------------------------------------------------------


@dataclass
class _TopicState:
    name: str
    msgtype: str
    channel_id: int
    offered_qos: tuple[OfferedQos, ...]
    type_hash: str
    serialization_format: str
    message_count: int = 0


class BagWriter:
    """Writes a rosbag2 bag directory (metadata v9, MCAP storage) from serialized messages.

    ``with BagWriter(dir) as bag: bag.add_topic(...); bag.write(...)``. Messages are buffered
    into MCAP chunks of ``chunk_size_bytes``; :meth:`flush` closes the current chunk and hands
    it to the OS (call it periodically so a crash loses at most that period). :meth:`close`
    writes the MCAP summary and footer, the ``rosbag2`` metadata record and ``metadata.yaml``.
    """

    def __init__(
        self,
        bag_dir: str | os.PathLike[str],
        *,
        chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES,
        compression: str = "zstd",
        mcap_name: str | None = None,
        custom_data: Mapping[str, str] | None = None,
        library: str = "quad bagio",
    ) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(
                f"compression: expected one of {sorted(COMPRESSIONS)}, got {compression!r}"
            )
        if chunk_size_bytes <= 0:
            raise BagError(f"chunk_size_bytes: expected > 0, got {chunk_size_bytes}")
        self.path = Path(bag_dir)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f"bag directory: expected a new or empty directory, got {self.path}")
        self.path.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.path / (mcap_name or f"{self.path.name}_0.mcap")
        self.custom_data: dict[str, str] = dict(custom_data or {})
        self._file: IO[bytes] | None = self.mcap_path.open("xb")
        self._writer = Writer(
            self._file,
            chunk_size=chunk_size_bytes,
            compression=COMPRESSIONS[compression],
        )
        self._writer.start(profile="ros2", library=library)
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _TopicState] = {}
        self._start_ns: int | None = None
        self._end_ns = 0

    # -- topics and messages

    def add_topic(
        self,
        name: str,
        msgtype: str,
        *,
        offered_qos: Sequence[OfferedQos] = (),
        msgdef: str | None = None,
        type_hash: str | None = None,
        serialization_format: str = "cdr",
    ) -> None:
        """Register a topic (MCAP schema + channel), by default with the installed definition."""
        if self._file is None:
            raise BagError(f"add_topic {name}: bag {self.path} is closed")
        if name in self._topics:
            raise BagError(f"add_topic: topic {name} is already in bag {self.path}")
        schema_id = self._schemas.get(msgtype)
        if schema_id is None:
            text = message_definition(msgtype) if msgdef is None else msgdef
            schema_id = self._writer.register_schema(msgtype, "ros2msg", text.encode("utf-8"))
            self._schemas[msgtype] = schema_id
        if type_hash is None:
            type_hash = type_description_hash(msgtype)
        channel_id = self._writer.register_channel(
            topic=name,
            message_encoding=serialization_format,
            schema_id=schema_id,
            metadata={
                "offered_qos_profiles": qos_profiles_to_yaml(offered_qos),
                "topic_type_hash": type_hash,
            },
        )
        self._topics[name] = _TopicState(
            name, msgtype, channel_id, tuple(offered_qos), type_hash, serialization_format
        )

    def has_topic(self, name: str) -> bool:
        return name in self._topics

    def set_offered_qos(self, name: str, offered_qos: Sequence[OfferedQos]) -> None:
        """Update the profiles metadata.yaml will list for a topic (publishers seen later)."""
        self._topic(name).offered_qos = tuple(offered_qos)

    def write(
        self,
        topic: str,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
    ) -> None:
        """Append one serialized message (written as is: no re-serialisation)."""
        if self._file is None:
            raise BagError(f"write {topic}: bag {self.path} is closed")
        state = self._topic(topic)
        self._writer.add_message(
            channel_id=state.channel_id,
            log_time=log_time_ns,
            data=data,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
            sequence=(state.message_count if sequence is None else sequence) % 2**32,
        )
        state.message_count += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
        self._end_ns = max(self._end_ns, log_time_ns)

    def add_metadata_record(self, name: str, data: Mapping[str, str]) -> None:
        """An MCAP metadata record (name -> string map); ``rosbag2`` is written by :meth:`close`."""
        if self._file is None:
            raise BagError(f"add_metadata_record {name}: bag {self.path} is closed")
        self._writer.add_metadata(name, dict(data))

    def flush(self) -> None:
        """Close the current chunk (if it has messages) and push all bytes to the OS."""
        if self._file is not None:
            self._writer.flush()  # type: ignore[no-untyped-call]

    # -- state

    @property
    def counts(self) -> dict[str, int]:
        return {name: t.message_count for name, t in self._topics.items()}

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self._topics.values())

    @property
    def closed(self) -> bool:
        return self._file is None

    def _topic(self, name: str) -> _TopicState:
        try:
            return self._topics[name]
        except KeyError:
            raise BagError(
                f"topic {name}: expected one of the registered topics {sorted(self._topics)}"
            ) from None

    def metadata(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` mapping, keys in the order Jazzy writes them."""
        start = self._start_ns or 0
        duration = max(0, self._end_ns - start) if self._start_ns is not None else 0
        count = self.message_count
        name = self.mcap_path.name
        return {
            "version": ROSBAG2_VERSION,
            "storage_identifier": STORAGE_ID,
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": t.serialization_format,
                        "offered_qos_profiles": [p.to_dict() for p in t.offered_qos],
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": t.message_count,
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [name],
            "files": [
                {
                    "path": name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> None:
        """Finish the MCAP file (summary, footer) and write metadata.yaml. Idempotent."""
        if self._file is None:
            return
        info = self.metadata()
        self._writer.add_metadata(
            "rosbag2", {"serialized_metadata": yaml.safe_dump(info, sort_keys=False)}
        )
        self._writer.finish()  # type: ignore[no-untyped-call]
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        self._file = None
        write_text_atomic(
            self.path / METADATA_FILE,
            yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False),
        )

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_text_atomic(path: Path, text: str) -> None:
    """Write a small file so a reader never sees it half written (temp file + rename)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


# --- inspecting ------------------------------------------------------------------------------


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    message_count: int
    offered_qos: tuple[OfferedQos, ...] = ()
    type_hash: str = ""
    serialization_format: str = "cdr"


@dataclass(frozen=True)
class TopicCounts:
    """What the recorder saw on one topic (``recorder_summary.json``)."""

    msgtype: str
    received: int
    written: int
    #: DDS publication sequence numbers seen (first, last) and the numbers missing between
    #: them; None when the topic had several publishers (their numbers interleave).
    seq_first: int | None = None
    seq_last: int | None = None
    seq_gaps: int | None = None
    publishers: int = 0


@dataclass
class TopicTally:
    """Running counts of one recorded topic, with a check of DDS publication sequence numbers.

    A single publisher numbers its samples 1, 2, 3 ...; a jump means samples the recorder
    never got (a reliable stream overran the recorder's queue); a first number above 1 means
    samples published before the recorder matched. With several publishers the numbers
    interleave and the gap count is not meaningful (reported as None).
    """

    msgtype: str
    received: int = 0
    written: int = 0
    seq_first: int | None = None
    seq_last: int | None = None
    seq_missing: int = 0
    seq_monotonic: bool = True
    publishers: int = 0

    def on_sequence(self, seq: int | None) -> None:
        if seq is None or seq <= 0:
            return
        if self.seq_first is None or self.seq_last is None:
            self.seq_first = self.seq_last = seq
            return
        if seq <= self.seq_last:
            self.seq_monotonic = False
        else:
            self.seq_missing += seq - self.seq_last - 1
        self.seq_last = max(self.seq_last, seq)

    def counts(self) -> TopicCounts:
        gaps_valid = self.seq_monotonic and self.publishers <= 1 and self.seq_first is not None
        return TopicCounts(
            msgtype=self.msgtype,
            received=self.received,
            written=self.written,
            seq_first=self.seq_first,
            seq_last=self.seq_last,
            seq_gaps=self.seq_missing if gaps_valid else None,
            publishers=self.publishers,
        )


@dataclass(frozen=True)
class RecorderSummary:
    """``recorder_summary.json``: rewritten about every second while recording, and at the end."""

    finalized: bool
    stop_reason: str
    topics: dict[str, TopicCounts]
    log_time: str = ""
    wall_start_s: float = 0.0
    wall_end_s: float = 0.0
    write_errors: int = 0
    #: per topic, the publishers the recorder's subscription has actually matched (DDS
    #: endpoint matching, which can lag the graph): the orchestrator waits on this
    matched_publishers: dict[str, int] = field(default_factory=dict)

    @property
    def received(self) -> dict[str, int]:
        return {name: t.received for name, t in self.topics.items()}

    @property
    def written(self) -> dict[str, int]:
        return {name: t.written for name, t in self.topics.items()}

    def to_json(self) -> str:
        body = {
            "finalized": self.finalized,
            "stop_reason": self.stop_reason,
            "log_time": self.log_time,
            "wall_start_s": self.wall_start_s,
            "wall_end_s": self.wall_end_s,
            "write_errors": self.write_errors,
            "matched_publishers": dict(sorted(self.matched_publishers.items())),
            "message_count": sum(t.written for t in self.topics.values()),
            "topics": {name: vars(t) for name, t in sorted(self.topics.items())},
        }
        return json.dumps(body, indent=2, sort_keys=False) + "\n"

    @classmethod
    def from_json(cls, text: str) -> RecorderSummary:
        try:
            body = json.loads(text)
            topics = {name: TopicCounts(**counts) for name, counts in body["topics"].items()}
            return cls(
                finalized=bool(body["finalized"]),
                stop_reason=str(body["stop_reason"]),
                topics=topics,
                log_time=str(body.get("log_time", "")),
                wall_start_s=float(body.get("wall_start_s", 0.0)),
                wall_end_s=float(body.get("wall_end_s", 0.0)),
                write_errors=int(body.get("write_errors", 0)),
                matched_publishers={
                    str(k): int(v) for k, v in body.get("matched_publishers", {}).items()
                },
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise BagError(f"{SUMMARY_FILE}: expected the recorder's summary JSON: {exc}") from exc


def read_recorder_summary(path: str | os.PathLike[str]) -> RecorderSummary | None:
    """The recorder's summary of a bag directory, None if the recorder never wrote one."""
    file = _bag_dir(Path(path)) / SUMMARY_FILE
    if not file.is_file():
        return None
    return RecorderSummary.from_json(file.read_text(encoding="utf-8"))


def count_mismatches(
    published: Mapping[str, int], recorded: Mapping[str, int]
) -> dict[str, tuple[int, int]]:
    """Topics whose recorded count differs from the published: topic -> (published, recorded)."""
    return {
        name: (published.get(name, 0), recorded.get(name, 0))
        for name in sorted(set(published) | set(recorded))
        if published.get(name, 0) != recorded.get(name, 0)
    }


@dataclass(frozen=True)
class BagInfo:
    """What a bag holds. ``partial`` bags come from a recorder that did not finalise."""

    path: Path
    mcap_path: Path
    topics: tuple[TopicInfo, ...]
    message_count: int
    start_time_ns: int
    end_time_ns: int
    partial: bool
    partial_reason: str = ""
    has_metadata_yaml: bool = False
    ros_distro: str = ""
    custom_data: dict[str, str] = field(default_factory=dict)
    recorder: RecorderSummary | None = None

    @property
    def duration_ns(self) -> int:
        return max(0, self.end_time_ns - self.start_time_ns)

    @property
    def counts(self) -> dict[str, int]:
        return {t.name: t.message_count for t in self.topics}

    @property
    def types(self) -> dict[str, str]:
        return {t.name: t.msgtype for t in self.topics}

    def topic(self, name: str) -> TopicInfo:
        for t in self.topics:
            if t.name == name:
                return t
        raise BagError(f"topic {name}: expected one of {sorted(self.counts)} in {self.path}")


def _bag_dir(path: Path) -> Path:
    return path.parent if path.is_file() else path


def _find_mcap(path: Path) -> Path:
    if path.is_file():
        return path
    if not path.is_dir():
        raise BagError(f"bag: expected a bag directory or an .mcap file, got {path}")
    meta = path / METADATA_FILE
    if meta.is_file():
        info = _load_metadata(meta)
        files = info.get("relative_file_paths") or []
        if len(files) != 1:
            raise BagError(f"{meta}: expected exactly one storage file, got {files}")
        return path / str(files[0])
    found = sorted(path.glob("*.mcap"))
    if len(found) != 1:
        raise BagError(f"bag {path}: expected one .mcap file, got {[f.name for f in found]}")
    return found[0]


def _load_metadata(meta: Path) -> dict[str, Any]:
    try:
        body = yaml.safe_load(meta.read_text(encoding="utf-8"))
        info = body["rosbag2_bagfile_information"]
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(f"{meta}: expected rosbag2 metadata: {exc}") from exc
    if not isinstance(info, dict):
        raise BagError(f"{meta}: expected a mapping under rosbag2_bagfile_information")
    return info


def _mcap_is_complete(mcap: Path) -> tuple[bool, str]:
    """Whether the MCAP file ends with a footer and a readable summary (recorder finished)."""
    with mcap.open("rb") as f:
        f.seek(0, os.SEEK_END)
        size = f.tell()
        if size < 2 * len(_MCAP_MAGIC) + 29:
            return False, f"{mcap.name} is {size} bytes: no footer"
        f.seek(-len(_MCAP_MAGIC), os.SEEK_END)
        if f.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
            return False, f"{mcap.name} has no footer (the writer did not finish)"
        f.seek(0)
        try:
            summary = SeekingReader(f).get_summary()
        except Exception as exc:  # any decoding failure means: not a finished file
            return False, f"{mcap.name}: unreadable summary ({exc})"
    if summary is None or summary.statistics is None:
        return False, f"{mcap.name} has no summary section"
    return True, ""


def _stream_records(mcap: Path, reason: list[str]) -> Iterator[object]:
    """Every record up to the first damaged one (a killed writer leaves a torn tail)."""
    with mcap.open("rb") as f:
        records = StreamReader(f, skip_magic=False).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except Exception as exc:  # the torn tail: end of file inside a record, bad chunk
                reason.append(
                    f"{mcap.name} ends inside a record at byte {f.tell()} ({type(exc).__name__})"
                )
                return
            yield record


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Topics, types, counts, time range and completeness of a bag directory (or .mcap file)."""
    given = Path(path)
    bag = _bag_dir(given)
    mcap = _find_mcap(given)
    meta_file = bag / METADATA_FILE
    meta = _load_metadata(meta_file) if meta_file.is_file() else {}
    complete, reason = _mcap_is_complete(mcap)
    recorder = read_recorder_summary(bag) if (bag / SUMMARY_FILE).is_file() else None
    custom = {str(k): str(v) for k, v in (meta.get("custom_data") or {}).items()}
    meta_qos = {
        t["topic_metadata"]["name"]: parse_qos_profiles(
            t["topic_metadata"].get("offered_qos_profiles")
        )
        for t in meta.get("topics_with_message_count", [])
    }
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    start, end = 0, 0
    if complete:
        with mcap.open("rb") as f:
            summary = SeekingReader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        schemas, channels = dict(summary.schemas), dict(summary.channels)
        counts = dict(summary.statistics.channel_message_counts)
        start = summary.statistics.message_start_time
        end = summary.statistics.message_end_time
        total = summary.statistics.message_count
    else:
        tail: list[str] = []
        times: list[int] = []
        for record in _stream_records(mcap, tail):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                times.append(record.log_time)
        start, end = (min(times), max(times)) if times else (0, 0)
        total = len(times)
        reason = tail[0] if tail else reason
    partial = not complete
    if custom.get(PARTIAL_KEY) == "true":
        partial = True
        reason = custom.get(PARTIAL_REASON_KEY, "recovered from a recorder that did not finish")
    elif complete and not meta and not given.is_file():
        partial, reason = True, f"{METADATA_FILE} missing (the recorder did not finalise)"
    topics = []
    for cid, channel in sorted(channels.items()):
        schema = schemas.get(channel.schema_id)
        topics.append(
            TopicInfo(
                name=channel.topic,
                msgtype=schema.name if schema else "",
                message_count=counts.get(cid, 0),
                offered_qos=meta_qos.get(channel.topic)
                or parse_qos_profiles(channel.metadata.get("offered_qos_profiles")),
                type_hash=channel.metadata.get("topic_type_hash", ""),
                serialization_format=channel.message_encoding,
            )
        )
    return BagInfo(
        path=bag,
        mcap_path=mcap,
        topics=tuple(topics),
        message_count=total,
        start_time_ns=start,
        end_time_ns=end,
        partial=partial,
        partial_reason=reason if partial else "",
        has_metadata_yaml=bool(meta),
        ros_distro=str(meta.get("ros_distro", "")),
        custom_data=custom,
        recorder=recorder,
    )


# --- reading ---------------------------------------------------------------------------------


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
    complete, _ = _mcap_is_complete(mcap)
    if complete:
        with mcap.open("rb") as f:
            reader = SeekingReader(f)
            yield from reader.iter_messages(topics=wanted, log_time_order=True)
        return
    # Torn file: read linearly. The recorder writes in receive order with a monotonic log
    # time, so file order is log-time order; sort anyway (stable) for other writers.
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    found: list[tuple[Schema | None, Channel, Message]] = []
    for record in _stream_records(mcap, []):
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
    mcap = _find_mcap(Path(path))
    for schema, channel, message in _iter_records(mcap, _selected(topics)):
        yield RawMessage(
            channel.topic,
            schema.name if schema else "",
            message.log_time,
            message.publish_time,
            message.sequence,
            bytes(message.data),
        )


def read_bag(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[BagMessage]:
    """Decoded messages ``(topic, msgtype, log_time_ns, msg)`` in log-time order.

    Decoding uses the definitions stored in the bag (mcap-ros2-support), so it needs no ROS
    install; ``msg`` has the fields of the ROS message as attributes
    (``msg.pose.pose.position.x``, ``msg.header.stamp.sec``).
    """
    mcap = _find_mcap(Path(path))
    factory = DecoderFactory()
    for schema, channel, message in _iter_records(mcap, _selected(topics)):
        decoder = factory.decoder_for(channel.message_encoding, schema)
        if decoder is None or schema is None:
            raise BagError(
                f"{mcap}: topic {channel.topic}: expected a cdr channel with a ros2msg schema, "
                f"got encoding {channel.message_encoding!r}"
            )
        yield BagMessage(channel.topic, schema.name, message.log_time, decoder(message.data))


# --- recovering --------------------------------------------------------------------------------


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
    complete, _ = _mcap_is_complete(info.mcap_path)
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
            records = _stream_records(info.mcap_path, [])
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
