"""Publishes bytes that are not a valid message on a typed topic until SIGINT, as a broken or
hostile raw publisher could: `garbage_peer.py TOPIC TYPE` with TYPE SemanticVector or
RobotStateArray. It creates its publisher once a line arrives on stdin (so that a swarm can
start without it: a robot waits for every publisher on a neighbour's topic to listen to it),
prints {"ready": true} once a subscriber matched, then sends a mix every PERIOD_S: a truncated
valid message, a bad encapsulation header, a string length past the end, nothing.

Not faster: a reader's keep-last history (qos.SEMANTIC: 8) holds every writer's samples of a
topic together, so a flood evicts the real publisher's vectors from a reader that falls behind
(at 50 Hz, 160 ms behind, which a loaded machine does): the robot then leaves that neighbour
out, which is the exchange working as designed, not the codec's robustness this tests."""

from __future__ import annotations

import contextlib
import json
import struct
import sys
from itertools import cycle

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.serialization import serialize_message
from spin import spin

from spsp_msgs.msg import RobotStateArray, SemanticVector
from spsp_ros import qos

PERIOD_S = 0.2
TYPES = {
    "SemanticVector": (SemanticVector, qos.SEMANTIC),
    "RobotStateArray": (RobotStateArray, qos.STATES),
}


def samples(msg_type: type) -> list[bytes]:
    good = msg_type()
    if msg_type is SemanticVector:
        good.sender_id, good.tick, good.h_o = 1, 10**9, [0.5] * 32
    else:
        good.tick, good.episode = 10**9, 10**6
    data = serialize_message(good)
    huge = data[:4] + struct.pack("<iI", 0, 0) + struct.pack("<I", 2**31)  # a 2 GB frame_id
    return [data[: len(data) // 2], b"\x07\x00\x00\x00" + data[4:], huge, b""]


def main() -> None:
    topic, name = sys.argv[1], sys.argv[2]
    msg_type, profile = TYPES[name]
    rclpy.init()
    node = rclpy.create_node("garbage_peer")
    print(json.dumps({"started": True}), flush=True)
    sys.stdin.readline()
    pub = node.create_publisher(msg_type, topic, profile)
    garbage = cycle(samples(msg_type))
    announced = False

    def send() -> None:
        nonlocal announced
        if pub.get_subscription_count() == 0:
            return
        if not announced:
            announced = True
            print(json.dumps({"ready": True}), flush=True)
        pub.publish(next(garbage))

    node.create_timer(PERIOD_S, send)
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        spin(node)
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
