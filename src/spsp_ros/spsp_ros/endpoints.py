"""Which processes (DDS participants) a topic's endpoints belong to.

A robot's first vectors are lost unless each neighbour's process both hears its topic and is
heard on it (a reliable, volatile writer sends nothing to a reader it has not matched yet).
Counting subscriptions does not tell: a recorder's or an echo's subscription counts as one. An
endpoint's GID begins with its participant's 12-byte GUID prefix, so the set of participants
says who exactly listens.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

GUID_PREFIX_BYTES = 12


def participants(endpoints: Iterable[Any]) -> set[bytes]:
    """The participants of rclpy `TopicEndpointInfo`s (the GUID prefixes of their GIDs)."""
    return {bytes(e.endpoint_gid[:GUID_PREFIX_BYTES]) for e in endpoints}
