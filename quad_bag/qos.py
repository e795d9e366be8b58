"""QoS profiles as rosbag2 stores them in ``metadata.yaml`` and MCAP channel metadata.

A profile is rosbags' :class:`rosbags.interfaces.Qos` (policy enums with the rmw values);
rosbags parses metadata v4-v9 (:func:`rosbags.rosbag2.metadata.parse_qos`) and dumps v9
(:func:`~rosbags.rosbag2.metadata.dump_qos_v9`). What is ours: building a profile from
policy names, and the request/replay adaptation rules of rosbag2.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import yaml
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

from quad_bag.layout import INFINITE_NS, BagError

__all__ = [
    "OfferedQos",
    "adapt_request",
    "offered_qos",
    "parse_qos_profiles",
    "qos_profiles_to_yaml",
    "qos_to_dicts",
    "replay_qos",
]

#: One publisher's offered QoS (rosbags' record; ``offered_qos`` builds one from names).
OfferedQos = Qos


def _qos_time(total_ns: int) -> QosTime:
    return QosTime(*divmod(total_ns, 1_000_000_000))


def offered_qos(
    *,
    history: str = "keep_last",
    depth: int = 10,
    reliability: str = "reliable",
    durability: str = "volatile",
    deadline_ns: int = INFINITE_NS,
    lifespan_ns: int = INFINITE_NS,
    liveliness: str = "automatic",
    liveliness_lease_duration_ns: int = INFINITE_NS,
    avoid_ros_namespace_conventions: bool = False,
) -> Qos:
    """A profile from rmw policy names (``keep_last``, ``transient_local`` ...) and ns.

    Infinite durations are (9223372036, 854775807) as rmw reports them. Fast DDS reports
    publishers' history as ``unknown`` with depth 0: rosbag2 records exactly that, and so
    do we.
    """
    policies: list[Any] = []
    for field, enum, name in (
        ("history", QosHistory, history),
        ("reliability", QosReliability, reliability),
        ("durability", QosDurability, durability),
        ("liveliness", QosLiveliness, liveliness),
    ):
        try:
            policies.append(enum[name.upper()])
        except KeyError:
            raise BagError(
                f"{field}: expected one of {[m.name.lower() for m in enum]}, got {name!r}"
            ) from None
    return Qos(
        history=policies[0],
        depth=depth,
        reliability=policies[1],
        durability=policies[2],
        deadline=_qos_time(deadline_ns),
        lifespan=_qos_time(lifespan_ns),
        liveliness=policies[3],
        liveliness_lease_duration=_qos_time(liveliness_lease_duration_ns),
        avoid_ros_namespace_conventions=avoid_ros_namespace_conventions,
    )


def qos_to_dicts(profiles: Sequence[Qos]) -> list[Any]:
    """The ``offered_qos_profiles`` list of metadata v9 (policy names, rosbag2's key order)."""
    return list(dump_qos_v9(list(profiles)))


def qos_profiles_to_yaml(profiles: Sequence[Qos]) -> str:
    """The ``offered_qos_profiles`` channel-metadata string (a YAML sequence, as v9 dumps it)."""
    if not profiles:
        return ""
    return yaml.safe_dump(qos_to_dicts(profiles), sort_keys=False).strip()


def parse_qos_profiles(value: object) -> tuple[Qos, ...]:
    """Profiles from metadata.yaml (a list in v9, a YAML string before) or channel metadata."""
    if value in (None, "", []):
        return ()
    if not isinstance(value, str | list):
        raise BagError(f"offered_qos_profiles: expected a list of profiles, got {value!r}")
    try:
        return tuple(parse_qos(value))
    except (ReaderError, KeyError, TypeError, ValueError) as exc:
        raise BagError(
            f"offered_qos_profiles: expected rosbag2 QoS mappings, got {value!r} ({exc!r})"
        ) from exc


def adapt_request(offers: Sequence[Qos]) -> tuple[str, str]:
    """(reliability, durability) a recorder should request to match every offer.

    rosbag2's ``adapt_request_to_offers``: reliable only if every publisher is reliable,
    transient_local only if every publisher is (then latched samples are delivered on match);
    otherwise the weaker policy, which is compatible with all publishers.
    """
    if not offers:
        return "reliable", "volatile"
    reliable = all(p.reliability == QosReliability.RELIABLE for p in offers)
    latched = all(p.durability == QosDurability.TRANSIENT_LOCAL for p in offers)
    return ("reliable" if reliable else "best_effort"), (
        "transient_local" if latched else "volatile"
    )


def replay_qos(offers: Sequence[Qos]) -> tuple[str, str, int]:
    """(reliability, durability, depth) for republishing a recorded topic.

    Reliability and durability are the recorded ones when all publishers agreed (rosbag2's
    ``adapt_offer_to_recorded_offers``), so latched topics stay latched. The depth is the
    recorded one when the middleware reported it; Fast DDS reports 0 (history unknown), and
    then a latched topic keeps 1 sample (a late joiner gets the current value, not a backlog)
    and a stream keeps 10 (rmw's default depth).
    """
    reliability, durability = adapt_request(offers)
    depths = [p.depth for p in offers if p.history == QosHistory.KEEP_LAST and p.depth > 0]
    fallback = 1 if durability == "transient_local" else 10
    depth = max(depths) if depths else fallback
    return reliability, durability, depth
