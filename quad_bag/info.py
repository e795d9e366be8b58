"""Inspecting a bag without reading its messages: topics, counts, partial or complete."""

from __future__ import annotations

import copy
import functools
import json
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from quad_bag.layout import (
    MCAP_MAGIC,
    METADATA_FILE,
    PARTIAL_KEY,
    PARTIAL_REASON_KEY,
    SUMMARY_FILE,
    BagError,
)
from quad_bag.qos import OfferedQos, parse_qos_profiles

# --- inspecting ------------------------------------------------------------------------------


__all__ = [
    "BagInfo",
    "RecorderSummary",
    "TopicCounts",
    "TopicInfo",
    "TopicTally",
    "bag_info",
    "count_mismatches",
    "find_mcap",
    "mcap_is_complete",
    "read_recorder_summary",
    "stream_records",
]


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


def find_mcap(path: Path) -> Path:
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


#: libyaml's safe loader where PyYAML has it (same types as ``yaml.safe_load``): a run's
#: analysis read metadata.yaml three times, 0.7 s of pure-Python parsing on a loaded machine
SAFE_LOADER: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


@functools.lru_cache(maxsize=8)
def _parse_metadata(text: str) -> Any:
    return yaml.load(text, Loader=SAFE_LOADER)


def _load_metadata(meta: Path) -> dict[str, Any]:
    """``rosbag2_bagfile_information`` of ``metadata.yaml`` (a copy: parsed once per text,
    as one read of a bag looks for its storage file and its facts several times)."""
    try:
        body = copy.deepcopy(_parse_metadata(meta.read_text(encoding="utf-8")))
        info = body["rosbag2_bagfile_information"]
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(f"{meta}: expected rosbag2 metadata: {exc}") from exc
    if not isinstance(info, dict):
        raise BagError(f"{meta}: expected a mapping under rosbag2_bagfile_information")
    return info


def mcap_is_complete(mcap: Path) -> tuple[bool, str]:
    """Whether the MCAP file ends with a footer and a readable summary (recorder finished)."""
    with mcap.open("rb") as f:
        f.seek(0, os.SEEK_END)
        size = f.tell()
        if size < 2 * len(MCAP_MAGIC) + 29:
            return False, f"{mcap.name} is {size} bytes: no footer"
        f.seek(-len(MCAP_MAGIC), os.SEEK_END)
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            return False, f"{mcap.name} has no footer (the writer did not finish)"
        f.seek(0)
        try:
            summary = SeekingReader(f).get_summary()
        except Exception as exc:  # any decoding failure means: not a finished file
            return False, f"{mcap.name}: unreadable summary ({exc})"
    if summary is None or summary.statistics is None:
        return False, f"{mcap.name} has no summary section"
    return True, ""


def stream_records(mcap: Path, reason: list[str]) -> Iterator[object]:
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
    mcap = find_mcap(given)
    meta_file = bag / METADATA_FILE
    meta = _load_metadata(meta_file) if meta_file.is_file() else {}
    complete, reason = mcap_is_complete(mcap)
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
        for record in stream_records(mcap, tail):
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
