"""One end of the DDS round-trip test, run as its own process.

`pub`: publishes one sample of every spsp_msgs type (transient local) and spins until SIGINT.
`sub`: prints each type's first received message as a JSON line, and exits once it has all.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time

import rclpy
from msg_samples import message_to_dict, sample_message, spsp_message_types
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from spin import spin

QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
SUB_TIMEOUT_S = 30.0


def topic(name: str) -> str:
    return f"/spsp_test/{name}"


def publish() -> int:
    node = rclpy.create_node("roundtrip_pub")
    publishers = [
        node.create_publisher(cls, topic(n), QOS) for n, cls in spsp_message_types().items()
    ]
    for pub, cls in zip(publishers, spsp_message_types().values(), strict=True):
        pub.publish(sample_message(cls))
    print("published", flush=True)
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        spin(node)
    return 0


def subscribe() -> int:
    node = rclpy.create_node("roundtrip_sub")
    pending = set(spsp_message_types())

    def on_message(name: str, msg: object) -> None:
        if name in pending:
            pending.discard(name)
            print(json.dumps({"type": name, "data": message_to_dict(msg)}), flush=True)

    for name, cls in spsp_message_types().items():
        node.create_subscription(cls, topic(name), lambda m, n=name: on_message(n, m), QOS)
    deadline = time.monotonic() + SUB_TIMEOUT_S
    while pending and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    if pending:
        print(f"timed out waiting for {sorted(pending)}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    rclpy.init()
    try:
        code = {"pub": publish, "sub": subscribe}[sys.argv[1]]()
    finally:
        rclpy.try_shutdown()
    sys.exit(code)
