"""QoS profiles as rosbag2 stores them in ``metadata.yaml`` and MCAP channel metadata."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

import yaml

from quad_bag.layout import INFINITE_NS, BagError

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
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = INFINITE_NS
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
            value = yaml.load(value, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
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
