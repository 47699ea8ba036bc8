"""The QoS `ros2 bag play` offers: rosbag2's rule over the recorded offers, and the overrides.

A topic is offered rosbag2's QoS (`adapt_offer_to_recorded_offers`): the recorded offer,
keep-last 10, when every recorded publisher offered the same compatibility policies, rclcpp's
default profile when they differ or nothing was recorded, and `--qos-profile-overrides-path`
wins over both. The recorded offers come from metadata.yaml (a list) or an MCAP channel's
`offered_qos_profiles` (a YAML string), as names (metadata version 9) or rmw enum integers.
"""

from __future__ import annotations

from typing import Any

import yaml
from rclpy.duration import Duration, Infinite
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSLivelinessPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)

from .bag_log import log

PLAYER = "rosbag2_player"  # the player node's logger
DEFAULT_DEPTH = 10  # rmw_qos_profile_default's depth: rosbag2's default_history()
INT64_MAX = (1 << 63) - 1
# Fast DDS's and Connext's "infinite" of Foxy-era bags, which rosbag2 reads as infinite (qos.cpp)
_FOXY_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}


def _policy(enum: Any, value: Any) -> Any:
    """A policy from metadata: a name (version 9) or the rmw enum's integer (older bags)."""
    if isinstance(value, int):
        return enum(value)
    return enum(enum.get_from_short_key(str(value)))


def _recorded_duration(value: Any) -> Duration:
    if not value:
        return Duration()
    sec, nsec = int(value.get("sec", 0)), int(value.get("nsec", 0))
    if (sec, nsec) in _FOXY_INFINITE:
        return Infinite
    return Duration(nanoseconds=min(sec * 1_000_000_000 + nsec, INT64_MAX))


def recorded_offer(entry: dict[str, Any]) -> QoSProfile:
    """One offered_qos_profiles entry as a profile; history is irrelevant to playback."""
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_LAST,
        depth=DEFAULT_DEPTH,
        reliability=_policy(QoSReliabilityPolicy, entry.get("reliability", "reliable")),
        durability=_policy(QoSDurabilityPolicy, entry.get("durability", "volatile")),
        deadline=_recorded_duration(entry.get("deadline")),
        lifespan=_recorded_duration(entry.get("lifespan")),
        liveliness=_policy(QoSLivelinessPolicy, entry.get("liveliness", "system_default")),
        liveliness_lease_duration=_recorded_duration(entry.get("liveliness_lease_duration")),
        avoid_ros_namespace_conventions=bool(entry.get("avoid_ros_namespace_conventions", False)),
    )


def parse_offers(value: Any) -> list[QoSProfile]:
    """offered_qos_profiles as metadata.yaml (a list) or an MCAP channel (a YAML string) has it."""
    if isinstance(value, str):
        value = yaml.safe_load(value) if value.strip() else []
    return [recorded_offer(entry) for entry in value or []]


def _same_compatibility(a: QoSProfile, b: QoSProfile) -> bool:
    """rosbag2's all_profiles_effectively_same: history and lifespan do not count."""
    return (
        a.reliability == b.reliability
        and a.durability == b.durability
        and a.deadline == b.deadline
        and a.liveliness == b.liveliness
        and a.liveliness_lease_duration == b.liveliness_lease_duration
    )


def offer_for_topic(
    topic: str, offers: list[QoSProfile], overrides: dict[str, QoSProfile]
) -> QoSProfile:
    """rosbag2's publisher_qos_for_topic: the override, else the adapted recorded offer."""
    if topic in overrides:
        log("INFO", f"Overriding QoS profile for topic {topic}", PLAYER)
        return overrides[topic]
    if not offers:
        return QoSProfile(depth=DEFAULT_DEPTH)
    if all(_same_compatibility(offers[0], o) for o in offers[1:]):
        return offers[0]  # recorded_offer already has rosbag2's default history
    log(
        "WARN",
        f"Not all original publishers on topic {topic} offered the same QoS profiles. Rosbag2 "
        "cannot yet choose an adapted profile to offer for this mixed case. Falling back to the "
        "rosbag2_storage default publisher offer.",
        "rosbag2_storage",
    )
    return QoSProfile(depth=DEFAULT_DEPTH)


def _override_duration(value: Any) -> Duration:
    """ros2bag's dict_to_duration, with its errors."""
    if not value:
        return Duration()
    try:
        duration = Duration(seconds=value["sec"], nanoseconds=value["nsec"])
    except KeyError:
        raise ValueError(
            "Time overrides must include both seconds (sec) and nanoseconds (nsec)."
        ) from None
    if duration < Duration(seconds=0):
        raise ValueError("Time duration may not be a negative value.")
    return duration


_OVERRIDE_POLICIES = {
    "history": QoSHistoryPolicy,
    "reliability": QoSReliabilityPolicy,
    "durability": QoSDurabilityPolicy,
    "liveliness": QoSLivelinessPolicy,
}


def qos_overrides(data: Any) -> dict[str, QoSProfile]:
    """ros2bag's convert_yaml_to_qos_profile: `topic: {policy: value}` as profiles."""
    profiles = {}
    for topic, entry in (data or {}).items():
        kwargs: dict[str, Any] = {}
        for key, value in (entry or {}).items():
            if key in ("deadline", "lifespan", "liveliness_lease_duration"):
                kwargs[key] = _override_duration(value)
            elif key in _OVERRIDE_POLICIES:
                try:
                    kwargs[key] = _OVERRIDE_POLICIES[key].get_from_short_key(str(value))
                except KeyError:
                    raise ValueError(f"Invalid value `{value}` for QoS policy `{key}`.") from None
            elif key in ("depth", "avoid_ros_namespace_conventions"):
                if value < 0:
                    raise ValueError(f"`{key}` may not be a negative value.")
                kwargs[key] = value
            else:
                raise ValueError(f"Unexpected key `{key}` for QoS profile.")
        profiles[topic] = QoSProfile(**kwargs)
    return profiles
