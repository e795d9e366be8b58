"""Writing a rosbag2 MCAP bag: :class:`BagWriter` (see :mod:`quad_bag` for the layout)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import yaml
from mcap.writer import Writer
from rosbags.rosbag2.metadata import Metadata

from quad_bag.layout import (
    COMPRESSIONS,
    DEFAULT_CHUNK_SIZE_BYTES,
    METADATA_FILE,
    ROS_DISTRO,
    ROSBAG2_VERSION,
    STORAGE_ID,
    BagError,
)
from quad_bag.msgdefs import message_definition, type_description_hash
from quad_bag.qos import OfferedQos, qos_profiles_to_yaml, qos_to_dicts

__all__ = ["BagWriter", "write_text_atomic"]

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
            type_hash = type_description_hash(msgtype, msgdef=msgdef)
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

    def metadata(self) -> Metadata:
        """The ``rosbag2_bagfile_information`` mapping (rosbags' schema of metadata v9), keys in
        the order Jazzy writes them."""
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
                        "offered_qos_profiles": qos_to_dicts(t.offered_qos),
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
